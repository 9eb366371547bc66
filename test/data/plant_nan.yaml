# a plant file with a non-finite DAC coefficient (test_nodes_params)
plant:
  seed: 20
  axis_map: [0, 0, 1, 0, 1, 0, -1, 0, 0]
  mounting_deg:
    nominal: [0.0, 0.0, 0.0]
    tolerance: [0.2, 0.2, 0.2]
  fold_angle_deg: {nominal: 45.0, tolerance: 0.02}
  non_orthogonality_deg: {nominal: 0.0, tolerance: 0.05}
  magnification: {nominal: 5.0, tolerance: 0.005}
  distortion_per_rad2: {nominal: 0.0, tolerance: 0.01}
  dac_coeffs_x:
    nominal: [32768.0, 343774.677, 0.0, .nan]
    tolerance: [20.0, 1031.3, 2000.0, 45000.0]
  dac_coeffs_y:
    nominal: [32768.0, 343774.677, 0.0, -1500000.0]
    tolerance: [20.0, 1031.3, 2000.0, 45000.0]
  dac_min: 0.0
  dac_max: 65535.0
  stop_deg:
    nominal: [5.3, 5.3]
    tolerance: [0.05, 0.05]
  rated_range_deg: 5.0
