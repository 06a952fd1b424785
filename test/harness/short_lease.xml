<?xml version="1.0" encoding="UTF-8" ?>
<!-- A Fast DDS participant that its peers declare gone 2 s after its last announcement (the
     default is 20 s; it announces itself every 0.25 s). Given
     to a node a test kills: the sim's final wait for its readers' acknowledgements ends when the
     killed node's reader is dropped. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profile">
  <participant profile_name="short_lease" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>2</sec></leaseDuration>
          <leaseAnnouncement><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
