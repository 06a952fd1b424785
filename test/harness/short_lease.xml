<?xml version="1.0" encoding="UTF-8" ?>
<!-- A Fast DDS participant that its peers declare gone 4 s after it stops announcing itself (the
     default is 20 s). Given to a node a test kills: the sim's final wait for its readers'
     acknowledgements ends when the killed node's reader is dropped. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profile">
  <participant profile_name="short_lease" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>4</sec></leaseDuration>
          <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
