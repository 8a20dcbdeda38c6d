<?xml version="1.0"?>
<!-- TacUMI-style handheld gripper (simplified primitives; SI units).
     Frames as in docs/CONVENTIONS.md: handle (flange-shaped interface, identical to
     panda_link8 when mounted), ft_sensor ({G}, SensONE-class measurement frame),
     tracker (Vive tracker on the top cover), tcp (between the fingertip pads),
     tactile (gel surface of the GelSight-Mini-class sensor in the left finger).
     Masses: handle 0.30 kg, F/T sensor 0.12 kg (half each side of the measurement
     frame), gripper body with rack-and-pinion 0.52 kg, fingers 0.05 kg each,
     tactile sensor 0.03 kg, tracker 0.089 kg. -->
<robot name="tacumi_gripper">
  <link name="handle">
    <inertial><origin xyz="0 0 0.015"/><mass value="0.30"/>
      <inertia ixx="4.0e-4" iyy="4.0e-4" izz="3.8e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.0315" length="0.030"/></geometry></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.0315" length="0.030"/></geometry></collision>
  </link>
  <link name="ft_sensor_base">
    <inertial><origin xyz="0 0 0.0"/><mass value="0.06"/>
      <inertia ixx="2.0e-5" iyy="2.0e-5" izz="3.0e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.009"/><geometry><cylinder radius="0.035" length="0.018"/></geometry></visual>
  </link>
  <joint name="handle_to_ft_sensor_base" type="fixed">
    <parent link="handle"/><child link="ft_sensor_base"/><origin xyz="0 0 0.030"/>
  </joint>
  <!-- The measurement frame {G}: everything below this joint is the sensed payload. -->
  <link name="ft_sensor">
    <inertial><origin xyz="0 0 0.009"/><mass value="0.06"/>
      <inertia ixx="2.0e-5" iyy="2.0e-5" izz="3.0e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.009"/><geometry><cylinder radius="0.035" length="0.018"/></geometry></visual>
  </link>
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="ft_sensor_base"/><child link="ft_sensor"/><origin xyz="0 0 0.018"/>
  </joint>
  <link name="gripper_body">
    <inertial><origin xyz="0.0 0.005 0.045"/><mass value="0.52"/>
      <inertia ixx="1.1e-3" iyy="9.0e-4" izz="6.0e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.045"/><geometry><box size="0.09 0.06 0.09"/></geometry></visual>
    <collision><origin xyz="0 0 0.045"/><geometry><box size="0.09 0.06 0.09"/></geometry></collision>
  </link>
  <joint name="ft_sensor_to_body" type="fixed">
    <parent link="ft_sensor"/><child link="gripper_body"/><origin xyz="0 0 0.018"/>
  </joint>
  <!-- Vive tracker on the top cover, puck face pointing up (+y of the body), rotated. -->
  <link name="tracker">
    <inertial><origin xyz="0 0 0.012"/><mass value="0.089"/>
      <inertia ixx="5.0e-5" iyy="5.0e-5" izz="8.0e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.012"/><geometry><cylinder radius="0.035" length="0.024"/></geometry></visual>
  </link>
  <joint name="body_to_tracker" type="fixed">
    <parent link="gripper_body"/><child link="tracker"/>
    <origin xyz="0.0 0.030 0.060" rpy="-1.5707963267948966 0 0.5235987755982988"/>
  </joint>
  <link name="finger_left">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.05"/>
      <inertia ixx="2.0e-5" iyy="2.0e-5" izz="4.0e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.025 0.06"/></geometry></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.025 0.06"/></geometry></collision>
  </link>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="gripper_body"/><child link="finger_left"/><origin xyz="0.006 0 0.090"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="40" velocity="0.2"/>
  </joint>
  <link name="finger_right">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.05"/>
      <inertia ixx="2.0e-5" iyy="2.0e-5" izz="4.0e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.025 0.06"/></geometry></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.012 0.025 0.06"/></geometry></collision>
  </link>
  <joint name="finger_right_joint" type="prismatic">
    <parent link="gripper_body"/><child link="finger_right"/><origin xyz="-0.006 0 0.090"/>
    <axis xyz="-1 0 0"/><limit lower="0" upper="0.04" effort="40" velocity="0.2"/>
  </joint>
  <!-- GelSight-Mini-class sensor in the left fingertip slot; gel faces the other finger (-x). -->
  <link name="tactile">
    <inertial><origin xyz="0 0 0"/><mass value="0.03"/>
      <inertia ixx="3.0e-6" iyy="3.0e-6" izz="3.0e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="finger_left_to_tactile" type="fixed">
    <parent link="finger_left"/><child link="tactile"/>
    <origin xyz="-0.006 0 0.045" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <link name="tcp"/>
  <joint name="body_to_tcp" type="fixed">
    <parent link="gripper_body"/><child link="tcp"/><origin xyz="0 0 0.135"/>
  </joint>
</robot>
