# optical_head: the emulated OGSE beacon and QPD, where the beam lands (docs/optical_head.md)
#   ros2 run lct_ff optical_head --ros-args --params-file config/optical_head.yaml
# The FSM chain parameters (DAC polynomial, telescope, fold angle, axis map) default to
# config/fsm.yaml's values; the bench copies the fsm_commander's. Values are illustrative,
# chosen from the paper's statements (Section II.A: divergence of tens of mdeg, FOV about ten
# times the divergence; Section IV.C: spot centred at the start), not from a device.
optical_head:
  ros__parameters:
    backend: sim                 # the scenario's exact motion from the epoch
    scenario: hil                # must match adcs_source / gyro_driver
    scenario_file: ''
    rate_hz: 200.0               # the gyro rate
    epoch_ns: 0                  # common epoch (the bench sets it); 0 = start-up time
    seed: 1                      # sum-signal noise
    eval_delay_s: 0.05           # read each grid point this long after it
    fsm_timeout_s: 0.1           # older last FSM command: reading invalid, not in FOV
    fov_half_angle_deg: 0.025    # QPD FOV half-angle, ex-aperture (the acquisition model's)
    tracking_threshold: 0.3      # in FOV when the normalised sum signal >= this (Fig 7b)
    qpd_noise: 0.02              # sum-signal noise (the acquisition model's)
    mirror_bandwidth_hz: 100.0   # second-order mirror response
    mirror_damping: 0.7
    mirror_stop_deg: 0.0         # 0 = theta_mech_max_deg
    beacon_lab: [0.0, 0.0, 0.0]  # 0 = on the boresight at the identity attitude
    frame_id: qpd
