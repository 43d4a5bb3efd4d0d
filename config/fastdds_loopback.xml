<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that keeps all ROS 2 traffic of ckcm_ros on this machine (docs/networking.md).
  Used through FASTRTPS_DEFAULT_PROFILES_FILE together with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (with LOCALHOST, rmw_fastrtps adds an any-address discovery locator of its own).
  - UDPv4 only on the loopback interface (interface whitelist) and shared memory;
    the builtin transports (UDP on every interface) are off.
  - Discovery by unicast to 127.0.0.1 only: no multicast sockets; every participant of the domain
    on this host is probed (participant ids 0 .. maxInitialPeersRange-1).
  - Announcements every 0.1 s for the first 3 s of a participant, then every 1 s (Fast DDS's
    default: 5 in 0.5 s, then one every 3 s). A participant that starts later than another's
    early announcements is found at that one's next announcement: within 1 s, not 3 s
    (docs/networking.md, "Discovery at start-up").
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>ckcm_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>ckcm_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="ckcm_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>ckcm_shm</transport_id>
          <transport_id>ckcm_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
