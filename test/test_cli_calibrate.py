"""``lct-ff calibrate static|mounting``: CSV and MCAP inputs, YAML/JSON outputs, refusals."""
import json
import subprocess
import sys

import numpy as np
import pytest

from lct_ff.cli import main
from lct_ff.core.calibration import DEG, StaticCalibration, paper_eq23
from lct_ff.core.mounting import angle_errors_deg, rotation_gyro_from_fsm
from lct_ff.sim.turntable import TurntableProfile

SIGMA = 0.02 / np.sqrt(0.005) * DEG        # paper noise per 200 Hz sample


def write_static_csv(path, axes=(0, 1, 2), seed=0):
    p = TurntableProfile(axes=axes)
    t = np.arange(0.0, p.duration_s, 0.005)
    ref = p.omega_body_rad_s(t)
    meas = paper_eq23().invert(ref) + np.random.default_rng(seed).normal(0, SIGMA, ref.shape)
    with open(path, 'w') as f:
        f.write('# turntable run\nt,ref_x,ref_y,ref_z,meas_x,meas_y,meas_z\n')
        np.savetxt(f, np.column_stack([t, ref, meas]), delimiter=',', fmt='%.17g')
    return path


def test_static_csv_to_yaml(tmp_path, capsys):
    csv = write_static_csv(tmp_path / 'run.csv')
    out = tmp_path / 'calib.yaml'
    assert main(['calibrate', 'static', '--input', str(csv), '--output', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'C (± 1 sigma)' in text and 'residual RMS' in text
    assert 'WARNING: det C' in text and 'opposite handedness' in text
    cal = StaticCalibration.from_yaml(out)
    # paper noise, 5 min profile: C within 1e-3, b within 5e-3 deg/s (≈ 5 sigma, see fit test)
    assert np.max(np.abs(cal.C - paper_eq23().C)) < 1e-3
    assert np.max(np.abs(cal.b_rad_s - paper_eq23().b_rad_s)) < 5e-3 * DEG
    assert '# WARNING: det C' in out.read_text() and 'sigma C' in out.read_text()


def test_static_refuses_missing_axis(tmp_path, capsys):
    csv = write_static_csv(tmp_path / 'xy.csv', axes=(0, 1))
    assert main(['calibrate', 'static', '--input', str(csv)]) == 2
    err = capsys.readouterr().err
    assert 'axis z' in err and 'does not excite every axis' in err


@pytest.mark.parametrize('content, match', [
    ('t,ref_x,ref_y\n1,2,3\n', 'missing'),
    ('t,ref_x,ref_y,ref_z,meas_x,meas_y,meas_z\n1,2,3,4,5,6\n', 'line 2'),
    ('t,ref_x,ref_y,ref_z,meas_x,meas_y,meas_z\n1,2,3,4,5,6,nan\n', 'non-finite'),
    ('', 'empty'),
])
def test_static_bad_csv(tmp_path, capsys, content, match):
    p = tmp_path / 'bad.csv'
    p.write_text(content)
    assert main(['calibrate', 'static', '--input', str(p)]) == 2
    assert match in capsys.readouterr().err


def test_static_from_mcap_bag(tmp_path, capsys):
    from rclpy.serialization import serialize_message

    from lct_ff.bag.writer import BagWriter
    from lct_ff.ros.convert import quaternion_stamped, vector3_stamped
    from lct_ff.sim.truth import integrate_attitude
    # 3 s holds (noise-free rates: the fit's error is the ramps' differencing, 7e-6 in C, as
    # against 2e-6 with 10 s holds; a third of the bag to write and read)
    p = TurntableProfile(hold_s=3.0, rest_s=1.0)
    t = np.arange(0.0, p.duration_s, 0.005)
    w = p.omega_body_rad_s(t)
    q = integrate_attitude(t, w)
    truth = StaticCalibration(np.diag([1.01, 0.99, 1.0]) + 0.01, [0.01, -0.02, 0.005])
    raw = truth.invert(w)
    t0 = 1_700_000_000_000_000_000
    bag = tmp_path / 'bag'
    with BagWriter(bag) as wr:
        wr.add_topic('/gyro/rate_raw', 'geometry_msgs/msg/Vector3Stamped')
        wr.add_topic('/truth/attitude', 'geometry_msgs/msg/QuaternionStamped')
        for i in range(t.size):
            ns = t0 + int(round(t[i] * 1e9))
            wr.write('/gyro/rate_raw', serialize_message(vector3_stamped(ns, raw[i], 'gyro')),
                     log_time_ns=ns, publish_time_ns=ns)
            wr.write('/truth/attitude', serialize_message(quaternion_stamped(ns, q[i], 'b')),
                     log_time_ns=ns, publish_time_ns=ns)
    out = tmp_path / 'c.yaml'
    assert main(['calibrate', 'static', '--input', str(bag), '--output', str(out)]) == 0
    cal = StaticCalibration.from_yaml(out)
    # the reference comes from differencing 200 Hz attitudes (midpoint rates, interpolated):
    # exact on holds, ~accel*dt/2 off on the ramps; C and b recover to 1e-3 / 1e-4 rad/s
    assert np.max(np.abs(cal.C - truth.C)) < 1e-3
    assert np.max(np.abs(cal.b_rad_s - truth.b_rad_s)) < 1e-4
    assert 'WARNING' not in capsys.readouterr().out


def write_mounting_csv(path, angles, seed=0, sigma=SIGMA):
    tt = np.arange(0.0, 180.0, 0.005)
    w3 = np.column_stack([np.sin(2 * np.pi * tt / 20), np.sin(2 * np.pi * tt / 27 + 1),
                          0 * tt]) * 15 * DEG
    g = w3 @ rotation_gyro_from_fsm(angles).T
    g = g + np.random.default_rng(seed).normal(0, sigma, g.shape)
    with open(path, 'w') as f:
        f.write('t,fsm_x,fsm_y,gyro_x,gyro_y,gyro_z\n')
        np.savetxt(f, np.column_stack([tt, w3[:, :2], g]), delimiter=',', fmt='%.17g')
    return path


def test_mounting_csv_to_json_via_console_entry(tmp_path):
    angles = np.array([30.0, 75.0, 130.0])
    csv = write_mounting_csv(tmp_path / 'm.csv', angles)
    js = tmp_path / 'm.json'
    code = ('import sys; from lct_ff.cli import main; '
            f'sys.exit(main(["calibrate", "mounting", "--input", {str(csv)!r}, '
            f'"--json", {str(js)!r}]))')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert 'R_est (Eq 24, 3x2)' in r.stdout and 'alpha' in r.stdout
    d = json.loads(js.read_text())
    assert np.array(d['R_est']).shape == (3, 2) and np.array(d['R']).shape == (3, 3)
    # paper noise, 3 min sweep: α/γ errors ~0.03 deg (β amplified 3.9x), β ~0.005 deg
    err = angle_errors_deg(d['angles_deg'], angles)
    assert np.all(np.abs(err) < [0.15, 0.03, 0.15])


def test_mounting_axis_signs_from_calibration(tmp_path, capsys):
    angles = np.array([10.0, -20.0, 40.0])
    tt = np.arange(0.0, 60.0, 0.005)
    w3 = np.column_stack([np.sin(tt), np.cos(0.7 * tt), 0 * tt]) * DEG
    g = (w3 @ rotation_gyro_from_fsm(angles).T) * [1, 1, -1]
    csv = tmp_path / 'r.csv'
    np.savetxt(csv, np.column_stack([tt, w3[:, :2], g]), delimiter=',',
               header='t,fsm_x,fsm_y,gyro_x,gyro_y,gyro_z', comments='')
    cal = paper_eq23().to_yaml(tmp_path / 'eq23.yaml')
    js = tmp_path / 'r.json'
    assert main(['calibrate', 'mounting', '--input', str(csv), '--calibration', str(cal),
                 '--json', str(js)]) == 0
    assert 'axis z' in capsys.readouterr().out
    d = json.loads(js.read_text())
    assert d['reflection'] is True
    np.testing.assert_allclose(d['angles_deg'], angles, atol=1e-6)
    assert main(['calibrate', 'mounting', '--input', str(csv), '--axis-signs', '1,1']) == 2


@pytest.mark.ros
def test_static_yaml_is_the_calibrator_nodes_parameter_file(tmp_path):
    """The written YAML, loaded by a real gyro_calibrator process, gives Eq 2 on the wire."""
    from geometry_msgs.msg import Vector3Stamped
    from ros_helpers import NodeProcess, RosTestContext

    from lct_ff.ros import convert
    csv = write_static_csv(tmp_path / 'run.csv', seed=3)
    out = tmp_path / 'calib.yaml'
    assert main(['calibrate', 'static', '--input', str(csv), '--output', str(out)]) == 0
    cal = StaticCalibration.from_yaml(out)
    ros = RosTestContext('calibrate_cli_probe')
    node = NodeProcess('gyro_calibrator', [out], log_dir=tmp_path)
    try:
        box = ros.received.setdefault('/gyro/rate', [])
        ros.subscribe(Vector3Stamped, '/gyro/rate')
        pub = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        ros.wait_matched(pub, 1, 30.0)
        raw = np.random.default_rng(1).normal(0, 0.1, (20, 3))
        t0 = 1_000_000_000_000
        for k in range(20):
            pub.publish(convert.vector3_stamped(t0 + k * 5_000_000, raw[k], 'gyro'))
        ros.wait(lambda: len(box) >= 20, 20.0, '20 calibrated samples')
        _, w = convert.vector3_batch(box[:20])
        # no ADCS yet: online bias 0, so the node publishes exactly Eq 2 of the fitted C, b
        np.testing.assert_allclose(w, cal.apply(raw), rtol=0, atol=1e-16)
        assert cal.is_reflection                     # the Eq 23 handedness made it through
    finally:
        assert node.stop() == 0, node.output()
        ros.close()
