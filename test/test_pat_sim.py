"""The offline PAT loop (lct_ff.sim.pat) on the as-built plant: fast path, short runs."""
import math

import numpy as np
import pytest

from lct_ff.core.pat import PatState
from lct_ff.sim.pat import (
    PatSimConfig,
    acquisition_trials,
    as_built_plant,
    optical_angles_fast,
    spot_from_phi,
    tracking_runs,
)
from lct_ff.sim.plant import beacon_optical, optical_angles, residual_rad, spot_offset


def test_fast_path_equals_the_plant():
    plant = as_built_plant()
    rng = np.random.default_rng(0)
    mech = rng.uniform(-math.radians(5), math.radians(5), (300, 2))
    ref = optical_angles(plant, mech)
    fast = np.array([optical_angles_fast(plant, *m) for m in mech])
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)
    q = rng.normal(size=(300, 4)) * [1e-2, 1e-2, 1e-2, 1]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    b = np.array([-1.0, 0.0, 0.0])
    v = beacon_optical(plant, q, b)
    got = [spot_from_phi(p, vv) for p, vv in zip(ref, v)]
    np.testing.assert_allclose([g[0] for g in got], spot_offset(plant, q, mech, b), atol=1e-13)
    np.testing.assert_allclose([g[1] for g in got], residual_rad(plant, q, mech, b), atol=1e-12)


@pytest.fixture(scope='module')
def track():
    # one 9 s HIL-manoeuvre run: acquired at once, the beacon blocked 4.5..5.5 s
    return tracking_runs(PatSimConfig(), 1, duration_s=9.0, block_s=1.0, seed=0)


def test_tracking_loop_beats_the_feed_forward_alone(track):
    ff, ffl, lo = track['ff_only'], track['ff_loop'], track['loop_only']
    # the loop removes the knowledge error the feed-forward leaves (≈ 320 µrad RMS): at least
    # 2x here (3.3x in the 20 s runs of the bench), and the loop alone only lags the
    # 0.1 deg/s manoeuvre (rate / ki ≈ 40 µrad)
    assert ffl['tracking_residual_rms_urad'] * 2.0 < ff['tracking_residual_rms_urad']
    assert lo['tracking_residual_rms_urad'] < 60.0
    assert lo['time_in_fov_fraction'] == 1.0
    # without anything the spot leaves the FOV for most of the run
    assert track['neither']['time_in_fov_fraction'] < 0.5


def test_block_loses_and_reacquires_within_a_pattern_period(track):
    res = track['_keep'][(True, True)]
    m = res['machine']
    seq = [b for _, a, b, _ in m.transitions]
    assert seq[:2] == ['acquired', 'track']
    t = res['t_s']
    blocked = track['_keep']['blocked']
    # lost during the block, searching, re-acquired after it
    st = res['state']
    assert np.any(st[blocked] == int(PatState.LOST))
    assert np.any(st[blocked] == int(PatState.SEARCH))
    assert st[-1] == int(PatState.TRACK)
    r = track['reacquisition_time_s']['all_s'][0]
    period = 3.2          # the ±0.1 deg spiral
    assert 0.0 <= r <= period
    # the mirror never commands a NaN; the offset held while lost
    assert np.all(np.isfinite(res['pat_offset_rad']))
    lost = np.flatnonzero(st == int(PatState.LOST))
    assert lost.size and np.ptp(res['pat_offset_rad'][lost[:3]], axis=0).max() < 1e-12
    del t


def test_acquisition_with_and_without_feed_forward():
    a = acquisition_trials(PatSimConfig(), 0.1, 3, seed=0)
    assert a['period_s'] == pytest.approx(3.2)
    for col in ('ff', 'no_ff'):
        assert len(a[col]['times_s']) == 3
        for v in a[col]['times_s']:
            assert v is None or 0.0 < v <= 3.2
    # seeded: the same figures again
    assert acquisition_trials(PatSimConfig(), 0.1, 3, seed=0)['ff'] == a['ff']


def test_a_trial_does_not_depend_on_how_long_it_runs():
    sim = PatSimConfig()
    a = acquisition_trials(sim, 0.1, 2, seed=4)
    from lct_ff.sim.pat import pat_trials
    b = pat_trials(sim, 0.1, 2, seed=4, track_s=1.0)
    assert b['times_s'] == a['ff']['times_s']
