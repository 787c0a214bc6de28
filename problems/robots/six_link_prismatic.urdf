<?xml version="1.0"?>
<!-- A six-joint arm with a telescoping (prismatic) third joint, written for qpcontrol's tests and examples (not taken
     from elsewhere). It exercises what a URDF may say: joint origins with rpy, an axis that is not a coordinate
     axis, a continuous wrist joint, inertial frames with their own rpy, a fixed camera branch carried by the
     telescope, a fixed tool frame with rpy at the tip, and a fixed mounting plate between the base and joint 1.
     Gravity acts along the base's -z. -->
<robot name="six_link_prismatic">
  <link name="world"/>
  <link name="mount">
    <inertial>
      <origin xyz="0 0 0.02"/>
      <mass value="3.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <link name="turret">
    <inertial>
      <origin xyz="0 0.01 0.08" rpy="0 0 0.3"/>
      <mass value="4.0"/>
      <inertia ixx="0.021" ixy="0.001" ixz="0" iyy="0.018" iyz="0.0005" izz="0.012"/>
    </inertial>
  </link>
  <link name="boom">
    <inertial>
      <origin xyz="0.2 0 0.02" rpy="0.1 -0.2 0.05"/>
      <mass value="3.2"/>
      <inertia ixx="0.004" ixy="0" ixz="0.0002" iyy="0.045" iyz="0" izz="0.046"/>
    </inertial>
  </link>
  <link name="telescope">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.0121" iyz="0" izz="0.0121"/>
    </inertial>
  </link>
  <link name="camera">
    <inertial>
      <origin xyz="0.01 0 0.02" rpy="0 0.4 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.00015"/>
    </inertial>
  </link>
  <link name="wrist_1">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0.2 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0011" ixy="0.0001" ixz="0" iyy="0.0009" iyz="0" izz="0.0006"/>
    </inertial>
  </link>
  <link name="wrist_2">
    <inertial>
      <origin xyz="0.02 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0007" iyz="0" izz="0.0007"/>
    </inertial>
  </link>
  <link name="flange">
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0.7"/>
      <mass value="0.3"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="mount_joint" type="fixed">
    <parent link="world"/>
    <child link="mount"/>
    <origin xyz="0.1 -0.05 0.0" rpy="0 0 0.5"/>
  </joint>
  <joint name="yaw" type="revolute">
    <parent link="mount"/>
    <child link="turret"/>
    <origin xyz="0 0 0.05"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" velocity="1.5" effort="120"/>
  </joint>
  <joint name="pitch" type="revolute">
    <parent link="turret"/>
    <child link="boom"/>
    <origin xyz="0 0 0.2" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6" upper="1.6" velocity="1.5" effort="150"/>
  </joint>
  <joint name="extend" type="prismatic">
    <parent link="boom"/>
    <child link="telescope"/>
    <origin xyz="0.4 0 0" rpy="0 0 0.1"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.3" velocity="0.25" effort="200"/>
  </joint>
  <joint name="camera_mount" type="fixed">
    <parent link="telescope"/>
    <child link="camera"/>
    <origin xyz="0.1 0 0.05" rpy="0 -0.3 0"/>
  </joint>
  <joint name="wrist_tilt" type="revolute">
    <parent link="telescope"/>
    <child link="wrist_1"/>
    <origin xyz="0.3 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.0" upper="2.0" velocity="2.0" effort="40"/>
  </joint>
  <joint name="wrist_bend" type="revolute">
    <parent link="wrist_1"/>
    <child link="wrist_2"/>
    <origin xyz="0 0 0.06" rpy="-0.4 0 0.2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.2" upper="2.2" velocity="2.5" effort="25"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <parent link="wrist_2"/>
    <child link="flange"/>
    <origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit velocity="3.0" effort="10"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool"/>
    <origin xyz="0 0.01 0.08" rpy="0.3 0.2 -0.1"/>
  </joint>
</robot>
