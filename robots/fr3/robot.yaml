# Franka Research 3: franka_description's URDF (robots/fr3/fr3.urdf, Apache-2.0, see NOTICE), Franka's
# FCI limits for the FR3 ("Robot and interface specifications", control parameters).
# Units: rad, rad/s, rad/s^2, rad/s^3, Nm, Nm/s. See docs/CONVENTIONS.md and tacumi_transfer.robots.
name: fr3
description: Franka Research 3 (franka_description), TacUMI gripper at fr3_link8
urdf: {path: fr3.urdf}
srdf: {path: fr3.srdf}
arm_joints: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
locked_joints: [fr3_finger_joint1, fr3_finger_joint2]
flange: fr3_link8
# The Franka hand: the TacUMI gripper replaces it, as on the Panda.
hand_links: [fr3_hand, fr3_leftfinger, fr3_rightfinger, fr3_hand_tcp]
gripper_neighbours: [fr3_link6, fr3_link7, fr3_link8]
home: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
libfranka: {robot: fr3, versions: ">=0.10"}
limits:
  source: "Franka Control Interface documentation, FR3 control parameters (constant joint velocity limits; the FR3's position-dependent velocity limits are not modelled)"
  q_max: [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159]
  q_min: [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159]
  dq_max: [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]
  ddq_max: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  dddq_max: [5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0]
  tau_max: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
  dtau_max: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
  cartesian:
    translation: {velocity: 3.0, acceleration: 9.0, jerk: 4500.0}
    rotation: {velocity: 2.5, acceleration: 17.0, jerk: 8500.0}
  libfranka_margin:
    velocity_epsilon: 1.0e-3
    lost_packets: 3
    control_period_s: 1.0e-3
