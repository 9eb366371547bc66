"""``lct-ff allan`` (CSV and bag), ``lct-ff sweep`` and ``lct-ff simulate --budget``."""
import json

import numpy as np
import pytest

from lct_ff.cli import main
from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro

DEG = np.pi / 180.0
FS = 50.0


@pytest.fixture(scope='module')
def recording():
    # 30 min at 50 Hz through the gyro model with a bias instability (CLI plumbing, not the
    # recovery accuracy: test_allan.py checks that on 4 h)
    cfg = GyroModelConfig(sample_rate_hz=FS, noise_ts_s=1 / FS, bias_instability_dps=0.01)
    n = int(1800 * FS)
    return simulate_gyro(np.arange(n) / FS, np.zeros((n, 3)), cfg, np.random.default_rng(3))


def _csv(path, t, w):
    np.savetxt(path, np.column_stack([t, w]), delimiter=',', header='t,x,y,z', comments='',
               fmt='%.9g')
    return path


def test_allan_csv_json_plot_and_yaml(recording, tmp_path, capsys):
    t, w = recording
    src = _csv(tmp_path / 'static.csv', t, w)
    out, png = tmp_path / 'a.json', tmp_path / 'a.png'
    assert main(['allan', str(src), '--json', str(out), '--plot', str(png)]) == 0
    d = json.loads(out.read_text())
    for key in ('arw_rad_per_sqrt_s', 'bias_instability_rad_s', 'rrw_rad_per_s_sqrt_s'):
        assert len(d[key]) == 3
    # the ARW is known to a few percent even from 30 min
    np.testing.assert_allclose(np.array(d['arw_rad_per_sqrt_s']) / DEG, 0.02, rtol=0.1)
    assert png.stat().st_size > 20_000
    text = capsys.readouterr().out
    assert 'gyro_model:' in text and 'rate_change_threshold_rad_s' in text


def test_allan_reads_a_bag_topic(recording, tmp_path):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message

    from lct_ff.bag.writer import BagWriter
    t, w = recording
    bag = tmp_path / 'bag'
    with BagWriter(bag) as wr:
        wr.add_topic('/gyro/rate_raw', 'geometry_msgs/msg/Vector3Stamped')
        for ti, wi in zip(t[:6000], w[:6000]):
            m = Vector3Stamped()
            t_ns = 10**12 + int(round(ti * 1e9))
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
            m.vector.x, m.vector.y, m.vector.z = (float(x) for x in wi)
            wr.write('/gyro/rate_raw', serialize_message(m), t_ns, t_ns)
    out = tmp_path / 'b.json'
    assert main(['allan', str(bag), '--json', str(out)]) == 0
    from lct_ff.core.allan import allan_deviation
    ref = allan_deviation(t[:6000], w[:6000])
    got = json.loads(out.read_text())
    np.testing.assert_allclose(got['arw_rad_per_sqrt_s'], ref.arw_rad_per_sqrt_s, rtol=1e-6)
    assert main(['allan', str(bag), '--topic', '/gyro/rate']) == 2     # not in the bag


@pytest.mark.parametrize('edit, needle', [
    (lambda t, w: (t[:50], w[:50]), 'at least 100 samples, got 50'),
    (lambda t, w: (np.r_[t[:500], t[499:1000]], np.r_[w[:500], w[499:1000]]),
     'must increase strictly'),
])
def test_allan_bad_input_is_a_clear_error(recording, tmp_path, capsys, edit, needle):
    t, w = edit(*recording)
    src = _csv(tmp_path / 'bad.csv', t, w)
    assert main(['allan', str(src)]) == 2
    assert needle in capsys.readouterr().err


def test_allan_gap_is_a_stated_warning(recording, tmp_path, capsys):
    t, w = recording
    t = t[:10000].copy()
    t[5000:] += 2.0
    src = _csv(tmp_path / 'gap.csv', t, w[:10000])
    assert main(['allan', str(src)]) == 0
    assert 'warning: 1 gap(s)' in capsys.readouterr().err


def test_allan_csv_header_checked(tmp_path, capsys):
    p = tmp_path / 'h.csv'
    p.write_text('time,a,b,c\n0,0,0,0\n')
    assert main(['allan', str(p)]) == 2
    assert 'header must be t,x,y,z' in capsys.readouterr().err


def test_sweep_cli(tmp_path, capsys):
    out = tmp_path / 's.json'
    assert main(['sweep', '--amplitudes', '0.003', '0.0065', '0.012', '--duration', '40',
                 '--eval-from', '5', '--json', str(out), '--plot', str(tmp_path / 's.png')]) == 0
    assert 'crossover: G =' in capsys.readouterr().out
    assert json.loads(out.read_text())['crossover']['peak_accel_deg_s2'] > 0
    assert main(['sweep', '--amplitudes', '0.01']) == 2


def test_simulate_budget_paper(tmp_path, capsys):
    scen = tmp_path / 's.yaml'
    scen.write_text('scenario:\n  duration_s: 60\n')
    out = tmp_path / 'b.json'
    assert main(['simulate', '--budget', '--scenario', 'paper', '--scenario-file', str(scen),
                 '--json', str(out), '--plot', str(tmp_path / 'b.png')]) == 0
    text = capsys.readouterr().out
    assert 'ARW (white rate noise)' in text and 'not in this scenario' in text
    d = json.loads(out.read_text())
    present = [r for r in d['rows'] if r['present']]
    assert {r['source'] for r in present} == {'arw', 'dynamics', 'quantisation'}
    # the first 60 s of the paper run: the 5 ms hold of the estimate at 0.2 rad/s (Table 2's
    # evaluation) is the estimator's own floor; of the sensor's sources the ARW is all that
    # counts, and the squares add up
    arw = next(r for r in present if r['source'] == 'arw')
    assert arw['share_of_total2'] > 0.3
    assert all(abs(r['share_of_total2']) < 0.02 for r in present if r is not arw)
    assert d['closes']
