"""Two terminals acquiring each other offline (lct_ff.sim.two_terminals, lct-ff pat
--two-terminals): the link geometry, a trial that gets both to track with the feed-forward,
the batch search against the per-sample loop, determinism, bad input."""
from __future__ import annotations

from dataclasses import replace
import json
import math

import numpy as np
import pytest
from ros_helpers import run_cli

from lct_ff.core.pat import PatState
from lct_ff.core.quaternion import IDENTITY
from lct_ff.errors import LctFfError
from lct_ff.sim import two_terminals as tt
from lct_ff.sim.pat import PatSimConfig, beacon_at_offset

DEG = math.radians(1.0)
TRACK = int(PatState.TRACK)


# ------------------------------------------------------------------------- geometry
def _head():
    return PatSimConfig().head(tt.terminal_plants()[0])


@pytest.mark.parametrize('rho_rx_deg, rho_tx_deg, want', [
    (0.0, 0.0, 1.0),                                   # both on axis: the full sum
    (0.0, 0.15, math.exp(-18.0)),                      # Y on X's QPD centre, Y's beam 3 θ away
    (0.05, 0.0, 0.0),                                  # Y's beam on X, Y outside X's field
    (0.025 * 1.0001, 0.0, 0.0),                        # just outside the 25 mdeg field
    (0.0125, 0.025, math.exp(-0.5) * math.exp(-0.5)),  # σ off the field, θ/2 off the beam
    (math.nan, 0.0, 0.0),                              # X has no line of sight yet
    (0.0, math.nan, 0.0),                              # Y has no beam yet
])
def test_received_power_needs_both_pointings(rho_rx_deg, rho_tx_deg, want):
    got = tt.received_power(rho_rx_deg * DEG, rho_tx_deg * DEG, _head(), 0.05 * DEG)
    assert float(got) == pytest.approx(want, rel=1e-12, abs=1e-300)


def _stare_settings(cfg):
    """Each terminal's pattern slowed to 10⁶ s: it stares at its pattern's start (the spiral
    within 0.03 mdeg of its FOU centre, the grid at its (-FOU, -FOU) corner) for the test's
    50 ms."""
    return tuple(replace(cfg.settings(i), pattern_period_s=1e6) for i in (0, 1))


FOU = 0.1
CORNER = (-FOU, -FOU)


@pytest.mark.parametrize('beta_a_deg, beta_b_deg, lit_a, lit_b, why', [
    ((0.0, 0.0), CORNER, 1.0, 1.0, 'each looks and shines at the other'),
    ((0.0, 0.0), (0.0, 0.0), 0.0, 0.0,
     'B in A\'s field centre but B\'s beam 0.14° away: A dark; A outside B\'s field: B dark'),
    ((0.03, 0.0), CORNER, 0.0, math.exp(-2 * (0.03 / 0.05) ** 2),
     'B\'s beam on A but B 30 mdeg off A\'s 25 mdeg field: A dark; A\'s beam 30 mdeg off B, '
     'A on B\'s axis: B gets the beam\'s exp(-2 (0.03/0.05)²)'),
])
def test_each_sum_needs_the_partner_beam_and_its_own_field(beta_a_deg, beta_b_deg, lit_a,
                                                           lit_b, why):
    """Through the loop (as-built plants, mirrors, QPDs; no drift, ideal knowledge, no
    noise): the received power at readings 4-9 (the mirrors settled within 0.02 mdeg on the
    first command; a detection's handover reaches a mirror 5 readings after it, at 10 at
    the earliest) is the product of the partner's beam and the own field. The as-built optics
    put the pattern's start within 0.3 mdeg of the nominal one: 1 % of the beam's gain at
    30 mdeg."""
    cfg = tt.TwoTerminalConfig(fou_deg=FOU, divergence_deg=0.05, run_s=0.05)
    plants = tt.terminal_plants()
    t = np.arange(11) / 200.0
    q = np.broadcast_to(IDENTITY, (2, t.size, 4))
    lab = np.array([beacon_at_offset(plants[0], np.radians(beta_a_deg)),
                    beacon_at_offset(plants[1], np.radians(beta_b_deg))])
    r = tt.run_pair(cfg, t, q, q, lab, np.zeros((2, t.size, 4)), plants=plants,
                    settings=_stare_settings(cfg))
    for name, want in (('A', lit_a), ('B', lit_b)):
        p = r[name]['power'][4:10]
        if want == 0.0:
            assert np.all(p < 1e-6), (name, p, why)
        else:
            np.testing.assert_allclose(p, want, rtol=0.01, err_msg=f'{name}: {why}')


# ------------------------------------------------------------------------- a trial
CFG = tt.TwoTerminalConfig(fou_deg=0.1, after_s=1.0)


def test_a_trial_where_both_acquire_and_track_with_the_feed_forward():
    """Trial 3 (seed 0) at ±0.1° (Fig 1's 3.2 s spiral, 30.2 s grid): with the feed-forward
    A (the spiral) first finds B's beam, B's grid then reaches A while A's beam is on it,
    and both track, and go on tracking for the following second with each beam within the
    other's field. Without the feed-forward the same draws do not get both to track."""
    res = tt.two_terminal_trial(CFG, 0, 3)
    r, row = res[True], res[True]['row']
    tb = row['time_both_track_s']
    assert math.isfinite(tb) and tb < CFG.duration_s
    assert row['A']['acquisition_time_s'] < row['B']['acquisition_time_s'] <= tb
    assert max(row['A']['track_time_s'], row['B']['track_time_s']) == pytest.approx(tb)
    k = np.flatnonzero(r['t_s'] >= tb)
    assert k.size == int(round(CFG.after_s * 200)) + 1
    for name in tt.NAMES:
        x = r[name]
        assert np.all(x['state'][k] == TRACK), name
        # the residual stays inside the QPD's 25 mdeg field (B's 17 mdeg at the handover is
        # the largest) and the received power above the loss threshold (0.15; 0.40 seen);
        # after half a second within the sum's σ (12.5 mdeg; 10 mdeg seen: the ADCS
        # knowledge steps) and the power above 0.5 (0.73 seen)
        rho = np.degrees(x['rho_rad'][k])
        p = x['power'][k]
        assert rho.max() < 0.025 and p.min() > 0.15, name
        assert rho[100:].max() < 0.0125 and p[100:].min() > 0.5, name
    assert not math.isfinite(res[False]['row']['time_both_track_s'])


# ------------------------------------------------------------------------- batch
@pytest.mark.parametrize('ff, trial, run_s', [(True, 3, 15.0), (False, 0, 4.0)])
def test_batch_search_equals_the_per_sample_loop(ff, trial, run_s):
    """The batch search against every reading per sample, over first detections, false
    detections, handovers and searches resumed (with the feed-forward, trial 3: A acquires
    at 8.3 s, both track at 14.07 s; without, trial 0: B detects A's passing beam at 1.3 s,
    tracks it and loses it): the same states at every reading, sums within 1e-12 (float
    rounding of the batch commander and mirror: 1e-14 seen), residuals within 1e-13 rad."""
    cfg = replace(CFG, run_s=run_s, after_s=0.0)
    a = tt.two_terminal_trial(cfg, 0, trial, compensate=ff)[ff]
    b = tt.two_terminal_trial(cfg, 0, trial, compensate=ff, batch=False)[ff]
    assert a['n'] == b['n'] and a['time_both_track_s'] == b['time_both_track_s']
    for name in tt.NAMES:
        x, y = a[name], b[name]
        np.testing.assert_array_equal(x['state'], y['state'])
        assert x['machine'].transitions == y['machine'].transitions
        np.testing.assert_allclose(x['sum'], y['sum'], rtol=0, atol=1e-12)
        np.testing.assert_allclose(x['rho_rad'], y['rho_rad'], rtol=0, atol=1e-13)
        np.testing.assert_allclose(x['pat_offset_rad'], y['pat_offset_rad'], rtol=0,
                                   atol=1e-15)
        assert x['ff_saturated'] == y['ff_saturated']
    labels = [tr[2] for n in tt.NAMES for tr in a[n]['machine'].transitions]
    assert {'acquired', 'track', 'search'} <= set(labels)
    assert (a['time_both_track_s'] == pytest.approx(14.065)) if ff else 'lost' in labels


# ------------------------------------------------------------------------- seeds
def test_a_trial_is_determined_by_its_seed_and_index():
    cfg = replace(CFG, run_s=2.0, after_s=0.0)
    r1 = tt.two_terminal_trial(cfg, 5, 1, compensate=True)[True]
    r2 = tt.two_terminal_trial(cfg, 5, 1, compensate=True)[True]
    for name in tt.NAMES:
        np.testing.assert_array_equal(r1[name]['sum'], r2[name]['sum'])
        np.testing.assert_array_equal(r1[name]['rho_rad'], r2[name]['rho_rad'])
    t = np.arange(11) / 200.0
    plants = tt.terminal_plants()
    base = tt._trial_inputs(cfg, 5, 1, t, plants)
    for other in (tt._trial_inputs(cfg, 6, 1, t, plants), tt._trial_inputs(cfg, 5, 2, t, plants)):
        for x, y in zip(base, other):
            assert not np.array_equal(x, y)
    # the two terminals draw from their own streams
    assert not np.array_equal(base[2][0], base[2][1])


@pytest.mark.parametrize('kw, match', [
    (dict(fou_deg=0.0), 'fou_deg'),
    (dict(fou_deg=2.0), 'fou_deg'),
    (dict(divergence_deg=-0.05), 'divergence_deg'),
    (dict(patterns=('spiral', 'raster')), 'patterns'),
    (dict(run_s=math.inf), 'run_s'),
    (dict(after_s=-1.0), 'after_s'),
    (dict(drift_model='random'), 'drift_model'),
])
def test_bad_config(kw, match):
    with pytest.raises(LctFfError, match=match):
        tt.TwoTerminalConfig(**kw)


# ------------------------------------------------------------------------- CLI
@pytest.mark.parametrize('args, msg', [
    (['--trials', '0'], '--trials must be an integer within 1..10000, got 0'),
    (['--divergence-deg', 'nan'], '--divergence-deg must be within (0, 1] deg, got nan'),
    (['--fou-deg', '3'], '--fou-deg must be within (0, 1] deg, got 3.0'),
    (['--pattern', 'grid'], '--pattern grid does not apply to --two-terminals'),
])
def test_cli_bad_input_exits_2(args, msg):
    r = run_cli('pat', '--two-terminals', *args, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and msg in lines[0], r.stderr


def test_cli_divergence_needs_two_terminals():
    r = run_cli('pat', '--divergence-deg', '0.1', timeout=60)
    assert r.returncode == 2 and '--divergence-deg 0.1 applies only with --two-terminals' \
        in r.stderr


def test_cli_two_terminals_json(tmp_path):
    """One trial at ±0.1°: trial 0 gets both to track with the feed-forward (at 30.17 s: the
    grid reaches A near the end of its 30.2 s period), not without."""
    out = tmp_path / 'tt.json'
    r = run_cli('pat', '--two-terminals', '--trials', '1', '--fou-deg', '0.1', '--json',
                str(out), '--quiet', timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert 'Two terminals offline' in r.stdout
    p = json.loads(out.read_text())['two_terminals']
    assert p['config']['periods_s'] == {'A': 3.2, 'B': 30.2}
    assert p['config']['run_s'] == pytest.approx(30.2 + 3.2 + 0.05)
    assert p['ff']['both_track_fraction'] == 1.0 and p['no_ff']['both_track_fraction'] == 0.0
    assert 29.0 < p['ff']['times_both_track_s'][0] <= 30.2
    assert p['no_ff']['times_both_track_s'] == [None]
    assert p['ratios']['paired'] == {'both': 0, 'ff_only': 1, 'no_ff_only': 0, 'neither': 0,
                                     'mcnemar_exact_p': 1.0}


@pytest.mark.parametrize('b, c', [(5, 0), (3, 3), (9, 4), (0, 12), (17, 6)])
def test_mcnemar_p_is_the_two_sided_binomial_test(b, c):
    # lazy: scipy.stats is slow to import; only this test needs it
    from scipy.stats import binomtest
    assert tt._mcnemar_p(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, abs=1e-4)
    assert tt._mcnemar_p(0, 0) is None
