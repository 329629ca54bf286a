<?xml version="1.0"?>
<!-- The UR5e as ROS's ur_description lays it out (base_link, base_link_inertia turned half a turn, the controller's
     `base` below base_link, flange and tool0), typed for graphmatic_pl's example from UR's published e-Series
     dimensions: d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996 m; joint limits +-2 pi
     (multi-turn; the elbow +-pi), UR's effort and velocity, UR's published link masses. The collision shapes are
     stand-ins shaped like the UR5e's links (three meshes made by ../make_meshes.py, the rest primitives and a gripper
     box on tool0), not UR's meshes; the centres of mass and inertias are those of solid cylinders of those shapes
     (and of a 0.5 kg gripper box), stand-ins too; five links have visuals (the three meshes, a cylinder and a box),
     the rest none. -->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <visual>
      <geometry><mesh filename="package://ur5e/meshes/base.stl"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0 0 0.043" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00809033" ixy="0" ixz="0" iyy="0.00809033" iyz="0" izz="0.01125"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://ur5e/meshes/base.stl"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <visual>
      <geometry><mesh filename="package://ur5e/meshes/shoulder.stl"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.0104368" ixy="0" ixz="0" iyy="0.0104368" iyz="0" izz="0.0067698"/>
    </inertial>
    <collision>
      <geometry><mesh filename="package://ur5e/meshes/shoulder.stl" scale="1 1 1"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <visual>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </visual>
    <inertial>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.127164" ixy="0" ixz="0" iyy="0.127164" iyz="0" izz="0.0117486"/>
    </inertial>
    <collision>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.054" length="0.36"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.1961 0 0.007" rpy="0 1.5707963267948966 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.0377363" ixy="0" ixz="0" iyy="0.0377363" iyz="0" izz="0.00251017"/>
    </inertial>
    <collision>
      <origin xyz="-0.1961 0 0.007" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.042" length="0.30"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.007" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.00147275" ixy="0" ixz="0" iyy="0.00147275" iyz="0" izz="0.001096"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.09"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.0013975" ixy="0" ixz="0" iyy="0.0013975" iyz="0" izz="0.00104"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.09"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <visual>
      <geometry><mesh filename="package://ur5e/meshes/wrist3.stl" scale="1 1 1"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.000233448" ixy="0" ixz="0" iyy="0.000233448" iyz="0" izz="0.000369562"/>
    </inertial>
    <collision>
      <geometry><mesh filename="package://ur5e/meshes/wrist3.stl"/></geometry>
    </collision>
  </link>
  <link name="flange"/>
  <link name="tool0">
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0.5"/>
      <geometry><box size="0.06 0.09 0.12"/></geometry>
    </visual>
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0009375" ixy="0" ixz="0" iyy="0.00075" iyz="0" izz="0.0004875"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><box size="0.06 0.09 0.12"/></geometry>
    </collision>
  </link>
  <link name="base"/>
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.14"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.14"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.14"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="6.28"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="6.28"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="6.28"/>
  </joint>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
</robot>
