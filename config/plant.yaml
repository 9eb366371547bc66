# The as-built optical plant the optical head emulator runs (lct_ff.sim.plant, docs/optical_head.md).
# Each toleranced parameter is its nominal value (what the commander's config/fsm.yaml assumes)
# and a tolerance: the true value is nominal + tolerance * u, u uniform in [-1, 1] drawn from
# `seed` in this key order (a `true:` entry fixes the value instead). The commander never reads
# this file; it knows only the nominal values and what calibration recovers.
plant:
  seed: 20
  # nominal optical(FSM)-from-body axes (Eq 10's map), row-major, exact
  axis_map: [0, 0, 1, 0, 1, 0, -1, 0, 0]
  # as-built FSM/telescope mounting misalignment [alpha, beta, gamma] (Rx Ry Rz, deg): the
  # mount's machining and shimming; the Table 3 fit recovers it to ~15 mdeg
  mounting_deg: {nominal: [0.0, 0.0, 0.0], tolerance: [0.2, 0.2, 0.2]}
  # fold angle of the mirror mount (deg): an error tilts the beam off the telescope axis
  fold_angle_deg: {nominal: 45.0, tolerance: 0.02}
  # lean of the mirror's y hinge from the ideal axis (deg)
  non_orthogonality_deg: {nominal: 0.0, tolerance: 0.05}
  # telescope angular magnification (Eq 11) and its radial distortion k (1/rad^2):
  # phi = theta_int (1 + k |theta_int|^2) / M
  magnification: {nominal: 5.0, tolerance: 0.005}
  distortion_per_rad2: {nominal: 0.0, tolerance: 0.01}
  # true DAC polynomial per axis (Eq 18 form, code per rad^k): offset 20 codes, gain 0.3 %,
  # quadratic 2000 codes/rad^2, cubic 3 %
  dac_coeffs_x: {nominal: [32768.0, 343774.677, 0.0, -1500000.0],
                 tolerance: [20.0, 1031.3, 2000.0, 45000.0]}
  dac_coeffs_y: {nominal: [32768.0, 343774.677, 0.0, -1500000.0],
                 tolerance: [20.0, 1031.3, 2000.0, 45000.0]}
  dac_min: 0.0
  dac_max: 65535.0
  # mechanical stops per axis (deg) and the rated range the stops must stay outside
  stop_deg: {nominal: [5.3, 5.3], tolerance: [0.05, 0.05]}
  rated_range_deg: 5.0
