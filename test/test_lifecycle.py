"""The managed nodes (``gyro_driver``, ``adcs_source``, ``fsm_commander``; lct_ff.ros.lifecycle)
driven through every transition with the lifecycle services, from this test process (rclpy
clients of lifecycle_msgs' ChangeState / GetState), each node its own process: nothing is
published while a node is not active, the commander parks the mirror at ``park_angle_deg`` on
deactivate (DAC codes checked against Eq 18 evaluated here from config/fsm.yaml), ``/diagnostics``
reports each state, a configure whose device is absent fails and says why (the node stays
unconfigured), the same configure succeeds once the device (a real pseudo-terminal) is there,
and ``autostart`` retries until it is."""
import math
import os
from pathlib import Path
import signal
import socket
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from ros_helpers import ROOT, NodeProcess, RosTestContext
import yaml

from lct_ff.ros import convert
from lct_ff.ros.lifecycle import AUTOSTART_RETRY_S

CONFIG = ROOT / 'config'


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('lifecycle_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=10)
    yield ctx
    ctx.close()


class Lifecycle:
    """The lifecycle services of one remote node."""

    def __init__(self, ros, name: str):
        self.ros, self.name = ros, name
        self.change = ros.node.create_client(ChangeState, f'/{name}/change_state')
        self.get = ros.node.create_client(GetState, f'/{name}/get_state')
        ros.wait(lambda: self.change.service_is_ready() and self.get.service_is_ready(), 30.0,
                 f'{name} lifecycle services')

    def _call(self, client, req):
        future = client.call_async(req)
        self.ros.wait(future.done, 30.0, f'{self.name} {client.srv_name} answer')
        return future.result()

    def set(self, transition_id: int) -> bool:
        return self._call(self.change, ChangeState.Request(
            transition=Transition(id=transition_id))).success

    def state(self) -> str:
        return self._call(self.get, GetState.Request()).current_state.label

    def close(self) -> None:
        self.ros.node.destroy_client(self.change)
        self.ros.node.destroy_client(self.get)


def _diag_after(ros, name: str, t_ns: int, cond=lambda d: True, timeout_s: float = 20.0):
    """The first ``/diagnostics`` report of ``name`` made (header stamp, the node's clock)
    after ``t_ns`` (host time) that meets ``cond``; reports come at 1 Hz."""
    from lct_ff.ros.diagnostics import status_to_dict
    box = {}

    def ok():
        for arr in ros.received.get('/diagnostics', []):
            if convert.stamp_to_ns(arr.header.stamp) <= t_ns:
                continue
            for st in arr.status:
                if st.name == name:
                    d = box['last'] = status_to_dict(st)
                    if cond(d):
                        box['d'] = d
                        return True
        return False
    try:
        ros.wait(ok, timeout_s, f'{name} diagnostics')
    except AssertionError as exc:
        raise AssertionError(f'{exc}; last report: {box.get("last")}') from None
    return box['d']


def _stamps(box) -> list[int]:
    return [convert.stamp_to_ns(m.header.stamp) for m in box]


def test_gyro_driver_every_transition(ros, tmp_path):
    ros.subscribe(Vector3Stamped, '/gyro/rate_raw')
    box = ros.received['/gyro/rate_raw']
    node = NodeProcess('gyro_driver', [CONFIG / 'gyro_driver.yaml'],
                       {'autostart': False, 'epoch_ns': 0}, log_dir=tmp_path)
    lc = Lifecycle(ros, 'gyro_driver')
    try:
        ros.wait_publishers('/gyro/rate_raw')
        assert lc.state() == 'unconfigured'
        d = _diag_after(ros, 'gyro_driver', time.time_ns())
        assert d['values']['lifecycle_state'] == 'unconfigured'
        assert (d['level'], d['message']) == ('WARN', 'unconfigured: waiting for configure')
        assert box == []                    # a full report period (1 s) and nothing published

        assert lc.set(Transition.TRANSITION_CONFIGURE) and lc.state() == 'inactive'
        d = _diag_after(ros, 'gyro_driver', time.time_ns())
        assert d['values']['lifecycle_state'] == 'inactive' and d['level'] == 'WARN'
        assert d['message'].startswith('inactive: not publishing')
        assert box == []

        t_activate = time.time_ns()
        assert lc.set(Transition.TRANSITION_ACTIVATE) and lc.state() == 'active'
        ros.wait(lambda: len(box) >= 40, 20.0, 'samples once active')
        d = _diag_after(ros, 'gyro_driver', time.time_ns(), lambda d: d['level'] == 'OK')
        assert d['values']['lifecycle_state'] == 'active' and d['message'] == 'publishing'
        # epoch 0: the activation time; the first sample is on the grid just after it
        assert min(_stamps(box)) >= t_activate - 5_000_000

        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        t_off = time.time_ns()              # the ticker is stopped before the answer
        assert lc.state() == 'inactive'
        _diag_after(ros, 'gyro_driver', time.time_ns(),
                    lambda d: d['values']['lifecycle_state'] == 'inactive')
        # a whole report period later: nothing sampled after the deactivation was published
        assert max(_stamps(box)) <= t_off
        n_before = len(box)

        t_again = time.time_ns()
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        ros.wait(lambda: len(box) >= n_before + 40, 20.0, 'samples after re-activation')
        resumed = _stamps(box)[n_before:]
        # publishing resumes from now: no burst of the samples of the inactive time
        assert min(resumed) >= t_again - 5_000_000
        assert all(b > a for a, b in zip(resumed, resumed[1:]))

        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        assert lc.set(Transition.TRANSITION_CLEANUP) and lc.state() == 'unconfigured'
        # not a transition of the unconfigured state: refused, the state kept
        assert not lc.set(Transition.TRANSITION_ACTIVATE) and lc.state() == 'unconfigured'
        assert lc.set(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert lc.state() == 'finalized'
        assert node.proc.poll() is None, node.output()
        assert 'transition id 3 refused: not a transition of the unconfigured state' \
            in node.output()
    finally:
        lc.close()
        assert node.stop(signal.SIGINT) == 0, node.output()
    out = node.output()
    assert 'FATAL' not in out and 'Traceback' not in out, out


def _eq18_codes(angle_deg) -> list[float]:
    """Eq 18 from config/fsm.yaml, evaluated here: code = a0 + a1 θ + a2 θ² + a3 θ³, rounded."""
    p = yaml.safe_load((CONFIG / 'fsm.yaml').read_text())['fsm_commander']['ros__parameters']
    out = []
    for a, key in zip(angle_deg, ('dac_coeffs_x', 'dac_coeffs_y')):
        th = math.radians(a)
        c = p[key]
        out.append(float(round(c[0] + c[1] * th + c[2] * th ** 2 + c[3] * th ** 3)))
    return out


def test_fsm_commander_commands_only_when_active_and_parks_on_deactivate(ros, tmp_path):
    park = [0.5, -0.25]
    for topic in ('/fsm/dac', '/fsm/command'):
        ros.subscribe(Vector3Stamped, topic)
    dac, cmd = ros.received['/fsm/dac'], ros.received['/fsm/command']
    node = NodeProcess('fsm_commander', [CONFIG / 'fsm.yaml', CONFIG / 'fsm_commander.yaml'],
                       {'autostart': False, 'park_angle_deg': park,
                        # the test's own attitudes, sent from a loaded host: none withheld
                        'max_command_age_s': 10.0}, log_dir=tmp_path)
    pub = ros.publisher(QuaternionStamped, '/lct/attitude')
    lc = Lifecycle(ros, 'fsm_commander')
    # a constant pointing error of 1 mrad about hexapod y and z (FSM y and x, Eq 10): a
    # command of hundreds of codes on both axes, away from the park angle
    h = math.sin(0.5e-3)
    q = [0.0, h, h, math.sqrt(1.0 - 2 * h * h)]

    def wait_sending(s):
        t = time.monotonic()
        ros.wait(lambda: (send(), time.monotonic() - t > s)[1], s + 10.0, 'attitudes sent')

    def send(n=5):
        for _ in range(n):
            pub.publish(convert.quaternion_stamped(time.time_ns(), q, 'lct_body'))
            ros.spin(0.005)
    try:
        ros.wait_matched(pub)
        ros.wait_publishers('/fsm/dac')
        for label, tid in (('unconfigured', None), ('inactive', Transition.TRANSITION_CONFIGURE)):
            if tid is not None:
                assert lc.set(tid)
            assert lc.state() == label
            wait_sending(1.5)
            d = _diag_after(ros, 'fsm_commander', time.time_ns())
            assert d['values']['lifecycle_state'] == label
            assert int(d['values']['attitudes_dropped_inactive']) > 0
            assert dac == [] and cmd == []      # nothing reaches the mirror

        assert lc.set(Transition.TRANSITION_ACTIVATE) and lc.state() == 'active'
        ros.wait(lambda: (send(), len(dac) >= 20)[1], 20.0, 'commands once active')
        assert all(abs(m.vector.x - 32768.0) > 100 and abs(m.vector.y - 32768.0) > 100
                   for m in dac), [(m.vector.x, m.vector.y) for m in dac[:3]]

        assert lc.set(Transition.TRANSITION_DEACTIVATE) and lc.state() == 'inactive'
        wait_sending(1.5)
        parked = [i for i, m in enumerate(dac) if m.vector.x == _eq18_codes(park)[0]]
        assert parked == [len(dac) - 1], 'the park command is the last one, and only once'
        last = dac[-1].vector
        assert [last.x, last.y, last.z] == _eq18_codes(park) + [0.0]
        c = cmd[-1].vector
        assert [math.degrees(c.x), math.degrees(c.y)] == pytest.approx(park, abs=1e-12)
        d = _diag_after(ros, 'fsm_commander', time.time_ns())
        assert d['values']['lifecycle_state'] == 'inactive' and d['level'] == 'WARN'
        assert d['message'] == f'inactive: no output; mirror parked at {park} deg'
        assert d['values']['parks'] == '1'

        # back to work: commands flow again (from the parked angle, a new time line)
        n = len(dac)
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        ros.wait(lambda: (send(), len(dac) >= n + 10)[1], 20.0, 'commands after re-activation')
        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        assert lc.set(Transition.TRANSITION_CLEANUP) and lc.state() == 'unconfigured'
        assert lc.set(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert lc.state() == 'finalized'
    finally:
        lc.close()
        ros.node.destroy_publisher(pub)
        assert node.stop(signal.SIGINT) == 0, node.output()
    assert 'mirror parked at [0.5, -0.25] deg mechanical' in node.output()


def _closed_tcp_port() -> int:
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()                                # nothing listens there now
    return port


# (node, params files, overrides with the absent device, the text the failure names)
ABSENT = [
    ('gyro_driver', ['gyro_driver.yaml'], {'backend': 'serial'}, 'gyro serial port'),
    ('fsm_commander', ['fsm.yaml', 'fsm_commander.yaml'], {'output': 'serial'},
     'FSM serial port'),
    ('adcs_source', ['adcs_source.yaml'], {'backend': 'hexapod'}, 'hexapod controller'),
]


@pytest.mark.parametrize('name,files,overrides,what', ABSENT, ids=[a[0] for a in ABSENT])
def test_configure_fails_while_the_device_is_absent(ros, tmp_path, name, files, overrides, what):
    port = str(tmp_path / 'ttyLCT')                      # no such device (yet)
    extra = ({'hexapod_port': _closed_tcp_port()} if name == 'adcs_source'
             else {'serial_port': port})
    node = NodeProcess(name, [CONFIG / f for f in files],
                       {'autostart': False, **overrides, **extra}, log_dir=tmp_path)
    lc = Lifecycle(ros, name)
    master = None
    try:
        assert lc.state() == 'unconfigured'
        assert not lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == 'unconfigured'
        d = _diag_after(ros, name, time.time_ns())
        assert d['level'] == 'ERROR' and d['values']['lifecycle_state'] == 'unconfigured'
        assert d['message'].startswith(f'unconfigured: configure failed: {what}')
        where = f"127.0.0.1:{extra['hexapod_port']}" if name == 'adcs_source' else repr(port)
        assert where in d['message'], d['message']
        out = node.output()
        assert f'configure failed: {what}' in out and 'stays unconfigured' in out, out
        if name != 'adcs_source':
            # the device appears (a real pseudo-terminal behind the configured path): the same
            # configure succeeds, and the node can come up
            master, slave = os.openpty()
            os.symlink(os.ttyname(slave), port)
            os.close(slave)
            assert lc.set(Transition.TRANSITION_CONFIGURE) and lc.state() == 'inactive'
            d = _diag_after(ros, name, time.time_ns())
            assert d['values']['lifecycle_state'] == 'inactive'
            assert lc.set(Transition.TRANSITION_CLEANUP) and lc.state() == 'unconfigured'
    finally:
        lc.close()
        assert node.stop(signal.SIGINT) == 0, node.output()
        if master is not None:
            os.close(master)
    assert 'Traceback' not in node.output()


def test_autostart_retries_configure_until_the_device_is_there(ros, tmp_path):
    port = tmp_path / 'ttyGYRO'
    node = NodeProcess('gyro_driver', [CONFIG / 'gyro_driver.yaml'],
                       {'backend': 'serial', 'serial_port': str(port)}, log_dir=tmp_path)
    lc = Lifecycle(ros, 'gyro_driver')
    master, slave = os.openpty()
    try:
        d = _diag_after(ros, 'gyro_driver', time.time_ns(), lambda d: d['level'] == 'ERROR')
        assert lc.state() == 'unconfigured' and 'configure failed' in d['message']
        assert f'autostart: retrying every {AUTOSTART_RETRY_S:g} s' in node.output()
        Path(port).symlink_to(os.ttyname(slave))
        # the next retry (at most AUTOSTART_RETRY_S away) configures and activates; the
        # margin is for a loaded host
        ros.wait(lambda: lc.state() == 'active', AUTOSTART_RETRY_S + 10.0,
                 'the retried configure and the activation')
    finally:
        lc.close()
        assert node.stop(signal.SIGINT) == 0, node.output()
        os.close(slave)
        os.close(master)
