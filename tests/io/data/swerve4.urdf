<?xml version="1.0"?>
<!-- A four-module swerve robot, written by hand for tests/io/test_io_robot_import.py:
     base_footprint -> base_link (0.08 m up), a lidar, and four modules; each module is a
     steering joint (vertical axis) and a drive joint (horizontal axis) with a cylinder wheel
     of radius 0.0508 m (2 in). -->
<robot name="swerve4">
  <link name="base_footprint"/>
  <link name="base_link">
    <visual><geometry><box size="0.7 0.6 0.1"/></geometry></visual>
  </link>
  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
  </joint>
  <link name="lidar_link">
    <visual><geometry><cylinder radius="0.04" length="0.05"/></geometry></visual>
  </link>
  <joint name="lidar_joint" type="fixed">
    <parent link="base_link"/>
    <child link="lidar_link"/>
    <origin xyz="0.2 0 0.1"/>
  </joint>
  <link name="fl_module_link">
    <visual><geometry><box size="0.1 0.1 0.05"/></geometry></visual>
  </link>
  <joint name="fl_steer_joint" type="continuous">
    <parent link="base_link"/>
    <child link="fl_module_link"/>
    <origin xyz="0.29 0.24 -0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="6.0"/>
  </joint>
  <link name="fl_wheel_link">
    <visual><geometry><mesh filename="package://swerve4/meshes/wheel.stl"/></geometry></visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0508" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="fl_drive_joint" type="continuous">
    <parent link="fl_module_link"/>
    <child link="fl_wheel_link"/>
    <origin xyz="0 0 -0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="80.0"/>
  </joint>
  <link name="fr_module_link">
    <visual><geometry><box size="0.1 0.1 0.05"/></geometry></visual>
  </link>
  <joint name="fr_steer_joint" type="continuous">
    <parent link="base_link"/>
    <child link="fr_module_link"/>
    <origin xyz="0.29 -0.24 -0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="6.0"/>
  </joint>
  <link name="fr_wheel_link">
    <visual><geometry><mesh filename="package://swerve4/meshes/wheel.stl"/></geometry></visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0508" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="fr_drive_joint" type="continuous">
    <parent link="fr_module_link"/>
    <child link="fr_wheel_link"/>
    <origin xyz="0 0 -0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="80.0"/>
  </joint>
  <link name="rl_module_link">
    <visual><geometry><box size="0.1 0.1 0.05"/></geometry></visual>
  </link>
  <joint name="rl_steer_joint" type="continuous">
    <parent link="base_link"/>
    <child link="rl_module_link"/>
    <origin xyz="-0.29 0.24 -0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="6.0"/>
  </joint>
  <link name="rl_wheel_link">
    <visual><geometry><mesh filename="package://swerve4/meshes/wheel.stl"/></geometry></visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0508" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="rl_drive_joint" type="continuous">
    <parent link="rl_module_link"/>
    <child link="rl_wheel_link"/>
    <origin xyz="0 0 -0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="80.0"/>
  </joint>
  <link name="rr_module_link">
    <visual><geometry><box size="0.1 0.1 0.05"/></geometry></visual>
  </link>
  <joint name="rr_steer_joint" type="continuous">
    <parent link="base_link"/>
    <child link="rr_module_link"/>
    <origin xyz="-0.29 -0.24 -0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10" velocity="6.0"/>
  </joint>
  <link name="rr_wheel_link">
    <visual><geometry><mesh filename="package://swerve4/meshes/wheel.stl"/></geometry></visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0508" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="rr_drive_joint" type="continuous">
    <parent link="rr_module_link"/>
    <child link="rr_wheel_link"/>
    <origin xyz="0 0 -0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="80.0"/>
  </joint>
  <ros2_control name="swerve4_hardware" type="system">
    <hardware><plugin>mock_components/GenericSystem</plugin></hardware>
    <joint name="fl_steer_joint">
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="fl_drive_joint">
      <command_interface name="velocity"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="fr_steer_joint">
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="fr_drive_joint">
      <command_interface name="velocity"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="rl_steer_joint">
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="rl_drive_joint">
      <command_interface name="velocity"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="rr_steer_joint">
      <command_interface name="position"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="rr_drive_joint">
      <command_interface name="velocity"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
  </ros2_control>
</robot>
