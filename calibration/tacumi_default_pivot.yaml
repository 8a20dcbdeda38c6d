date: '2026-12-13T04:36:58+00:00'
source_files:
- calibration/example_session/pivot_poses.json
n_samples: 40
n_inliers: 40
kind: pivot
p_tracker_tcp:
- -0.014983855556203459
- -0.07512413550102455
- -0.026086350171137966
p_world_pivot:
- 0.30011573934327396
- 0.2000832837686385
- 0.8999182293272179
residual_rms_mm: 1.0408755309718944
