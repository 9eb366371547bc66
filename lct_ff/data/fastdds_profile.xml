<?xml version="1.0" encoding="UTF-8" ?>
<!-- Faster initial discovery on localhost: 20 announcements every 100 ms, lease 5 s.
     Writers send a heartbeat every 100 ms (Fast DDS default: 3 s): a reliable reader that
     joins late (a node restarted into a running graph) starts receiving after the writer's
     next heartbeat, which took 1.5-7.5 s after discovery with the default
     (docs/nodes.md, "Restarts").
     Set through FASTRTPS_DEFAULT_PROFILES_FILE by lct_ff.env.apply_safe_defaults. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="lct_ff_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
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
