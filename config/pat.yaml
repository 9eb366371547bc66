# pat: pointing, acquisition and tracking (docs/pat.md): the search pattern and the tracking
# controller of Fig 2, on the QPD's optical/qpd_signals; fsm_commander sums its pat/offset with
# the feed-forward when started with offset_source: pat (and pattern: none).
#   ros2 run lct_ff pat --ros-args --params-file config/pat.yaml
pat:
  ros__parameters:
    # hysteresis on the normalised QPD sum (Fig 7b): detect at >= acquire_threshold for
    # detect_samples readings; below loss_threshold for lost_after_s in track -> lost
    acquire_threshold: 0.3
    loss_threshold: 0.15
    detect_samples: 2
    track_confirm_s: 0.05
    lost_after_s: 0.05
    lost_hold_s: 0.05
    stale_after_s: 0.1           # no QPD reading this long: lost, WARN, the offset holds
    # the full search pattern (lct-ff bench --pat sets these from --fou-deg)
    pattern: spiral
    fou_half_angle_deg: 0.1
    pattern_pitch_deg: 0.031     # 2 x the 19.4 mdeg detection radius x (1 - 0.2 overlap)
    pattern_period_s: 0.0        # 0: the paper's 3.2 s at +-0.1 deg, scaled by the area
    reacq_fou_deg: 0.05          # after a loss: this smaller spiral first, around the last
    reacq_search_s: 4.0          # tracked direction, for this long, then the full pattern
    # the tracking PI (lct_ff.core.pat.design_pi for the mirror below; docs/fsm.md)
    kp: 0.2
    ki_per_s: 44.0
    rate_hz: 200.0
    mirror_bandwidth_hz: 100.0
    mirror_damping: 0.7
    loop_delay_s: 0.015
    offset_limit_deg: 1.4        # the mirror's ex-aperture range (y axis: 5 deg x sqrt2 / 5)
    min_phase_margin_deg: 30.0
    min_gain_margin_db: 6.0
    spot_sigma_deg: 0.01         # calibrated QPD spot width (0.4 x the 25 mdeg FOV)
    search_start_ns: 0
    frame_id: fsm
    qpd_frame_id: qpd
