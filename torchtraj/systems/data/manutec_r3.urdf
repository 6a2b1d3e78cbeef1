<?xml version="1.0"?>
<!-- Manutec r3, first three joints. q = 0: both arms point straight up.
     Joint 1 turns about the vertical z axis; joints 2 and 3 are horizontal and parallel (y axis).
     Arm 2 is 0.5 m long, arm 3 with the tool 0.98 m. The shoulder (joint 2) sits at the origin. -->
<robot name="manutec_r3">
  <link name="base"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="tip"/>
  <joint name="q1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.97" upper="2.97" effort="1000" velocity="3.1"/>
  </joint>
  <joint name="q2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.01" upper="2.01" effort="1000" velocity="1.5"/>
  </joint>
  <joint name="q3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.86" upper="2.86" effort="1000" velocity="5.2"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="link3"/><child link="tip"/>
    <origin xyz="0 0 0.98" rpy="0 0 0"/>
  </joint>
</robot>
