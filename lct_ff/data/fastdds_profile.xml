<?xml version="1.0" encoding="UTF-8" ?>
<!-- lct_ff's Fast DDS participant and writer settings (docs/faults.md, "Restarts" and
     "Where a restart's time goes"). Set through FASTRTPS_DEFAULT_PROFILES_FILE by
     lct_ff.env.apply_safe_defaults; an operator's own FASTRTPS_DEFAULT_PROFILES_FILE wins.

     - User data on UDPv4, not shared memory. A process restarted after a crash (SIGKILL)
       takes the dead one's port numbers; Fast DDS 2.14 then re-creates the dead shared-memory
       port under the same name, while every running peer keeps writing into the old, orphaned
       segment until its shared-memory watchdog (a fixed 1 s period) finds the dead listener:
       the restarted node received nothing for 1-2 s after it had matched. A UDP port reused
       by the restarted process receives at once. The address 0.0.0.0 stands for every
       interface, as Fast DDS's own default UDP locators (rmw limits discovery to 127.0.0.1
       with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; the two-host bench reaches the other PC).
     - Participant announcement every 0.2 s (Fast DDS default: 3 s). A new participant sends
       its first announcement before its receive ports are registered, so a peer's immediate
       answer is dropped and the new participant learns of that peer only at the peer's next
       periodic announcement.
     - 20 initial announcements every 100 ms, lease 5 s (a live but starved node is not taken
       for dead).
     - Writers send a heartbeat every 100 ms (Fast DDS default: 3 s): a reliable reader that
       joins late (a node restarted into a running graph) starts receiving after the writer's
       next heartbeat, which took 1.5-7.5 s after discovery with the default. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="lct_ff_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4><address>0.0.0.0</address></udpv4>
        </locator>
      </defaultUnicastLocatorList>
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
