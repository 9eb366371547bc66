"""``lct-ff analyze``: Table-2 / Table-4 metrics against an exactly known error, topic rates,
gaps and latencies, figures and JSON."""
from __future__ import annotations

import json
import math

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lct_ff.bag import BagWriter
from lct_ff.bag.analysis import AnalysisConfig, Window, analyze
from lct_ff.cli import main as cli_main
from lct_ff.core.quaternion import quat_from_euler_321, quat_multiply
from lct_ff.errors import LctFfError

T0 = 1_765_000_000 * 10**9
DT = 5_000_000                      # 200 Hz
N = 2000                            # 10 s
D1, D2 = math.radians(0.01), math.radians(0.03)   # error in window [0, 5) and [5, 10) s
PSI_RATE = 0.2                      # rad/s about z


def _qs(t_ns, q, frame='lct_body'):
    m = QuaternionStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 10**9)
    m.header.frame_id = frame
    m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = (float(v) for v in q)
    return serialize_message(m)


def _v3(t_ns, v):
    m = Vector3Stamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 10**9)
    m.vector.x, m.vector.y, m.vector.z = (float(x) for x in v)
    return serialize_message(m)


def truth_q(t_s):
    return quat_from_euler_321(np.stack([0 * t_s, 0 * t_s, PSI_RATE * t_s], axis=-1))


def make_bag(path, est_offset_ns=0, drop=range(0)):
    """Truth rotates about z; the estimate is Λ̂ = R1(δ) Λ (Eq 8 convention), so exactly
    ε = [sin δ, 0, 0] (Eq 20), α = δ (Eq 22, boresight z stays on the rotation axis) and the
    3-2-1 Euler error is [δ, 0, 0] (Eq 9)."""
    with BagWriter(path) as w:
        for topic in ('/truth/attitude', '/lct/attitude'):
            w.add_topic(topic, 'geometry_msgs/msg/QuaternionStamped')
        w.add_topic('/fsm/dac', 'geometry_msgs/msg/Vector3Stamped')
        w.add_topic('/fsm/command', 'geometry_msgs/msg/Vector3Stamped')
        w.add_topic('/gyro/bias', 'geometry_msgs/msg/Vector3Stamped')
        for i in range(N):
            t = T0 + i * DT
            if i not in drop:
                w.write('/truth/attitude', _qs(t, truth_q(i * DT * 1e-9)), t + 2_000_000, t)
            te = t + est_offset_ns
            d = D1 if i < N // 2 else D2
            q_est = quat_multiply(quat_from_euler_321([d, 0.0, 0.0]),
                                  truth_q((te - T0) * 1e-9))
            w.write('/lct/attitude', _qs(te, q_est), te + 3_000_000, te)
            w.write('/fsm/command', _v3(te, (1e-3, -1e-3, 0.0)), te + 4_000_000, te)
            w.write('/fsm/dac', _v3(te, (100.0, -100.0, 1.0 if i % 4 == 0 else 0.0)),
                    te + 4_000_000, te)
            if i % 200 == 0:
                w.write('/gyro/bias', _v3(t, (1e-5, -2e-5, 3e-5)), t + 1_000_000, t)
    return path


WINDOWS = (Window('first', 0.0, 5.0), Window('second', 5.0, 10.0), Window('full'))


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    bag = make_bag(tmp_path_factory.mktemp('an') / 'exact', drop=range(700, 705))
    return analyze(bag, AnalysisConfig(windows=WINDOWS))


def test_table2_exact(report):
    w = report['attitude']['windows']
    # zero-order hold onto the reference grid: the 5 dropped truth samples are not counted
    assert report['attitude']['held_samples'] == N - 5
    assert report['attitude']['exact_stamp_matches'] == N - 5
    # tolerances: float64 quaternion algebra, ~1e-12 deg on errors of 1e-2 deg
    for name, d, n in (('first', D1, N // 2 - 5), ('second', D2, N // 2)):
        t2 = w[name]['table2']
        assert t2['n'] == n
        assert t2['rmse_eps_norm_deg'] == pytest.approx(math.degrees(math.sin(d)), abs=1e-9)
        assert t2['rmse_eps_deg'][1:] == pytest.approx([0.0, 0.0], abs=1e-9)
        assert t2['rmse_alpha_deg'] == pytest.approx(math.degrees(d), abs=1e-9)
        assert t2['max_alpha_deg'] == pytest.approx(math.degrees(d), abs=1e-9)
    full = w['full']['table2']
    n1, n2 = N // 2 - 5, N // 2
    assert full['rmse_alpha_deg'] == pytest.approx(
        math.degrees(math.sqrt((n1 * D1 ** 2 + n2 * D2 ** 2) / (n1 + n2))), abs=1e-9)


def test_table4_exact(report):
    t4 = report['attitude']['windows']['second']['table4']
    assert t4['mean_abs_deg'] == pytest.approx([0.03, 0.0, 0.0], abs=1e-9)
    assert t4['std_deg'] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert t4['pooled_mean_abs_deg'] == pytest.approx(0.03 / 3, abs=1e-9)
    full = report['attitude']['windows']['full']['table4']
    # n1 samples at 0.01 deg, n2 at 0.03 deg: std = 0.02 sqrt(p (1 - p)), p = n1 / (n1 + n2)
    p = (N // 2 - 5) / (N - 5)
    assert full['std_deg'][0] == pytest.approx(0.02 * math.sqrt(p * (1 - p)), abs=1e-9)
    assert full['mean_abs_deg'][0] == pytest.approx(0.01 * p + 0.03 * (1 - p), abs=1e-9)


def test_topic_stats(report):
    truth = report['topics']['/truth/attitude']
    assert truth['count'] == N - 5
    assert truth['gaps'] == 1
    assert truth['max_gap_s'] == pytest.approx(6 * DT * 1e-9, abs=1e-12)
    assert truth['rate_hz'] == pytest.approx((N - 6) / ((N - 1) * DT * 1e-9), rel=1e-12)
    assert truth['latency_ms']['p50'] == pytest.approx(2.0, abs=1e-9)
    assert report['topics']['/lct/attitude']['latency_ms']['max'] == pytest.approx(3.0,
                                                                                   abs=1e-9)
    assert report['topics']['/lct/attitude']['gaps'] == 0
    assert report['fsm'] == {'commands': N, 'limited': N // 4, 'limited_fraction': 0.25}


def test_zero_order_hold(tmp_path):
    # estimates stamped 2.5 ms after the truth: each truth sample holds the estimate of 2.5 ms
    # before it, Λ̃ = R1(δ) R3(-φ) with φ = ψ̇ · 2.5 ms, so exactly ε = [sin δ, -sin δ sin φ,
    # -sin φ] (Eq 20) while α = δ (the boresight z is the axis of the lag rotation)
    bag = make_bag(tmp_path / 'half', est_offset_ns=DT // 2)
    r = analyze(bag, AnalysisConfig(windows=(Window('first', 0.0, 4.99),)))
    att = r['attitude']
    assert att['exact_stamp_matches'] == 0
    assert att['held_samples'] == N - 1          # nothing to hold at the first truth sample
    t2 = att['windows']['first']['table2']
    phi = PSI_RATE * DT / 2 * 1e-9
    assert t2['rmse_eps_deg'] == pytest.approx(
        [math.degrees(math.sin(D1)), math.degrees(math.sin(D1) * math.sin(phi)),
         math.degrees(math.sin(phi))], abs=1e-9)
    assert t2['rmse_alpha_deg'] == pytest.approx(0.01, abs=1e-9)


@pytest.mark.parametrize('text, expected', [
    ('dynamic:0:400', Window('dynamic', 0.0, 400.0)),
    ('tracking:400:', Window('tracking', 400.0, math.inf)),
    ('all::', Window('all', 0.0, math.inf))])
def test_window_parse(text, expected):
    assert Window.parse(text) == expected


@pytest.mark.parametrize('text, match', [
    ('a:1', 'name:start_s:end_s'), ('a:x:2', 'numbers'), ('a:5:1', 'start_s < end_s'),
    (':0:1', 'needs a name')])
def test_window_parse_rejects(text, match):
    with pytest.raises(LctFfError, match=match):
        Window.parse(text)


def test_cli_json_and_plots(tmp_path, capsys):
    bag = make_bag(tmp_path / 'cli')
    rc = cli_main(['analyze', str(bag), '--json', str(tmp_path / 'r.json'), '--plot',
                   str(tmp_path / 'fig'), '--window', 'first:0:5', '--quiet'])
    assert rc == 0
    out = capsys.readouterr().out
    assert '‖RMSE_ε‖' in out and 'first' in out
    data = json.loads((tmp_path / 'r.json').read_text())
    assert data['attitude']['windows']['first']['table2']['rmse_alpha_deg'] == pytest.approx(
        0.01, abs=1e-9)
    for name in ('attitude_error.png', 'fsm_command.png', 'gyro_bias.png'):
        png = (tmp_path / 'fig' / name).read_bytes()
        assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000


def test_cli_missing_bag_is_a_clean_error(tmp_path, capsys):
    assert cli_main(['analyze', str(tmp_path / 'nope'), '--quiet']) == 2
    assert 'does not exist' in capsys.readouterr().err


def test_gaps_per_publisher_and_no_latency_without_header(tmp_path):
    """/diagnostics from three nodes at 1 Hz, interleaved: no gap per publisher (the mixed
    stream's irregular intervals counted ~2 per second before); a real 3 s gap of one node is
    found; /rosout (no header) has no latency and prints '-', not nan."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rcl_interfaces.msg import Log

    from lct_ff.bag.analysis import format_report
    from lct_ff.ros.convert import ns_to_stamp
    path = tmp_path / 'diag'
    with BagWriter(path) as w:
        w.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        w.add_topic('/rosout', 'rcl_interfaces/msg/Log')
        for k in range(20):
            for j, node in enumerate(('a', 'b', 'c')):
                if node == 'c' and k in (10, 11):      # node c misses two reports
                    continue
                t = T0 + k * 1_000_000_000 + j * 137_000_000
                m = DiagnosticArray(status=[DiagnosticStatus(name=node)])
                m.header.stamp = ns_to_stamp(t)
                w.write('/diagnostics', serialize_message(m), t + 1_000_000, t)
                log = Log(name=node, msg=f'{k}')
                log.stamp = ns_to_stamp(t)
                w.write('/rosout', serialize_message(log), t + 500_000, t)
    report = analyze(path)
    d = report['topics']['/diagnostics']
    assert set(d['publishers']) == {'a', 'b', 'c'}
    assert d['publishers']['a'] == {**d['publishers']['a'], 'count': 20, 'gaps': 0}
    assert d['publishers']['c']['count'] == 18 and d['publishers']['c']['gaps'] == 1
    assert d['gaps'] == 1 and d['max_gap_s'] == pytest.approx(3.0)
    assert d['latency_ms']['p50'] == pytest.approx(1.0)
    r = report['topics']['/rosout']
    assert 'latency_ms' not in r and r['gaps'] == 1 and set(r['publishers']) == {'a', 'b', 'c'}
    text = format_report(report)
    row = next(ln for ln in text.splitlines() if ln.startswith('/rosout'))
    assert 'nan' not in text and row.split()[-2:] == ['-', '-'], row
