# attitude_propagator: ADCS attitude propagated with the calibrated gyro (docs/nodes.md)
#   ros2 run lct_ff attitude_propagator --ros-args --params-file config/attitude_propagator.yaml
attitude_propagator:
  ros__parameters:
    method: quaternion           # quaternion (Eq 6-7) | linear (Eq 4-5)
    adcs_max_age_s: 1.5          # older ADCS = stale: keep propagating, report DEGRADED
    gyro_max_gap_s: 0.05         # a longer gap between gyro stamps is counted
    replay_window_s: 2.0         # gyro history for re-propagating after a late ADCS update
    frame_id: lct_body
