<?xml version="1.0" encoding="utf-8"?>
<!-- The micro-macro manipulator of the seed paper (Table 1; docs/method.md, "The example robot").
     Planar arm in the vertical x-y plane, joint axes along z, gravity along -y.
     link1 and link2 are the flexible macro arm (uniform Euler-Bernoulli beams, one assumed mode
     each); link3 and link4 are the rigid micro arm. Motors and payload are point masses. -->
<robot name="micro_macro_4link">
  <material name="beam"><color rgba="0.55 0.60 0.70 1"/></material>
  <material name="micro"><color rgba="0.85 0.45 0.15 1"/></material>
  <material name="motor"><color rgba="0.20 0.20 0.25 1"/></material>
  <material name="payload"><color rgba="0.15 0.55 0.25 1"/></material>

  <link name="base">
    <visual><geometry><cylinder radius="0.08" length="0.06"/></geometry><material name="motor"/></visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="2000" velocity="5"/>
  </joint>
  <!-- uniform beam, 10 kg, 1.0 m: I about the COM = m L^2 / 12 in bending -->
  <link name="link1">
    <inertial><origin xyz="0.5 0 0" rpy="0 0 0"/><mass value="10"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.8333333333333334" iyz="0" izz="0.8333333333333334"/></inertial>
    <visual><origin xyz="0.5 0 0" rpy="0 0 0"/><geometry><box size="1.0 0.04 0.04"/></geometry><material name="beam"/></visual>
  </link>
  <joint name="motor2_mount" type="fixed">
    <parent link="link1"/><child link="motor2"/><origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="motor2">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><sphere radius="0.06"/></geometry><material name="motor"/></visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="5"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.5 0 0" rpy="0 0 0"/><mass value="10"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.8333333333333334" iyz="0" izz="0.8333333333333334"/></inertial>
    <visual><origin xyz="0.5 0 0" rpy="0 0 0"/><geometry><box size="1.0 0.04 0.04"/></geometry><material name="beam"/></visual>
  </link>
  <joint name="motor3_mount" type="fixed">
    <parent link="link2"/><child link="motor3"/><origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="motor3">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="3"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><sphere radius="0.05"/></geometry><material name="motor"/></visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="500" velocity="10"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0.125 0 0" rpy="0 0 0"/><mass value="2.5"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 0 0"/><geometry><box size="0.25 0.03 0.03"/></geometry><material name="micro"/></visual>
  </link>
  <joint name="motor4_mount" type="fixed">
    <parent link="link3"/><child link="motor4"/><origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="motor4">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><sphere radius="0.04"/></geometry><material name="motor"/></visual>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="500" velocity="10"/>
  </joint>
  <!-- Table 1 prints I = 0.13 kg m^2 for link 4 (10x a uniform rod's m L^2 / 12): kept as printed -->
  <link name="link4">
    <inertial><origin xyz="0.125 0 0" rpy="0 0 0"/><mass value="2.5"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.13" iyz="0" izz="0.13"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 0 0"/><geometry><box size="0.25 0.03 0.03"/></geometry><material name="micro"/></visual>
  </link>
  <joint name="payload_mount" type="fixed">
    <parent link="link4"/><child link="payload"/><origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="payload">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="10"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><sphere radius="0.07"/></geometry><material name="payload"/></visual>
  </link>
  <joint name="end_effector_mount" type="fixed">
    <parent link="link4"/><child link="end_effector"/><origin xyz="0.25 0 0" rpy="0 0 0"/>
  </joint>
  <link name="end_effector"/>

  <!-- micromacro data (ignored by plain URDF tools) -->
  <gravity xyz="0 -9.81 0"/>
  <flexible link="link1" EI="1120.0" modes="1" shape="clamped-free" segments="8" damping="0.02"/>
  <flexible link="link2" EI="560.0" modes="1" shape="clamped-free" segments="8" damping="0.02"/>
</robot>
