<?xml version="1.0" encoding="UTF-8" ?>
<!-- Faster initial discovery on localhost: 20 announcements every 100 ms, lease 5 s.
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
</profiles>
