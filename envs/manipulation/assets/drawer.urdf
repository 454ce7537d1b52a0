<?xml version="1.0"?>
<!-- A cabinet with one drawer and a bar handle (EquiDreamer, envs/manipulation; pybullet_data has none).

The base frame sits on the table top at the cabinet's centre; the drawer slides out along +x
(joint "drawer", 0 closed, 0.1 m fully out). The cabinet is one solid box: links of one body do
not collide in pybullet unless asked to, so the drawer's tray slides through it. The handle bar
stands 0.024 m in front of the drawer's face, room for one finger behind it.
-->
<robot name="drawer">
  <link name="cabinet">
    <inertial><origin xyz="0 0 0.03"/><mass value="1"/><inertia ixx="2e-3" iyy="2e-3" izz="3e-3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.12 0.14 0.06"/></geometry></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.12 0.14 0.06"/></geometry></collision>
  </link>
  <link name="drawer">
    <inertial>
      <origin xyz="0.02 0 0.025"/><mass value="0.3"/>
      <inertia ixx="5e-4" iyy="5e-4" izz="5e-4" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <!-- tray (hidden in the cabinet while closed), front panel, handle posts and bar -->
    <visual><origin xyz="0.005 0 0.021"/><geometry><box size="0.11 0.12 0.04"/></geometry></visual>
    <collision><origin xyz="0.005 0 0.021"/><geometry><box size="0.11 0.12 0.04"/></geometry></collision>
    <visual><origin xyz="0.065 0 0.03"/><geometry><box size="0.01 0.14 0.058"/></geometry></visual>
    <collision><origin xyz="0.065 0 0.03"/><geometry><box size="0.01 0.14 0.058"/></geometry></collision>
    <visual><origin xyz="0.082 0.035 0.03"/><geometry><box size="0.024 0.01 0.01"/></geometry></visual>
    <collision><origin xyz="0.082 0.035 0.03"/><geometry><box size="0.024 0.01 0.01"/></geometry></collision>
    <visual><origin xyz="0.082 -0.035 0.03"/><geometry><box size="0.024 0.01 0.01"/></geometry></visual>
    <collision><origin xyz="0.082 -0.035 0.03"/><geometry><box size="0.024 0.01 0.01"/></geometry></collision>
    <visual><origin xyz="0.1 0 0.03"/><geometry><box size="0.012 0.08 0.012"/></geometry></visual>
    <collision><origin xyz="0.1 0 0.03"/><geometry><box size="0.012 0.08 0.012"/></geometry></collision>
  </link>
  <joint name="drawer" type="prismatic">
    <parent link="cabinet"/><child link="drawer"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="100" velocity="1"/>
  </joint>
</robot>
