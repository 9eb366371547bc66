<?xml version="1.0" encoding="UTF-8" ?>
<!-- lct_ff's Fast DDS profile for the processes that observe the graph rather than control
     the mirror: the recorder, the Foxglove bridge, `lct-ff` (bench monitor, topic tools) and the
     test probes (docs/nodes.md, "Observers keep shared memory"). lct_ff.env.apply_safe_defaults
     sets it for those (observer=True) and fastdds_profile.xml for every other process; an
     operator's own FASTRTPS_DEFAULT_PROFILES_FILE wins over both.

     It is fastdds_profile.xml without its user-data locator list (test_restart_transport
     checks that nothing else differs): user data reaches these readers over Fast DDS's
     default transports, shared memory first. A starved reader then has the shared-memory port's
     deep queue rather than one UDP socket's OS-default buffer (scripts/benchmark.py starve:
     0.25 s stops at 2000 msg/s lost 3 samples on shared memory, 552 on UDP), so nothing is lost
     from a bag or a monitor's count while the host stalls it. The price is the chain nodes'
     fast restart, which an observer does not need: a restarted observer may wait 1-2 s for its
     first sample (the orphaned shared-memory port, fastdds_profile.xml). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="lct_ff_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
          <leaseDuration><sec>5</sec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="lct_ff_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
