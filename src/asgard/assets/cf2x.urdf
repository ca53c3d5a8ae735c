<?xml version="1.0"?>
<!--
  asgard's own minimal model of the Crazyflie 2.x in X configuration (CF2X), written for the PyBullet parity
  test (tests/test_pybullet_parity.py). One rigid base link: mass, diagonal inertia about the body origin and
  a collision cylinder centred on the origin. The values must equal asgard.sim.params.QuadrotorParams'
  defaults (a test parses this file and checks them). The propellers are not links: the parity test applies
  each propeller's force at QuadrotorParams.prop_positions on the base link.
  Load it with pybullet.URDF_USE_INERTIA_FROM_FILE so PyBullet keeps the inertia below.
-->
<robot name="asgard_cf2x">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="1.4e-5" ixy="0.0" ixz="0.0" iyy="1.4e-5" iyz="0.0" izz="2.17e-5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.025"/>
      </geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.025"/>
      </geometry>
    </collision>
  </link>
</robot>
