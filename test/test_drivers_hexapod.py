"""Newport XPS/HXP client against the emulator on 127.0.0.1: values, errors, timeouts, drops."""
from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import poll_until
from scipy.spatial.transform import Rotation

from lct_ff.core.quaternion import euler_321_from_quat, quat_angle
from lct_ff.drivers import hexapod as hx
from lct_ff.drivers.emulators import HexapodEmulator, MotionTruth
from lct_ff.drivers.terminal_link import Backoff
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import DampedSinusoid

POSE = (np.array([1.5, -2.0, 0.25]), np.array([0.3, -0.7, 1.1]))
FAST = Backoff(initial_s=0.02, max_s=0.1)


def _wait(pred, timeout_s=5.0):
    return poll_until(pred, timeout_s)


@pytest.fixture
def emu():
    e = HexapodEmulator(lambda t: POSE).start()
    yield e
    e.stop()


@pytest.fixture
def client(emu):
    c = hx.HexapodClient(hx.HexapodConfig(port=emu.port, timeout_s=0.2, backoff=FAST))
    yield c
    c.close()


# ------------------------------------------------------------------ conventions
def test_default_convention_is_eq9():
    rng = np.random.default_rng(4)
    uvw = rng.uniform(-30, 30, (50, 3))
    q = hx.quat_from_uvw(uvw)
    # Eq 9's hexapod Euler angles of the quaternion are U, V, W again (to float precision)
    np.testing.assert_allclose(np.degrees(euler_321_from_quat(q)), uvw, atol=1e-10)
    # and it is scipy's extrinsic x-y-z sequence (= intrinsic Z-Y'-X'')
    ref = Rotation.from_euler('xyz', uvw, degrees=True).as_quat()
    assert np.all(quat_angle(q, ref) < 1e-12)
    assert np.all(quat_angle(hx.quat_from_uvw(uvw, 'ZYX'), ref) < 1e-12)


def test_reversed_conventions():
    uvw = np.array([[5.0, -3.0, 12.0]])
    ref = Rotation.from_euler('zyx', uvw[:, ::-1], degrees=True).as_quat()
    assert quat_angle(hx.quat_from_uvw(uvw, 'zyx'), ref) < 1e-12
    assert quat_angle(hx.quat_from_uvw(uvw, 'XYZ'), ref) < 1e-12
    # the two orders differ for a combined rotation (so the parameter matters)
    assert quat_angle(hx.quat_from_uvw(uvw, 'xyz'), hx.quat_from_uvw(uvw, 'zyx')) > 1e-3


@pytest.mark.parametrize('uvw, axis', [((10, 0, 0), 0), ((0, 10, 0), 1), ((0, 0, 10), 2)])
def test_single_axis_rotation(uvw, axis):
    q = hx.quat_from_uvw(uvw)
    expected = np.zeros(4)
    expected[axis] = np.sin(np.radians(5.0))
    expected[3] = np.cos(np.radians(5.0))
    np.testing.assert_allclose(q, expected, atol=1e-15)


@pytest.mark.parametrize('bad, match', [((1, 2), 'shape'), ((0, np.nan, 0), 'finite')])
def test_bad_angles_refused(bad, match):
    with pytest.raises(LctFfError, match=match):
        hx.quat_from_uvw(bad)


def test_bad_convention_refused():
    with pytest.raises(LctFfError, match='convention'):
        hx.HexapodConfig(rotation_convention='xzy')


# ------------------------------------------------------------------ replies
@pytest.mark.parametrize('text, error, values', [
    ('0,1.5,2,EndOfAPI', 0, ('1.5', '2')),
    ('-17,EndOfAPI', -17, ()),
    ('0,EndOfAPI', 0, ()),
    ('0,1.5,2', hx.ERR_MALFORMED, ()),                  # no terminator
    ('abc,EndOfAPI', hx.ERR_MALFORMED, ()),
])
def test_parse_reply(text, error, values):
    r = hx.parse_reply(text)
    assert (r.error, r.values) == (error, values)


# ------------------------------------------------------------------ client vs emulator
def test_pose_values_and_attitude(client):
    s = client.position_current()
    assert s.ok
    np.testing.assert_allclose(s.xyz_mm, POSE[0], atol=1e-9)      # %.9f on the wire
    np.testing.assert_allclose(s.uvw_deg, POSE[1], atol=1e-9)
    assert quat_angle(s.q, hx.quat_from_uvw(POSE[1])) < 1e-10
    assert 0 < s.round_trip_s < 0.2


@pytest.mark.parametrize('code', [-1, -5, -17, -22])
def test_controller_error_codes_are_reported_not_raised(emu, client, code):
    emu.force_error, emu.force_error_count = code, 1
    s = client.position_current()
    assert s.error == code and s.q is None
    assert client.counts['controller_errors'] == 1
    assert str(code) in client.last_error
    assert client.position_current().ok                 # same connection keeps working
    assert client.counts['connects'] == 1


def test_wrong_group_gives_minus_19(emu):
    c = hx.HexapodClient(hx.HexapodConfig(port=emu.port, group='NOPE', backoff=FAST))
    try:
        assert c.position_current().error == -19
        assert 'group' in c.error_string(-19)
    finally:
        c.close()


def test_timeout_drops_the_connection_then_recovers(emu, client):
    assert client.position_current().ok
    emu.reply_delay_s = 0.5
    s = client.position_current()
    assert s.error == hx.ERR_TIMEOUT and not client.connected
    assert client.counts['timeouts'] == 1
    emu.reply_delay_s = 0.0
    assert _wait(lambda: client.position_current().ok)
    assert client.counts['connects'] == 2


def test_dropped_connection_reconnects(emu, client):
    assert client.position_current().ok
    emu.drop_next = True
    assert client.position_current().error == hx.ERR_DISCONNECTED
    assert client.counts['disconnects'] == 1
    assert _wait(lambda: client.position_current().ok)


def test_controller_down_then_back(emu, client):
    assert client.position_current().ok
    emu.stop()
    errors = {client.position_current().error for _ in range(5)}
    assert errors <= {hx.ERR_DISCONNECTED, hx.ERR_NOT_CONNECTED}
    assert client.counts['connect_failures'] >= 1 or hx.ERR_NOT_CONNECTED in errors
    emu.start()                         # same port: a controller reboot
    assert _wait(lambda: client.position_current().ok)


def test_garbage_reply_is_malformed():
    emu = HexapodEmulator(lambda t: (np.zeros(3), np.array([np.nan, 0.0, 0.0]))).start()
    c = hx.HexapodClient(hx.HexapodConfig(port=emu.port, backoff=FAST))
    try:
        s = c.position_current()
        assert s.error == hx.ERR_MALFORMED and c.counts['malformed'] == 1
    finally:
        c.close()
        emu.stop()


def test_emulator_pose_follows_the_motion():
    t0 = 1000.0
    truth = MotionTruth(DampedSinusoid(), t_epoch_s=t0, duration_s=20.0, dt_s=1e-3)
    for t in (t0, t0 + 3.2, t0 + 19.5):
        xyz, uvw = truth.pose_at(t)
        assert quat_angle(hx.quat_from_uvw(uvw), truth.q_at(t)) < 1e-12
        assert np.all(xyz == 0)
