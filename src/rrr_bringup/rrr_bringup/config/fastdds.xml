<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the RRR graph (rrr_bringup.graph.Graph sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file for every node and for the trial runner,
  unless it is set already; scripts/env.sh does the same for the project's commands).
  Transport (docs/interfaces.md, "Transport"): the profile's own transport is UDPv4 on
  127.0.0.1 with Fast DDS's built-in transports off. That is what a participant gets
  only if ROS_AUTOMATIC_DISCOVERY_RANGE is SUBNET or SYSTEM_DEFAULT: then this profile
  alone keeps discovery and data on this machine. With LOCALHOST, which every project
  command sets, rmw_fastrtps (Jazzy, 8.4: rmw_fastrtps_shared_cpp/src/participant.cpp)
  turns the built-in transports off itself, adds a shared-memory transport and a UDPv4
  transport of its own to this one, and makes 127.0.0.1 the only discovery peer (no
  multicast). So the graph's processes exchange their samples over shared memory
  (`bench/run -k dds`: 0.012 UDP datagrams per message with LOCALHOST, 1.015 with SUBNET
  and this profile), and no XML can switch that off while the range is LOCALHOST.
  Shared memory and its hazard: a participant killed (SIGKILL) while it holds a port's
  mutex can leave it locked, and a later process then cannot open that port
  ("RTPS_TRANSPORT_SHM Error ... open_and_lock_file failed", eProsima/Fast-DDS#6117).
  Not seen in the acceptance runs since (whose fault tests SIGKILL nodes); the port
  mutexes such runs leave in /dev/shm (sem.fastrtps_port*_mutex) were found unlocked.
  The fix if it happens: stop every ROS process of the domain, then
  rm -f /dev/shm/fastrtps_* /dev/shm/sem.fastrtps_* (docs/trials.md).
  (An earlier version of this comment said the graph ran on UDP only, with measurements
  of "UDP only vs shared memory"; under LOCALHOST both set-ups of those measurements had
  shared memory. Measured per message, `bench/run -k dds`: publish 17-25 µs over shared
  memory vs 29-42 µs over UDP, the reader's process 23-31 vs 30-34 µs.)
  The faster heartbeat lets a reliable reader NACK a lost sample while the writer still
  holds it (the default period is 3 s, far longer than a depth-100 history at 1 kHz).
  Discovery: 10 initial announcements 50 ms apart, then one every 0.5 s (defaults: 5 at
  100 ms, then every 3 s): a participant that missed the first ones (its peer's socket not
  yet open) is found within 0.5 s, not 3 s. Measured, a circle trial of rrr-trial (bringup): from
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
