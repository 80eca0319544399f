<?xml version="1.0"?>
<!-- Paper B's 5-DOF upper-limb exoskeleton arm (right arm) with its wearer's arm:
     shoulder abduction/adduction, shoulder flexion/extension, elbow flexion/extension,
     forearm pronation/supination, wrist radial/ulnar deviation.
     Base frame: x forward, y left, z up; at q = 0 the arm hangs down.
     Upper arm and forearm values follow Winter's Dempster table for a 75 kg, 1.75 m man
     plus assumed exoskeleton parts; brackets and the hand bracket are assumed values.
     The distal forearm includes the pronation stage's ring bearing around the forearm
     (about 0.4 kg at 6 cm radius, hence izz = 0.0022 kg.m2).
     Small products of inertia and the rotated joint frames are deliberate: they are
     plausible for a real build and they exercise the general dynamics code. -->
<robot name="exo_arm5">
  <link name="base"/>
  <joint name="shoulder_abduction" type="revolute">
    <parent link="base"/>
    <child link="shoulder_bracket"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="1.6" effort="40" velocity="4"/>
  </joint>
  <link name="shoulder_bracket">
    <inertial>
      <origin xyz="0.02 0 -0.03" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.004" ixy="0.0002" ixz="-0.0003" iyy="0.005" iyz="0.0001" izz="0.003"/>
    </inertial>
  </link>
  <joint name="shoulder_flexion" type="revolute">
    <parent link="shoulder_bracket"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 -0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.8" upper="2.0" effort="40" velocity="4"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.1697" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.03993" ixy="0.0003" ixz="0" iyy="0.03993" iyz="-0.0002" izz="0.0025"/>
    </inertial>
  </link>
  <joint name="elbow_flexion" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm_proximal"/>
    <origin xyz="0 0 -0.32" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.05" upper="2.4" effort="25" velocity="5"/>
  </joint>
  <link name="forearm_proximal">
    <inertial>
      <origin xyz="0 0.005 -0.1" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0062" ixy="0" ixz="0.0001" iyy="0.0062" iyz="0" izz="0.0011"/>
    </inertial>
  </link>
  <joint name="forearm_pronation" type="revolute">
    <parent link="forearm_proximal"/>
    <child link="forearm_distal"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2" upper="1.2" effort="5" velocity="6"/>
  </joint>
  <link name="forearm_distal">
    <inertial>
      <origin xyz="0.003 0 -0.08" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.0034" ixy="0" ixz="0" iyy="0.0034" iyz="0" izz="0.0022"/>
    </inertial>
  </link>
  <joint name="wrist_deviation" type="revolute">
    <parent link="forearm_distal"/>
    <child link="hand_bracket"/>
    <origin xyz="0 0 -0.16" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.4" upper="0.5" effort="5" velocity="6"/>
  </joint>
  <link name="hand_bracket">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0012"/>
    </inertial>
  </link>
  <joint name="cuff" type="fixed">
    <parent link="hand_bracket"/>
    <child link="cuff"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
  </joint>
  <link name="cuff"/>
</robot>
