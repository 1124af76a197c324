<?xml version="1.0"?>
<!-- A TurtleBot3-Burger-like differential-drive robot for the HNRN pybullet backend.
     The collision hull is a cylinder of the project's robot radius (0.225 m, the platform's
     collision disc); two drive wheels (radius 0.033 m, 0.16 m apart) and a caster sit inside it.
     Other radii are obtained with loadURDF(globalScaling = radius / 0.225). -->
<robot name="hnrn_burger">
  <material name="body"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="plate"><color rgba="0.35 0.55 0.85 1"/></material>
  <material name="wheel"><color rgba="0.05 0.05 0.05 1"/></material>
  <material name="lidar"><color rgba="0.8 0.3 0.1 1"/></material>

  <link name="base_link">
    <inertial>
      <!-- centre of mass between the wheel axle and the caster, as on the Burger -->
      <origin xyz="-0.032 0 0.08"/>
      <mass value="1.0"/>
      <inertia ixx="0.0150" ixy="0" ixz="0" iyy="0.0150" iyz="0" izz="0.0253"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06"/>
      <geometry><cylinder radius="0.11" length="0.06"/></geometry>
      <material name="body"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.125"/>
      <geometry><cylinder radius="0.11" length="0.05"/></geometry>
      <material name="plate"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.175"/>
      <geometry><cylinder radius="0.035" length="0.03"/></geometry>
      <material name="lidar"/>
    </visual>
    <collision>
      <!-- from 2 cm above the floor (the wheels and the caster carry the base) to 0.19 m -->
      <origin xyz="0 0 0.105"/>
      <geometry><cylinder radius="0.225" length="0.17"/></geometry>
    </collision>
  </link>

  <link name="wheel_left_link">
    <inertial>
      <mass value="0.03"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="2e-5"/>
    </inertial>
    <visual>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="wheel"/>
    </visual>
    <collision>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
    </collision>
  </link>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.08 0.033"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="wheel_right_link">
    <inertial>
      <mass value="0.03"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="2e-5"/>
    </inertial>
    <visual>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="wheel"/>
    </visual>
    <collision>
      <origin rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
    </collision>
  </link>
  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.08 0.033"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="caster_link">
    <inertial>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.016"/></geometry>
      <material name="wheel"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.016"/></geometry>
    </collision>
  </link>
  <joint name="caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_link"/>
    <origin xyz="-0.08 0 0.016"/>
  </joint>
</robot>
