"""The pointing block's in-FOV curve and error budget (pure functions, no graph)."""
import math

import numpy as np
import pytest

from lct_ff.bench.pointing import format_pointing, merge_ff_off
from lct_ff.errors import LctFfError
from lct_ff.sim.hil_experiment import (
    FOV_CURVE_MDEG,
    fov_curve,
    pointing_budget,
    tracking_radius_rad,
)
from lct_ff.sim.optical_head import OpticalHeadConfig


def test_tracking_radius_is_the_optical_heads():
    for fov_mdeg in (10.0, 25.0, 100.0):
        cfg = OpticalHeadConfig(fov_half_angle_rad=math.radians(fov_mdeg * 1e-3))
        assert tracking_radius_rad(cfg.fov_half_angle_rad, cfg.tracking_threshold) == \
            pytest.approx(cfg.tracking_radius_rad, rel=1e-15)


def test_fov_curve_counts_missing_and_invalid_readings_as_out():
    r25 = tracking_radius_rad(math.radians(25e-3), 0.3)
    res = np.array([0.0, 0.5 * r25, 0.99 * r25, 1.01 * r25, np.nan])
    curve = fov_curve(res, 0.3, (25.0,), expected=10)     # 5 readings missing
    assert curve == [0.3]
    assert len(FOV_CURVE_MDEG) >= 8 and FOV_CURVE_MDEG[0] == 10 and FOV_CURVE_MDEG[-1] == 100
    full = fov_curve(res, 0.3)
    assert all(b >= a for a, b in zip(full, full[1:]))
    with pytest.raises(LctFfError):
        fov_curve([], 0.3)


def test_merge_and_print_the_curve_and_budget():
    curve = {'half_angle_mdeg': [10.0, 25.0], 'in_fov_ff_on': [0.25, 0.64],
             'tracking_threshold': 0.3}
    on = {'plant': 'as_built', 'readings': 10, 'residual_rms_urad': 365.0,
          'residual_p95_urad': 700.0, 'in_fov_fraction': 0.64, 'fov_curve': curve,
          'budget': {'residual_rms_urad': 365.0, 'without_urad': {'estimation': 28.5},
                     'alone_urad': {'estimation': 363.9}}}
    off = {'readings': 10, 'residual_rms_urad': 6000.0, 'residual_p95_urad': 9000.0,
           'in_fov_fraction': 0.04,
           'fov_curve': {**curve, 'in_fov_ff_on': [0.04, 0.05]}}
    p = merge_ff_off(on, off)
    assert p['fov_curve']['in_fov_ff_on'] == [0.25, 0.64]
    assert p['fov_curve']['in_fov_ff_off'] == [0.04, 0.05]
    text = format_pointing(p)
    assert 'plant: as_built' in text and 'the paper does not give' in text
    assert '64.0' in text and '5.0' in text and 'without estimation 28.5 µrad' in text


def test_budget_shares_and_a_run_without_readings():
    t = np.arange(100) * 0.01
    q = np.tile([0.0, 0.0, 0.0, 1.0], (100, 1))
    from lct_ff.core.fsm import FsmChainConfig
    head = OpticalHeadConfig()
    runs = {'full': dict(q_est=q, fsm=FsmChainConfig(), head=head, latency_s=np.inf),
            'latency': dict(q_est=q, fsm=FsmChainConfig(), head=head, latency_s=0.0)}
    b = pointing_budget(t, q, (0.0, 1.0), runs=runs)
    assert b['full_urad'] is None and b['share_urad'] == {}     # every command withheld
    assert b['off_urad']['latency'] == pytest.approx(0.0, abs=1e-6)
