<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the RRR graph (rrr_bringup.graph.Graph sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file for every node and for the trial runner,
  unless it is set already). Discovery and data stay on this machine: UDP only, on
  127.0.0.1 (as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
  Why no shared memory (Fast DDS's default between local processes): a participant killed
  (SIGKILL: a dead node, the graph's stop after its grace period) while it was writing into
  another participant's shared-memory port leaves that port's mutex locked; every process
  started later then fails to open the port ("RTPS_TRANSPORT_SHM Error ... open_and_lock_file
  failed", retried every 2 s, eProsima/Fast-DDS#6117) and cannot reach the live participant
  at all: an ilc_node restarted after a SIGKILL did not reach trajectory_node's parameter
  services in CI. UDP over loopback has no shared state between processes. Measured on a
  2-core VM, rrr-trial circle of 7501 samples, lock-step: 873 samples/s with UDP only vs
  788 with shared memory + UDP quiet, 707 vs 483 with two CPU hogs, bit-identical results.
  (Shared memory with its default 512 KB segment also lost bursts of samples on a loaded
  machine: the reason this profile once enlarged it.)
  The faster heartbeat lets a reliable reader NACK a lost sample while the writer still
  holds it (the default period is 3 s, far longer than a depth-100 history at 1 kHz).
  Discovery: 10 initial announcements 50 ms apart, then one every 0.5 s (defaults: 5 at
  100 ms, then every 3 s): a participant that missed the first ones (its peer's socket not
  yet open) is found within 0.5 s, not 3 s. Measured, rrr-trial --bringup circle: from
  "starting the graph" to "homing starts" 1.4-3.8 s (3.6 typical) with the defaults,
  1.8-2.4 s with these.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rrr_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="rrr_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>rrr_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="rrr_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
