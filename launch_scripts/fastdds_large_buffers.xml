<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS profile for ROS 2 nodes (rclpy/rclcpp on rmw_fastrtps) that exchange raw images of
     640x480 and more with openvo. With Fast DDS's default 208 KiB UDP receive buffer most such
     samples sent by RustDDS are lost; this profile gives UDP 4 MiB socket buffers.
     Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/launch_scripts/fastdds_large_buffers.xml
     and allow the size in the kernel: sysctl -w net.core.rmem_max=8388608 net.core.wmem_max=8388608 -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>openvo_udp_4mib</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="openvo_large_buffers" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>openvo_udp_4mib</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
