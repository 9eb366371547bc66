# The simulated bench on the Section IV.C hexapod manoeuvre (Table 4 case 2): the body stays
# within the FSM range, so the feed-forward command is not saturated (`lct-ff bench --config`).
/**:
  ros__parameters:
    scenario: case2              # Table 4 case 2: bursts within 1 deg, <= 0.1 deg/s, 0.4 deg/s^2
    scenario_file: ''
    seed: 1
adcs_source:
  ros__parameters:
    adcs_rate_hz: 1.0
    reference_rate_hz: 200.0     # = the gyro rate, so every estimate has a truth sample
gyro_driver:
  ros__parameters:
    rate_hz: 200.0
gyro_calibrator:
  ros__parameters:
    mode: online_limited
attitude_propagator:
  ros__parameters:
    method: quaternion
bench:
  ros__parameters:
    duration_s: 45.0             # from the epoch; the README's first command finishes in ~1 min
    lead_s: 1.0                  # the epoch this long after every node has joined the graph
