# The simulated bench with the rate-model MEKF (`lct-ff bench --config config/bench_mekf_rate.yaml`;
# docs/estimation.md, "The rate model"): the Table 4
# case 2 manoeuvre, the calibrator in static mode (the MEKF estimates the bias itself), and the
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
    method: mekf_rate
    mekf_angular_accel_psd_rad2_s3: 3.5e-6   # the case 2 bursts: 2 sigma_accel^3 / sigma_jerk
    mekf_adcs_latency_s: 0.0
    covariance_every_n: 1
bench:
  ros__parameters:
    duration_s: 45.0
    lead_s: 1.0
