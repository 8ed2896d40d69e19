<?xml version="1.0" encoding="UTF-8" ?>
<!-- reidmot ros2 --fastdds-profile: shared memory with a 32 MiB segment (several 1.8 MB point clouds fit)
     plus UDP on 127.0.0.1 only. With it a best-effort subscriber received every large cloud and image on one
     host; with Fast DDS's default transport it lost about a third of them (docs/robot.md). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>reidmot_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>reidmot_udp_localhost</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="reidmot_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>reidmot_shm</transport_id>
        <transport_id>reidmot_udp_localhost</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
