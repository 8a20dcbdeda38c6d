# Franka Emika Panda: example-robot-data's model, Franka's FCI limits ("control parameters").
# Units: rad, rad/s, rad/s^2, rad/s^3, Nm, Nm/s. See docs/CONVENTIONS.md and tacumi_transfer.robots.
name: panda
description: Franka Emika Panda (example-robot-data), TacUMI gripper at panda_link8
urdf: {package: example-robot-data, path: panda_description/urdf/panda.urdf}
srdf: {package: example-robot-data, path: panda_description/srdf/panda.srdf}
arm_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
locked_joints: [panda_finger_joint1, panda_finger_joint2]
flange: panda_link8
# The Franka hand: the TacUMI gripper replaces it (its links are dropped from the simulated arm and
# from the collision model); the gripper is bolted to the flange and touches these links by design.
hand_links: [panda_hand, panda_leftfinger, panda_rightfinger, panda_hand_tcp]
gripper_neighbours: [panda_link6, panda_link7, panda_link8]
home: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
libfranka: {robot: panda, versions: "<0.10"}
limits:
  source: "Franka Control Interface documentation, control parameters; libfranka rate limiter margins"
  q_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
  q_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
  dq_max: [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]
  ddq_max: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
  dddq_max: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
  tau_max: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
  dtau_max: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
  cartesian:
    translation: {velocity: 1.7, acceleration: 13.0, jerk: 6500.0}
    rotation: {velocity: 2.5, acceleration: 25.0, jerk: 12500.0}
  # libfranka's rate limiter keeps a margin on the velocity limit: dq_max - 1e-3 - lost_packets * 1 ms * ddq_max.
  libfranka_margin:
    velocity_epsilon: 1.0e-3
    lost_packets: 3
    control_period_s: 1.0e-3
