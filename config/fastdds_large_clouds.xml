<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for camera clouds on one computer.

  Fast DDS's built-in shared-memory transport has 512 KB segments, so a 2 MB 424x240 cloud
  falls back to UDP loopback, about five times slower to reach two subscribers on 2 cores.
  With 8 MB segments it goes through shared memory. UDP stays for other machines. vineyard-nav bringup, demo and eval
  point FASTRTPS_DEFAULT_PROFILES_FILE here unless it is already set; for the gain on a
  rover, start the camera driver with the same variable.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shared_memory_8mb</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="vineyard_nav_large_clouds" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shared_memory_8mb</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
