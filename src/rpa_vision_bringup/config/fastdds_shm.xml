<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS transport profile for rpa-vision camera pipelines across processes.

  With Fast DDS's default transports, large best-effort messages (a 1280x720 bgr8
  Image is 2.7 MB) between processes on one host are mostly dropped: about 40 %
  delivered at 30 fps was measured on this project's machines. A shared-memory
  transport with a segment that holds several frames delivers all of them.
  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE (Fast DDS 2.14 ignores
  FASTDDS_DEFAULT_PROFILES_FILE); `./rpa` and the bring-up set it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>rpa_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>rpa_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="rpa_default_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>rpa_shm</transport_id>
        <transport_id>rpa_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
