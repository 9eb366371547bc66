# FSM feed-forward chain (Eq 8-18), limits and search pattern: lct_ff.core.fsm / patterns.
# Loaded by FsmChainConfig.from_params() and pattern_from_params(), and usable directly as the
# fsm_commander node's parameter file. Angles in degrees where the key says _deg.
# Default DAC polynomial: a 16-bit DAC centred at 32768, ±5 deg mechanical ≈ ±30000 codes with
# a mild cubic (illustrative; fit yours with `lct-ff fsm fit-dac`). docs/fsm.md explains each.
fsm_commander:
  ros__parameters:
    # Eq 10 signed permutation, row-major (rows FSM x, y, z; columns hexapod x, y, z)
    axis_map: [0, 0, 1, 0, 1, 0, -1, 0, 0]
    magnification: 5.0                # Eq 11, telescope angular magnification
    static_angle_deg: 45.0            # fold angle of the FSM mount (Eq 12)
    theta_mech_max_deg: 5.0           # mechanical range per axis
    slew_rate_max_rad_s: 20.0         # mechanical, per axis
    dac_min: 0.0
    dac_max: 65535.0
    dac_round: true
    dac_coeffs_x: [32768.0, 343774.677, 0.0, -1500000.0]   # Eq 18 a0..a3, code per rad^k
    dac_coeffs_y: [32768.0, 343774.677, 0.0, -1500000.0]
    # search pattern superposed on the compensation (Fig 2): 'none' (compensation only, the
    # safe default for a hold/tracking run), 'spiral' (T-PAT) or 'grid' (T-DAT)
    pattern: none
    fou_half_angle_deg: 0.1
    pattern_footprint_deg: 0.0387939    # 2 x detection radius of a 25 mdeg half-angle QPD FOV
    pattern_overlap: 0.2
    pattern_period_s: 0.0             # 0: 3.2 s spiral / 30.2 s grid at ±0.1 deg, area-scaled
