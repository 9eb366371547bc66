# The simulated bench (`lct-ff bench`): values shared by every node (/**) and per-node settings
# that override config/<node>.yaml. The bench sets epoch_ns itself.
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
