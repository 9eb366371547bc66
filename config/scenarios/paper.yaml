# Section IV.A of the paper (Table 2): Eq 19 damped sinusoid, 800 s, 1 Hz ADCS, 200 Hz gyro.
# `lct-ff simulate --scenario paper --scenario-file THIS_FILE` overrides the built-in values
# with any of the keys below (all optional); unknown keys are an error.
scenario:
  amplitude_rad_s: 0.2          # G
  frequency_rad_s: 0.1          # f
  phase_rad: [0.0, 5.0, -5.0]   # Φ for the x, y, z body rates
  damping_per_s: 0.01           # d
  duration_s: 800.0
  dt_truth_s: 1.0e-4            # truth grid (the paper's simulation step)
  adcs_period_s: 1.0            # ADCS update = truth at t = 0, 1, 2, ... s
  seed: 1                       # gyro noise
  windows_s:                    # [start, end) in s
    full: [0.0, 800.0]
    dynamic: [0.0, 400.0]
    tracking: [400.0, 800.0]
  gyro:                         # IAM-20380 model (lct_ff.sim.gyro_model.GyroModelConfig)
    natural_frequency_hz: 1000.0
    damping: 0.707
    lowpass_hz: 177.0
    noise_psd_dps2_per_hz: 0.0004   # 0.02² (deg/s)²/Hz
    noise_ts_s: 0.005
    sample_rate_hz: 200.0
    full_scale_dps: 250
    quantise: true
    saturate: true
