"""``lct-ff pat`` (the offline PAT figures) and the one scoring of a trial (sim.pat)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from ros_helpers import run_cli

from lct_ff.core.pat import PatState
from lct_ff.sim.pat import aggregate, score_trial

S, A, TR, L = (int(s) for s in PatState)


def _series(spec, dt=0.1):
    """[(state, n), ...] -> t, state."""
    st = np.concatenate([np.full(n, s) for s, n in spec])
    return np.arange(st.size) * dt, st


@pytest.mark.parametrize('spec, block, expect', [
    # acquired at 1.0 s, tracked to the end: no block
    ([(S, 10), (A, 1), (TR, 19)], None,
     dict(acquisition_time_s=1.0, reacquisition_time_s=None, losses=0, track_n=19)),
    # never acquired in the 2 s period
    ([(S, 25), (A, 1), (TR, 4)], None, dict(acquisition_time_s=math.inf, losses=0)),
    # tracking at the block (2.0-2.5 s), lost, searched, re-acquired 0.3 s after its end
    ([(S, 5), (A, 1), (TR, 14), (L, 2), (S, 6), (A, 1), (TR, 2)], (2.0, 2.5),
     dict(acquisition_time_s=0.5, reacquisition_time_s=pytest.approx(0.3), losses=0,
          track_n=14 + 2)),
    # a loss outside the block counts
    ([(S, 5), (A, 1), (TR, 4), (L, 1), (S, 2), (A, 1), (TR, 16)], (2.8, 2.9),
     dict(losses=1)),
    # not tracking when the block came: no re-acquisition time
    ([(S, 30)], (1.0, 1.5), dict(acquisition_time_s=math.inf, reacquisition_time_s=None)),
])
def test_score_trial(spec, block, expect):
    t, st = _series(spec)
    rho = np.full(t.size, 1e-5)
    row = score_trial(t, st, rho, np.ones(t.size, bool), 2.0, block)
    for k, v in expect.items():
        assert row[k] == v, (k, row)
    if row['track_n']:
        assert row['track_sq_sum'] == pytest.approx(row['track_n'] * 1e-10)


def test_aggregate():
    t, st = _series([(S, 5), (A, 1), (TR, 24)])
    rows = [score_trial(t, st, np.full(t.size, 2e-5), np.ones(t.size, bool), 2.0),
            score_trial(t, np.full(t.size, S), np.full(t.size, np.nan), np.zeros(t.size, bool),
                        2.0)]
    a = aggregate(rows, 2.0)
    assert a['acquired_fraction'] == 0.5 and a['acquisition_time_s']['median'] == 0.5
    assert a['tracking_residual_rms_urad'] == pytest.approx(20.0)
    assert a['time_in_fov_fraction'] == 1.0 and a['times_s'] == [0.5, None]


def test_cli_pat_offline(tmp_path):
    out = tmp_path / 'pat.json'
    r = run_cli('pat', '--trials', '1', '--fou-deg', '0.1', '--hil-runs', '0', '--json',
                str(out), '--quiet', timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert 'PAT through the offline loop' in r.stdout
    p = json.loads(out.read_text())['pat']
    assert set(p['offline']) == {'ff', 'no_ff'}
    assert p['loop_margins']['stable'] and p['loop_margins']['phase_margin_deg'] >= 50.0
    # trial 0 at ±0.1 deg is found with the feed-forward, then re-acquired after the block
    ff = p['offline']['ff']
    assert ff['acquired_fraction'] == 1.0
    assert ff['reacquisition_time_s']['max'] <= p['config']['period_s']
    assert ff['time_in_fov_fraction'] >= 0.99


def test_cli_pat_bad_input(tmp_path):
    r = run_cli('pat', '--trials', '0', timeout=60)
    assert r.returncode == 2 and '--trials must be an integer within 1..10000' in r.stderr
