# optical_head: the emulated OGSE beacon and QPD, where the beam lands (docs/optical_head.md)
#   ros2 run lct_ff optical_head --ros-args --params-file config/optical_head.yaml
# The optical plant it emulates (mirror, telescope, mounting, DAC response) is the as-built one
# of plant_file (config/plant.yaml: nominal values and tolerances); it reads none of the
# commander's parameters. QPD values are illustrative, chosen from the paper's statements
# (Section II.A: divergence of tens of mdeg, FOV about ten times the divergence; Section IV.C:
# spot centred at the start), not from a device; the paper does not give its QPD's FOV.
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
    beacon_lab: [0.0, 0.0, 0.0]  # 0 = the line of sight at rest, identity attitude
    plant_file: ''               # '' = config/plant.yaml (the mechanical stops are there)
    frame_id: qpd
    dac_frame_id: fsm            # expected frame_id of fsm/dac (the input gate)
