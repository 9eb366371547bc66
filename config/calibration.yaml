# Default static gyro calibration (Eq 2: omega_cal = C (omega_raw + b)) for the gyro_calibrator
# node: the identity (C = I, b = 0). The paper's Eq 23 values belong to one CubeISL unit on one
# bench, whose logged reference axes had the opposite handedness (det C = -1.013); shipping them
# as a default would silently reflect the z axis of any other gyro. Replace this file with the
# output of `lct-ff calibrate static --input run.csv --output config/calibration.yaml`.
gyro_calibrator:
  ros__parameters:
    static_c: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    static_b_rad_s: [0.0, 0.0, 0.0]
