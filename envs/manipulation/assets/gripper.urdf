<?xml version="1.0"?>
<!-- A parallel-jaw gripper on a massless Cartesian gantry (EquiDreamer, envs/manipulation).

The gantry joints x, y, z, yaw carry no geometry, so only the palm and the two fingers are drawn
(cheap to render, shared/notes/facts.md) and position control tracks exactly, unlike a free base
held by a constraint, which sags under gravity. Joint z is the height of the fingertips above the
table top; the finger joints are the half-opening (0 closed, 0.04 m fully open). Boxes only: the
gripper looks the same after a half turn, so its yaw matters modulo pi. The carriages weigh almost
nothing: carriage x carries carriage y, and any weight there makes moves along x and y differ, which
breaks the quarter-turn symmetry of the dynamics (see python -m envs.audit task=block_pulling).
-->
<robot name="gantry_gripper">
  <link name="world"/>
  <link name="carriage_x">
    <inertial><mass value="1e-5"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="carriage_y">
    <inertial><mass value="1e-5"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="carriage_z">
    <inertial><mass value="1e-5"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="palm">
    <inertial>
      <origin xyz="0 0 0.06"/><mass value="0.3"/>
      <inertia ixx="5e-5" iyy="5e-5" izz="5e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0 0.06"/><geometry><box size="0.03 0.03 0.02"/></geometry></visual>
    <collision><origin xyz="0 0 0.06"/><geometry><box size="0.03 0.03 0.02"/></geometry></collision>
  </link>
  <link name="finger_left">
    <inertial>
      <origin xyz="0 0.005 0.025"/><mass value="0.05"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0.005 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></visual>
    <collision><origin xyz="0 0.005 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <link name="finger_right">
    <inertial>
      <origin xyz="0 -0.005 0.025"/><mass value="0.05"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 -0.005 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></visual>
    <collision><origin xyz="0 -0.005 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <joint name="x" type="prismatic">
    <parent link="world"/><child link="carriage_x"/><axis xyz="1 0 0"/>
    <limit lower="-0.2" upper="0.2" effort="30" velocity="1"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="carriage_x"/><child link="carriage_y"/><axis xyz="0 1 0"/>
    <limit lower="-0.2" upper="0.2" effort="30" velocity="1"/>
  </joint>
  <joint name="z" type="prismatic">
    <parent link="carriage_y"/><child link="carriage_z"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.25" effort="30" velocity="1"/>
  </joint>
  <joint name="yaw" type="continuous">
    <parent link="carriage_z"/><child link="palm"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="finger_left" type="prismatic">
    <parent link="palm"/><child link="finger_left"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
  <joint name="finger_right" type="prismatic">
    <parent link="palm"/><child link="finger_right"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
</robot>
