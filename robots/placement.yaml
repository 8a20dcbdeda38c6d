# Default placement of the two Pandas relative to the task board (world = board frame, m, rad),
# found by the placement score of `tacumi-transfer map --search-base` (mapping/placement.py) on the
# development demos (seed 0, 5 demos): every frame reached, no frame with a joint at its limit,
# smallest joint margin 0.30 rad, no arm-arm collision. The earlier left base, (0.50, 0.50) facing
# -130 deg, started the left wrist (joint 7) at 2.38 rad, 0.5 rad from its limit: every demo's
# twists wound it to the limit, the arm swung round and hit the right arm.
# Left arm at the board's left end beyond its far (+y) edge, right arm at the near (-y) side.
arms:
  left:  {xyz: [-0.10, 0.45, 0.0], yaw: 0.0}
  right: {xyz: [0.80, -0.60, 0.0], yaw: 1.5708}
