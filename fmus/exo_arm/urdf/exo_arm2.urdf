<?xml version="1.0"?>
<!-- Paper A's 2-DOF planar exoskeleton arm with its wearer's upper arm and forearm.
     Joints turn about z, so with gravity along -z the arm moves in a horizontal plane.
     Masses and inertias: Winter's Dempster-table segments for a 75 kg, 1.75 m man plus
     assumed tubes and drives (see fmus/exo_arm/README.md). The values are written at
     full precision on purpose: these files are the reference for the pinocchio tests. -->
<robot name="exo_arm">
  <link name="base"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6" upper="2.2" effort="30" velocity="6"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.1697 0 0" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.03993" iyz="0" izz="0.03993"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.32 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.05" upper="2.6" effort="20" velocity="6"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.148 0 0" rpy="0 0 0"/>
      <mass value="2.3"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.02012" iyz="0" izz="0.02012"/>
    </inertial>
  </link>
  <joint name="cuff" type="fixed">
    <parent link="forearm"/>
    <child link="cuff"/>
    <origin xyz="0.28 0 0" rpy="0 0 0"/>
  </joint>
  <link name="cuff"/>
</robot>
