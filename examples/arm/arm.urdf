<?xml version="1.0"?>
<robot name="example_arm">
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.1"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <link name="boom">
    <collision>
      <geometry>
        <mesh filename="package://example_arm/meshes/boom.stl" scale="0.001 0.001 0.001"/>
      </geometry>
    </collision>
  </link>
  <link name="gripper">
    <collision>
      <origin xyz="0.05 0 0"/>
      <geometry><box size="0.1 0.02 0.02"/></geometry>
    </collision>
  </link>
  <link name="finger_a">
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.03 0.01 0.01"/></geometry></collision>
  </link>
  <link name="finger_b">
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.03 0.01 0.01"/></geometry></collision>
  </link>
  <joint name="turn" type="continuous">
    <parent link="base_link"/><child link="boom"/>
    <origin xyz="0 0 0.12"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="tilt" type="revolute">
    <parent link="boom"/><child link="gripper"/>
    <origin xyz="0.4 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.5" effort="10" velocity="1"/>
  </joint>
  <joint name="finger_a" type="prismatic">
    <parent link="gripper"/><child link="finger_a"/>
    <origin xyz="0 0.01 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.02" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_b" type="prismatic">
    <parent link="gripper"/><child link="finger_b"/>
    <origin xyz="0 -0.01 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.02" upper="0" effort="1" velocity="1"/>
    <mimic joint="finger_a" multiplier="-1"/>
  </joint>
</robot>
