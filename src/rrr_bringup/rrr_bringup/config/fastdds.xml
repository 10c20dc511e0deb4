<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the RRR graph (rrr_bringup.graph.Graph sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file for every node and for the trial runner,
  unless it is set already). Why: with Fast DDS's default shared-memory transport (512 KB
  segment per participant, 512-message port queues) a recorder on this loaded 2-core
  machine lost bursts of 1-100 consecutive samples of the 1 kHz streams in about half of
  the trials (the publisher's segment wraps or the reader's port overflows while the
  reader is descheduled; KEEP_LAST writers of depth 100 / 10 cannot repair that). With the
  larger segment and port queue below, 9 of 9 trials were complete (docs/trials.md).
  The faster heartbeat lets a reliable reader NACK a lost sample while the writer still
  holds it (the default period is 3 s, far longer than a depth-100 history at 1 kHz).
  Discovery and data stay on this machine: UDP only on 127.0.0.1 (as
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), shared memory between local processes.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rrr_shm</transport_id>
        <type>SHM</type>
        <segment_size>4194304</segment_size>
        <port_queue_capacity>4096</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>rrr_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="rrr_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>rrr_shm</transport_id>
          <transport_id>rrr_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="rrr_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
