"""``lct-ff regress``: passes on the shipped bench bag, fails with a readable report when a
calibration parameter or the code's behaviour is changed on purpose; live replay mode."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lct_ff.bag import bag_info
from lct_ff.bag.reader import read_metadata
from lct_ff.bag.regress import Tolerances, compare_topic
from lct_ff.cli import main as cli_main
from lct_ff.errors import LctFfError

BAG = Path(__file__).resolve().parent / 'data' / 'bench_bag'
OUTPUTS = ('/gyro/rate', '/gyro/bias', '/lct/attitude', '/fsm/command', '/fsm/dac')


def test_shipped_bag_is_small_and_complete():
    info = bag_info(BAG)
    assert info.size_bytes < 3_000_000
    for t in OUTPUTS + ('/gyro/rate_raw', '/adcs/attitude', '/truth/attitude'):
        assert info.topics[t].message_count > 0, t
    # the recorder embedded the bench's merged parameter file
    params = read_metadata(BAG, 'lct_ff.parameters')
    assert params and any('gyro_calibrator' in text for text in params.values())
    # an independent reader (rosbags) opens it and counts the same messages
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([BAG], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert sum(1 for _ in reader.messages()) == info.message_count


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_regress_passes_on_shipped_bag(tmp_path, capsys):
    rc = cli_main(['regress', str(BAG), '--json', str(tmp_path / 'r.json')])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert 'PASS: every output within tolerance' in out
    result = json.loads((tmp_path / 'r.json').read_text())
    assert result['parameters_source'] == 'parameters embedded in the bag'
    for t in OUTPUTS:
        c = result['topics'][t]
        # the same inputs in the same arrival order through the same code: every sample, to
        # a few float64 ulps (quaternions cross a float/numpy conversion in the nodes)
        assert c['coverage'] == 1.0 and c['agree_fraction'] == 1.0 and c['max'] <= 1e-15, c
    ref = result['reference']
    assert ref['ok'] and ref['rerun']['rmse_alpha_deg'] <= ref['limit_rmse_alpha_deg']


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_regress_fails_on_perturbed_calibration_parameter(capsys):
    # a static offset of 1e-4 rad/s (0.0057 deg/s) on the x axis of Eq 2
    rc = cli_main(['regress', str(BAG), '--set',
                   'gyro_calibrator.static_b_rad_s=[1.0e-4, 0.0, 0.0]'])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert 'REGRESSION: outputs drifted beyond tolerance' in out
    rate_line = next(ln for ln in out.splitlines() if ln.startswith('/gyro/rate '))
    assert rate_line.rstrip().endswith('FAIL')
    assert '/gyro/rate: 0.00 % of samples within 1e-10' in out
    assert '/lct/attitude:' in out and 'gyro_calibrator.static_b_rad_s=' in out


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_regress_fails_when_the_code_changes(monkeypatch, capsys):
    from lct_ff.core import calibration
    original = calibration.StaticCalibration.apply

    def drifted(self, omega):
        return original(self, omega) * (1.0 + 1e-6)   # a 1 ppm scale-factor "bug"

    monkeypatch.setattr(calibration.StaticCalibration, 'apply', drifted)
    rc = cli_main(['regress', str(BAG)])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert '/gyro/rate: ' in out and 'REGRESSION' in out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_regress_live_replay_with_sim_time(capsys):
    # 4 s of inputs at twice the speed through the three nodes as processes on /clock
    # (--timeout below the test's: a stuck graph fails with the command's own message)
    rc = cli_main(['regress', str(BAG), '--live', '--rate', '2', '--duration', '4',
                   '--timeout', '120'])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert 'live replay through the graph' in out and 'PASS' in out


@pytest.mark.parametrize('kwargs, match', [
    ({'rate_rad_s': -1.0}, 'rate_rad_s'), ({'attitude_rad': float('nan')}, 'attitude_rad'),
    ({'min_agree': 0.0}, 'min_agree'), ({'min_coverage': 1.5}, 'min_coverage')])
def test_tolerance_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        Tolerances(**kwargs)


def test_tolerance_overrides():
    t = Tolerances().with_overrides(['attitude_rad=1e-6', 'min_agree=0.5'])
    assert (t.attitude_rad, t.min_agree, t.rate_rad_s) == (1e-6, 0.5, 1e-10)
    with pytest.raises(LctFfError, match='NAME=VALUE'):
        Tolerances().with_overrides(['nope=1'])
    with pytest.raises(LctFfError, match='not a number'):
        Tolerances().with_overrides(['fsm_rad=x'])


def _series(n, k=3, seed=0):
    rng = np.random.default_rng(seed)
    return np.arange(n, dtype=np.int64) * 5_000_000, rng.normal(size=(n, k))


def test_compare_topic_agreement_and_coverage():
    t, v = _series(200)
    tol = Tolerances()
    same = compare_topic('/gyro/rate', (t, v), (t, v.copy()), tol)
    assert same['ok'] and same['agree_fraction'] == 1.0 and same['max'] == 0.0
    # 3 of 200 samples off by 1e-6 rad/s: 98.5 % agree < 99 % -> fails, names the topic
    w = v.copy()
    w[[10, 50, 90], 0] += 1e-6
    bad = compare_topic('/gyro/rate', (t, v), (t, w), tol)
    assert not bad['ok'] and bad['agree_fraction'] == pytest.approx(0.985)
    assert bad['first_disagreement_ns'] == int(t[10])
    assert bad['max'] == pytest.approx(1e-6, rel=1e-6)
    # half the recorded stamps missing from the re-run
    short = compare_topic('/gyro/rate', (t, v), (t[::2], v[::2]), tol)
    assert not short['ok'] and short['coverage'] == 0.5
    assert 'only 50.00 % of the recorded samples' in short['problems'][0]


def test_compare_topic_dac_flags_must_match():
    t, v = _series(10)
    v[:, 2] = 0.0
    w = v.copy()
    w[3, 2] = 4.0          # a limit flag the recording did not have
    c = compare_topic('/fsm/dac', (t, v), (t, w), Tolerances())
    assert c['flag_mismatches'] == 1 and c['agree_fraction'] == pytest.approx(0.9)
    assert not c['ok']


def test_compare_topic_quaternion_angle():
    t = np.arange(3, dtype=np.int64)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    d = 1e-7    # rad, rotation about x
    p = q.copy()
    p[1] = [np.sin(d / 2), 0.0, 0.0, np.cos(d / 2)]
    c = compare_topic('/lct/attitude', (t, q), (t, -p), Tolerances())   # -q is the same
    assert c['max'] == pytest.approx(d, rel=1e-6)
    assert c['agree_fraction'] == pytest.approx(2 / 3)
