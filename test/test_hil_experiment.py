"""The Section IV.C HIL manoeuvre and the offline optical loop (lct_ff.sim.hil_experiment)."""
import math

import numpy as np
import pytest

from lct_ff.core.fsm import FsmChainConfig
from lct_ff.core.quaternion import (
    IDENTITY,
    attitude_matrix,
    pointing_error_angle,
    quat_from_rotvec,
    quat_multiply,
)
from lct_ff.errors import LctFfError
from lct_ff.sim.hil_experiment import (
    HilManoeuvre,
    latency_price,
    pointing_metrics,
    pointing_offline,
)
from lct_ff.sim.optical_head import OpticalHeadConfig
from lct_ff.sim.truth import truth_from_motion

FSM = FsmChainConfig()
HEAD = OpticalHeadConfig()


def test_manoeuvre_respects_the_paper_bounds():
    m = HilManoeuvre(duration_s=600.0)
    t = np.arange(0.0, 600.0, 1e-3)
    w = m.omega_body_rad_s(t)
    wd = m.omega_dot_body_rad_s2(t)
    # norms, not per axis: 0.1 deg/s and 0.4 deg/s² (Section IV.C); reached, not only bounded
    assert np.degrees(np.linalg.norm(w, axis=1).max()) == pytest.approx(0.1, abs=1e-12)
    assert np.degrees(np.linalg.norm(wd, axis=1).max()) == pytest.approx(0.4, abs=1e-9)
    assert np.all(w[t < m.start_hold_s] == 0.0)           # the spot starts centred, still
    # the analytic derivative is the derivative (central differences off the knots)
    fd = (m.omega_body_rad_s(t + 1e-6) - m.omega_body_rad_s(t - 1e-6)) / 2e-6
    near_knot = np.min(np.abs(t[:, None] - m._t[None, :200]), axis=1) < 2e-6
    sel = ~near_knot & (t < m._t[199])
    assert np.max(np.abs(fd[sel] - wd[sel])) < 1e-9
    # the exact attitude stays within 1 deg of the start
    truth = truth_from_motion(m, 600.0, 0.005)
    ang = pointing_error_angle(truth.q, np.broadcast_to(IDENTITY, truth.q.shape))
    assert np.degrees(ang.max()) <= 1.0
    assert np.degrees(ang.max()) > 0.8                    # and uses the range


def test_manoeuvre_is_seeded():
    a, b = HilManoeuvre(duration_s=60.0), HilManoeuvre(duration_s=60.0)
    t = np.linspace(0, 60, 999)
    assert np.array_equal(a.omega_body_rad_s(t), b.omega_body_rad_s(t))
    c = HilManoeuvre(duration_s=60.0, seed=8)
    assert not np.array_equal(a.omega_body_rad_s(t), c.omega_body_rad_s(t))


@pytest.mark.parametrize('kw, name', [
    ({'max_rate_deg_s': 0.0}, 'max_rate_deg_s'), ({'max_accel_deg_s2': np.nan},
                                                  'max_accel_deg_s2'),
    ({'range_deg': 10.0}, 'range_deg'), ({'step_deg': (0.5, 0.1)}, 'step_deg'),
    ({'pause_s': (-1.0, 1.0)}, 'pause_s'), ({'start_hold_s': -1.0}, 'start_hold_s'),
    ({'duration_s': 'x'}, 'duration_s'),
])
def test_bad_manoeuvre_settings(kw, name):
    with pytest.raises(LctFfError, match=name):
        HilManoeuvre(**kw)


def _scenario(duration_s=40.0, err_rad=3e-4, seed=0):
    """Truth of the manoeuvre on a 200 Hz grid and an estimate with a known error."""
    m = HilManoeuvre(duration_s=duration_s)
    truth = truth_from_motion(m, duration_s, 0.005)
    rng = np.random.default_rng(seed)
    err = np.cumsum(rng.normal(0, err_rad / 20, (truth.t_s.size, 3)), axis=0)
    err -= err[np.floor(truth.t_s).astype(int) * 200]     # reset every second (ADCS)
    return truth.t_s, quat_multiply(quat_from_rotvec(err), truth.q), truth.q


def test_offline_loop_ideal_knowledge_tracks_and_ff_off_does_not():
    t, _, q = _scenario()
    on = pointing_metrics(pointing_offline(t, q, q, fsm=FSM, head=HEAD), (1.0, 40.0))
    off = pointing_metrics(pointing_offline(t, q, q, fsm=FSM, head=HEAD, compensate=False),
                           (1.0, 40.0))
    assert on['in_fov_fraction'] == 1.0 and on['invalid'] == 0
    assert on['residual_rms_urad'] < 40.0                  # second-order chain terms only
    # without feed-forward the spot walks with the body: the boresight angle of the truth
    res = pointing_offline(t, q, q, fsm=FSM, head=HEAD, compensate=False)
    b0 = np.asarray(HEAD.beacon_lab)
    boresight = np.einsum('nji,j->ni', attitude_matrix(q), b0)      # Λᵀ b0: where it points
    body = np.arccos(np.clip(boresight @ b0, -1.0, 1.0))
    assert off['residual_rms_urad'] > 20 * on['residual_rms_urad']
    # |offset| is the norm of the QPD's two axis angles; it differs from the great-circle angle
    # at third order (5e-8 rad at 11 mrad)
    assert np.allclose(res['residual_rad'], body, rtol=0, atol=2e-7)
    assert off['in_fov_fraction'] < 0.3


def test_latency_costs_pointing_and_measured_equals_constant():
    # ideal knowledge: the latency is the only error besides the chain's second-order terms
    t, _, q = _scenario(duration_s=30.0)
    price = latency_price(t, q, q, fsm=FSM, head=HEAD, window_s=(1.0, 30.0),
                          constant_ms=(0.0, 5.0, 20.0, 50.0),
                          measured_latency_s=np.full(10, 0.005))
    rms = [r['residual_rms_urad'] for r in price['constant']]
    assert rms[0] < rms[2] < rms[3]
    assert price['urad_per_ms'] > 0
    # a distribution that is one value is that constant latency
    assert price['measured']['residual_rms_urad'] == pytest.approx(rms[1], rel=1e-12)


def test_withheld_commands_hold_the_mirror():
    t, _, q = _scenario(duration_s=10.0)
    lat = np.zeros(t.size)
    lat[(t > 3.0) & (t < 6.0)] = np.inf                   # withheld for 3 s: the mirror holds
    held = pointing_offline(t, q, q, fsm=FSM, head=HEAD, latency_s=lat)
    free = pointing_offline(t, q, q, fsm=FSM, head=HEAD)
    k3 = np.searchsorted(t, 3.0, side='right') - 1
    win = (t > 3.1) & (t < 6.0)
    assert np.allclose(held['theta_mech_rad'][win], held['theta_mech_rad'][k3 + 30],
                       atol=1e-12)
    assert np.allclose(held['theta_mech_rad'][t > 6.2], free['theta_mech_rad'][t > 6.2],
                       atol=1e-12)
    with pytest.raises(LctFfError, match='latency_s'):
        pointing_offline(t, q, q, fsm=FSM, head=HEAD, latency_s=-1e-3)


def test_metrics_count_missing_as_not_in_fov():
    r = {'t_s': np.arange(4.0), 'residual_rad': np.array([1e-4, np.nan, 3e-4, np.nan]),
         'in_fov': np.array([True, False, True, False])}
    m = pointing_metrics(r)
    assert m['in_fov_fraction'] == 0.5 and m['invalid'] == 2
    assert m['residual_rms_urad'] == pytest.approx(math.sqrt((1e-8 + 9e-8) / 2) * 1e6)
    with pytest.raises(LctFfError, match='window'):
        pointing_metrics(r, (10.0, 11.0))
