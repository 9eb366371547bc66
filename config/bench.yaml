# The simulated bench (`lct-ff bench`), by default the paper's HIL experiment (Section IV.C.2,
# Fig 7): manoeuvres within 1 deg at up to 0.1 deg/s and 0.4 deg/s^2, starting with the spot
# centred on the QPD (scenario hil, lct_ff.sim.hil_experiment.HilManoeuvre); the optical head
# emulator reports where the beam lands. Values shared by every node (/**) and per-node
# settings that override config/<node>.yaml. The bench sets epoch_ns itself. The Section IV.A
# motion (Eq 19): --config config/bench_paper.yaml.
/**:
  ros__parameters:
    scenario: hil                # the motion shared by adcs_source, gyro_driver, optical_head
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
    duration_s: 30.0             # from the epoch; run twice (feed-forward on, then off)
    lead_s: 1.0                  # the epoch this long after every node has joined the graph
