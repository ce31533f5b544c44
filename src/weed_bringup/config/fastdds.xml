<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS transports for weedbot on one machine. Images of a few MB cross processes
  through shared memory in one piece (the default 0.5 MB segment splits them into UDP
  fragments, and a lost fragment waits for the next reliable heartbeat, seconds later);
  the UDP fallback is bound to loopback so nothing leaves the machine.
  ./ws points FASTRTPS_DEFAULT_PROFILES_FILE (Fast DDS 2.x, as in Jazzy) here unless one is set.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>weedbot_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
        <maxMessageSize>16777216</maxMessageSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>weedbot_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="weedbot_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>weedbot_shm</transport_id>
          <transport_id>weedbot_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
