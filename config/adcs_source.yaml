# adcs_source (hexapod bridge): ADCS attitude at 1 Hz and the reference attitude (docs/nodes.md)
#   ros2 run lct_ff adcs_source --ros-args --params-file config/adcs_source.yaml
adcs_source:
  ros__parameters:
    backend: sim                 # sim | hexapod (lct_ff.drivers)
    scenario: paper              # paper (Eq 19) | case1 | case2 | turntable | hold | file
    scenario_file: ''            # with scenario: file
    adcs_rate_hz: 1.0            # 0.1 .. 10 Hz
    reference_rate_hz: 200.0     # >= 200 Hz, an integer multiple of adcs_rate_hz
    knowledge_noise_rad: 0.0     # ADCS knowledge error, 1-sigma per axis
    latency_s: 0.0               # ADCS published this long after its sample time
    epoch_ns: 0                  # common epoch of the simulated motion; 0 = start-up time
    seed: 1
    reference_frame: hexapod
