<?xml version="1.0" encoding="utf-8"?>
<!-- The spin-up maneuver's beam (Kane, Ryan and Banerjee 1987, J. Guidance 10(2); the parameters
     of Simo and Vu-Quoc 1986/87): one uniform Euler-Bernoulli beam, L = 10 m, EI = 1.4e4 N m^2,
     rho A = 1.2 kg/m (12 kg), clamped to a hub turning about the vertical z axis; no gravity
     (load with gravity=False). The beam lies along x and bends in the x-y plane (about z).
     Validation: docs/validation-open-plant.md, tests/test_spinup.py. -->
<robot name="spinup_beam">
  <material name="beam"><color rgba="0.55 0.60 0.70 1"/></material>
  <material name="hub"><color rgba="0.20 0.20 0.25 1"/></material>

  <!-- the hub: massless (the motion is prescribed, its inertia only adds to the hub torque) -->
  <link name="base">
    <visual><geometry><cylinder radius="0.3" length="0.2"/></geometry><material name="hub"/></visual>
  </link>

  <!-- continuous: the loader makes it a revolute joint with limits +-1e3 rad (the run turns
       105 rad in 25 s) -->
  <joint name="hub" type="continuous">
    <parent link="base"/><child link="beam"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1e4" velocity="10"/>
  </joint>

  <!-- uniform rod, m = rho A L = 12 kg, centre of mass at L / 2 = 5 m: m L^2 / 12 = 100 kg m^2
       in bending, no axial inertia (a thin rod). The expansion (model/expand.py) spreads the
       mass uniformly: each of the N segments carries m / N at its own centre and keeps the
       remainder of this inertia, (m / N) (L / N)^2 / 12, a uniform rod of length L / N. -->
  <link name="beam">
    <inertial><origin xyz="5.0 0 0" rpy="0 0 0"/><mass value="12.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="100.0" iyz="0" izz="100.0"/></inertial>
    <visual><origin xyz="5.0 0 0" rpy="0 0 0"/><geometry><box size="10.0 0.1 0.1"/></geometry><material name="beam"/></visual>
  </link>

  <!-- the free end, x = L = 10 m (also the beam length: the distance to its child joint) -->
  <joint name="tip_joint" type="fixed">
    <parent link="beam"/><child link="tip"/><origin xyz="10.0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>

  <!-- micromacro data (ignored by plain URDF tools). Three clamped-free modes on 40 segments:
       the locked-hub frequencies 3.79756, 23.8164, 66.7999 rad/s against Euler-Bernoulli's
       (b_i L)^2 sqrt(EI / (rho A L^4)) = 3.79773, 23.8000, 66.6406 rad/s (b_i L = 1.8751,
       4.6941, 7.8548): -0.004 %, +0.07 %, +0.24 % (the chain's error ~ (b_i L / N)^2 / 12);
       the spin-up's tip deflection changes by 0.017 % of its peak from 40 to 64 segments. -->
  <flexible link="beam" EI="1.4e4" modes="3" shape="clamped-free" segments="40"/>
</robot>
