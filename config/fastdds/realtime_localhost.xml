<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every node of a realtime panto run with discovery on this host
  only (panto run sets FASTRTPS_DEFAULT_PROFILES_FILE to it unless it is set already).
  The shared-memory transport, which carries the loop's samples, with room for a
  listener that stalls: a segment of 4 MB per writing process (Fast DDS: 512 kB) and a
  port of 4096 samples per reading process (512). Measured with the defaults: a monitor
  frozen for 300 ms lost 45 samples of each stream, a recorder 173, and pantograph_sim
  overran 2-3 % of its ticks while its full segment held the frozen reader's samples;
  with this profile none were lost and nothing overran. rmw_fastrtps adds its own
  shared-memory and UDP transports after this one under LOCALHOST discovery (they carry
  discovery as before); with network discovery panto run does not use this file.
  docs/qos_transports.md.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>panto_shm</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
      <port_queue_capacity>4096</port_queue_capacity>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="panto_realtime_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>panto_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
