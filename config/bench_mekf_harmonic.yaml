# The simulated bench with the harmonic-rate MEKF (`lct-ff bench --config config/bench_mekf_harmonic.yaml`;
# docs/estimation.md, "The harmonic rate model"): the Table 4
# case 2 manoeuvre (the filter is told nothing about it), the calibrator in static mode (the MEKF estimates the bias itself), and the
# propagator's MEKF publishing /lct/attitude_covariance. The ADCS source publishes each attitude
# 0.2 s after its sample time, stamped at the sample time: the MEKF applies it at its stamp and
# propagates the gyro samples that came in meanwhile again (mekf_adcs_latency_s stays 0 because
# the stamp is the validity time).
/**:
  ros__parameters:
    scenario: case2
    scenario_file: ''
    seed: 1
adcs_source:
  ros__parameters:
    adcs_rate_hz: 1.0
    reference_rate_hz: 200.0
    latency_s: 0.2
gyro_driver:
  ros__parameters:
    rate_hz: 200.0
gyro_calibrator:
  ros__parameters:
    mode: static
attitude_propagator:
  ros__parameters:
    method: mekf_harmonic
    # nothing about the motion: the filter runs the rate-state model until its 32 s gyro
    # window is full, then searches it for significant lines at every ADCS update (the
    # motion-neutral defaults); lct-ff calibrate estimator BAG -o estimator.yaml gives q_alpha
    # and the oscillator spread of a recording, loaded with a second --params-file
    mekf_adcs_latency_s: 0.0
    covariance_every_n: 1
bench:
  ros__parameters:
    duration_s: 45.0
    lead_s: 1.0
