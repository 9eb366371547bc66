# gyro_driver: raw IAM-20380 rates (rad/s, sensor frame) and temperature (docs/nodes.md)
#   ros2 run lct_ff gyro_driver --ros-args --params-file config/gyro_driver.yaml
gyro_driver:
  ros__parameters:
    backend: sim                 # sim | serial (lct_ff.drivers)
    scenario: paper              # must match adcs_source
    scenario_file: ''
    rate_hz: 200.0               # 10 .. 1000 Hz
    temperature_rate_hz: 10.0
    epoch_ns: 0                  # common epoch shared with adcs_source; 0 = start-up time
    seed: 1
    fine_step_s: 0.0001          # sensor dynamics simulated on this step (divides 1/rate_hz)
    block_s: 0.05                # samples generated this far ahead
    temperature_c: 25.0
    # IAM-20380 model (lct_ff.sim.gyro_model.GyroModelConfig), the paper's values
    natural_frequency_hz: 1000.0
    damping: 0.707
    lowpass_hz: 177.0
    noise_psd_dps2_per_hz: 0.0004   # (0.02 deg/s/sqrt(Hz))^2
    noise_ts_s: 0.005
    gain_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    offset_rad_s: [0.0, 0.0, 0.0]
    offset_temp_coeff_rad_s_per_k: [0.0, 0.0, 0.0]
    reference_temperature_c: 25.0
    full_scale_dps: 250
    quantise: true
    saturate: true
    dynamics: true
    frame_id: gyro
