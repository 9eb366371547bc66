"""gyro_calibrator through a clock step of an input keeps its averaging window.

The online bias is the mean of the last ``window_updates`` (10) Eq 3 samples, one per ADCS
interval. After a clock step of the ADCS or the gyro the calibrator re-initialises on the new
time line; restarted as a fresh estimator from its bias, it replaced that bias by the mean of
*one* sample at the first interval on the new line, so for the next updates the bias carried
one interval's noise (about sqrt(10) times the window's) and every 1 s arc the propagator ran
on it drifted with it: in the live fault matrix the pointing error stayed outside the
no-fault band for up to 6.9 s after an ADCS step of +0.5 s. The samples accepted before the
step measure the same gyro bias (a clock does not change it): the window goes on across the
step.

In process (the node's own callbacks, fed serialized messages), on a seeded stream: a
constant body rate, the gyro with a bias and white noise at 200 Hz, the exact ADCS attitude
at 1 Hz; the node clock is the stream's (each message 1 ms after its true time)."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_helpers import RosTestContext

from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.nodes.gyro_calibrator import GyroCalibratorNode
from lct_ff.ros import convert

pytestmark = pytest.mark.ros

S = 1_000_000_000
DT = 5_000_000
T0 = 1_800_000_000 * S
W_TRUE = np.array([0.01, -0.02, 0.015])          # rad/s
B_TRUE = np.radians([0.05, -0.03, 0.02])          # rad/s, the bias the calibrator learns
SIGMA = 0.005                                    # rad/s per sample at 200 Hz (white)


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('calibrator_clock_step_probe')
    yield ctx
    ctx.close()


def _feed(node, clock, step_input: str, step_s: float, seconds: int = 45, step_at: int = 25,
          seed: int = 3):
    """Feed the stream; return per accepted ADCS update (its true time s, the node's Eq 3
    sample, its bias after it)."""
    rng = np.random.default_rng(seed)
    raw_w = convert.Vector3StampedWriter('gyro')
    adcs_w = convert.QuaternionStampedWriter('hexapod')
    out = []
    step_ns = int(round(step_s * S))
    for k in range(seconds * 200 + 1):
        t = T0 + k * DT
        stepped = t >= T0 + step_at * S
        clock[0] = t + 1_000_000
        w = W_TRUE - B_TRUE + rng.normal(0.0, SIGMA, 3)
        node.on_raw(raw_w.fill(t + (step_ns if stepped and step_input == 'gyro' else 0), w))
        if k % 200 == 0:
            q = quat_from_rotvec(W_TRUE * (k * DT * 1e-9))
            n_acc = node.estimator.accepted
            node.on_adcs(adcs_w.fill(t + (step_ns if stepped and step_input == 'adcs'
                                          else 0), q))
            # the interval is processed when the gyro reaches its end: at the next sample
            out.append((k * DT * 1e-9, n_acc))
    return out


@pytest.mark.parametrize('step_input, step_s', [('adcs', 0.5), ('adcs', -5.0),
                                                 ('gyro', -0.5)])
def test_window_kept_across_a_clock_step(ros, tmp_path, step_input, step_s):
    node = GyroCalibratorNode(context=ros.context, parameter_overrides=[
        Parameter('mode', value='online'), Parameter('state_file', value='')])
    clock = [0]
    node.raw_gate.clock_ns = node.adcs_gate.clock_ns = lambda: clock[0]
    samples, biases = [], []
    orig = node.estimator.__class__._process

    def record(est, interval):
        b = orig(est, interval)
        if b is not None:
            samples.append(est.last_sample_rad_s.copy())
            biases.append(b.copy())
        return b
    try:
        node.estimator.__class__._process = record
        _feed(node, clock, step_input, step_s)
        gate = node.adcs_gate if step_input == 'adcs' else node.raw_gate
        assert gate.steps == 1 and gate.last_step_ns == int(round(step_s * S))
    finally:
        node.estimator.__class__._process = orig
        node.destroy_node()
    samples, biases = np.array(samples), np.array(biases)
    n = 10
    # every bias the node computed is the mean of the last (up to) 10 samples it accepted,
    # across the step too (a fresh estimator: the mean of those since the step only)
    for i in range(len(biases)):
        np.testing.assert_allclose(biases[i], samples[max(0, i - n + 1):i + 1].mean(axis=0),
                                   rtol=0, atol=1e-15, err_msg=f'update {i}')
    # and so the bias after the step is as good as the window before it: no update after
    # the step is off the truth by more than the worst full window before it, plus a margin
    # for the 10 new samples drawn (the sample spread over sqrt(10))
    err = np.linalg.norm(biases - B_TRUE, axis=1)
    spread = np.linalg.norm(samples - B_TRUE, axis=1)
    before = err[n:20]
    after = err[22:]          # the step is at 25 s: the samples from the new time line
    assert after.size >= 10
    assert after.max() < before.max() + 2 * spread[:20].std() / np.sqrt(n), (
        after.max(), before.max())
