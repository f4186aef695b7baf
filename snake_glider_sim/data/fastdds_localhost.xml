<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile used by every snake_glider node (FASTDDS_DEFAULT_PROFILES_FILE): UDP only
     on the loopback interface, plus shared memory, so that nothing listens beyond localhost. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>snake_glider_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>snake_glider_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="snake_glider_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>snake_glider_udp_loopback</transport_id>
          <transport_id>snake_glider_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <!-- Participant announcements: 30 at 100 ms (Fast DDS: 5), so that the nodes glide
             starts together find each other while they start: the first state came 4.3 to
             5.4 s after glide's start, 2.3 to 2.8 s with these (benchmarks/bench_stack.py). -->
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
