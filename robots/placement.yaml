# Default placement of the two Pandas relative to the task board (world = board frame, m, rad),
# found with `tacumi-transfer map --search-base` on the synthetic demos.
# Left arm beyond the board's far (+y) edge, right arm at the near (-y) side beyond the clips.
arms:
  left:  {xyz: [0.50, 0.50, 0.0], yaw: -2.2689}
  right: {xyz: [0.80, -0.60, 0.0], yaw: 1.5708}
