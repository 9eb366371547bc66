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
    # the bench gyro as built (Eq 1): scale errors +0.4/-0.3/+0.2 %, non-orthogonality 1, -0.8,
    # 0.5 mrad and a 2, -1, 1.5 mrad mounting rotation (lct_ff.sim.gyro_model.gain_matrix), and
    # an offset of about 0.05 deg/s. The calibrator does not know them: calibration_file does
    gain_matrix: [1.003998369, 0.001504994, 0.001005505, -0.000492497, 0.996998389, 0.001994255,
                  -0.001804443, -0.001507455, 1.001997687]
    offset_rad_s: [0.0009, -0.0006, 0.0004]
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
    # the gyro's static calibration and the FSM mounting, fitted on data from this bench's
    # devices (remake after changing the gyro or config/plant.yaml):
    #   lct-ff calibrate bench --config config/bench.yaml
    calibration_file: bench_calibration.yaml
