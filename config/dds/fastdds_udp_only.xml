<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for nodes on separate hosts, or for runs in which a node may be frozen
  (SIGSTOP, a debugger; see doc/world.md): UDPv4 only, no shared-memory transport.
  Use it with FASTRTPS_DEFAULT_PROFILES_FILE (and FASTDDS_DEFAULT_PROFILES_FILE) set to
  this file's path; scripts/two_hosts.sh does. Discovery is configured by the ROS 2
  variables ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_STATIC_PEERS, not here.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_only</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tether_formation_udp_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_only</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
