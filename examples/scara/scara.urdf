<?xml version="1.0"?>
<!-- A SCARA-like arm (not a vendor's model; written by hand for the examples and tests): two revolute joints about
     vertical axes (links of 0.3 m and 0.25 m, the second 2 cm above the first), a prismatic quill sliding down along
     -z over 0.18 m, and a multi-turn revolute flange about it (+-2 pi). Collision shapes of primitives: the column, the
     two arms as boxes, the quill and the flange as cylinders; no meshes, no visuals, no masses. -->
<robot name="scara_test">
  <link name="base_link">
    <collision><origin xyz="0 0 0.16" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.32"/></geometry></collision>
  </link>
  <link name="link_1">
    <collision><origin xyz="0.15 0 0" rpy="0 0 0"/><geometry><box size="0.42 0.09 0.04"/></geometry></collision>
  </link>
  <link name="link_2">
    <collision><origin xyz="0.125 0 0.02" rpy="0 0 0"/><geometry><box size="0.35 0.08 0.04"/></geometry></collision>
  </link>
  <link name="quill">
    <collision><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><cylinder radius="0.012" length="0.1"/></geometry></collision>
  </link>
  <link name="flange">
    <collision><origin xyz="0 0 -0.01" rpy="0 0 0"/><geometry><cylinder radius="0.03" length="0.02"/></geometry></collision>
  </link>
  <link name="tool0"/>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/><child link="link_1"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.53" upper="2.53" effort="40" velocity="7.3"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link_1"/><child link="link_2"/>
    <origin xyz="0.3 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.61" upper="2.61" effort="20" velocity="7.3"/>
  </joint>
  <joint name="quill_joint" type="prismatic">
    <parent link="link_2"/><child link="quill"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.18" effort="200" velocity="1.1"/>
  </joint>
  <joint name="flange_joint" type="revolute">
    <parent link="quill"/><child link="flange"/>
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" effort="5" velocity="24"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="flange"/><child link="tool0"/>
    <origin xyz="0 0 -0.02" rpy="3.141592653589793 0 0"/>
  </joint>
</robot>
