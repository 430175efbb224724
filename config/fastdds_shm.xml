<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (2.14, ROS 2 Jazzy rmw_fastrtps_cpp) default participant profile for graspseg_ros.

  Why: Fast DDS's built-in shared-memory transport uses 512 KB segments, smaller than one
  640x480 RGB image (921,600 bytes), so image topics lose frames or gain tens of ms of latency.
  This profile replaces the built-in transports with
    * a shared-memory transport with 16 MiB segments (about 18 RGB frames of 640x480), and
    * UDPv4 bound to the loopback interface only (127.0.0.1), used for discovery fallbacks and
      for any peer that cannot use shared memory.
  Nothing is sent on the network interfaces.

  The launcher (graspseg_ros/launcher.py, docs/launcher.md) points FASTRTPS_DEFAULT_PROFILES_FILE
  at this file for every node unless the environment or the graph file already sets it.
  Isolation between graphs comes from ROS_DOMAIN_ID, not from this file.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>graspseg_shm</transport_id>
            <type>SHM</type>
            <!-- 16 MiB per participant segment (bytes). -->
            <segment_size>16777216</segment_size>
        </transport_descriptor>
        <transport_descriptor>
            <transport_id>graspseg_udp_loopback</transport_id>
            <type>UDPv4</type>
            <interfaceWhiteList>
                <address>127.0.0.1</address>
            </interfaceWhiteList>
        </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="graspseg_shm_loopback" is_default_profile="true">
        <rtps>
            <userTransports>
                <transport_id>graspseg_shm</transport_id>
                <transport_id>graspseg_udp_loopback</transport_id>
            </userTransports>
            <useBuiltinTransports>false</useBuiltinTransports>
        </rtps>
    </participant>
</profiles>
