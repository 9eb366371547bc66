# gyro_calibrator: Eq 2 static calibration + Eq 3 online bias (docs/nodes.md). The static C, b
# live in config/calibration.yaml (written by `lct-ff calibrate static`); load both:
#   ros2 run lct_ff gyro_calibrator --ros-args --params-file config/calibration.yaml \
#       --params-file config/gyro_calibrator.yaml
gyro_calibrator:
  ros__parameters:
    mode: online_limited         # static | online | online_limited
    window_updates: 10           # accepted bias samples averaged
    rate_change_threshold_rad_s: 0.000349066  # 0.02 deg/s (online_limited gate)
    max_gap_s: 0.05
    max_interval_s: 5.0
    frame_id: lct_body
