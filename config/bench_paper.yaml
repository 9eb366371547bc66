# The simulated bench on the paper's Section IV.A motion (Eq 19, Table 2): the estimator
# experiment. The body swings by degrees against a fixed target, far outside the FSM's field of
# regard, so almost every FSM command is limited and the spot is off the QPD: use it for the
# attitude figures (`lct-ff bench --config config/bench_paper.yaml`). The default bench
# (config/bench.yaml) is the HIL experiment. The bench sets epoch_ns itself.
/**:
  ros__parameters:
    scenario: paper              # the motion shared by adcs_source and gyro_driver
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
