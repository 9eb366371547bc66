"""Sensor validity end to end: the driver's flag (``±inf`` at full scale), and a propagator
node process that stops publishing from the first flagged sample until a clean arc after it,
so that no command is computed from an estimate the saturation corrupted."""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from ros_helpers import RosTestContext, propagator_probe

from lct_ff.core.propagation import QuaternionPropagator
from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.drivers.backends import GyroReading
from lct_ff.drivers.frames import GYRO_FLAG_FIFO_OVERFLOW
from lct_ff.drivers.iam20380 import SampleValidity, rate_rad_s_from_counts
from lct_ff.ros import convert

DT = 5_000_000
FS = float(rate_rad_s_from_counts(32767, 0))          # +-250 dps full scale, rad/s


@pytest.mark.parametrize('omega, fs_sel, flags, expect', [
    ((0.1, -0.2, 0.3), 0, 0, None),                               # valid
    ((FS, 0.0, 0.0), 0, 0, (math.inf, 0.0, 0.0)),                 # at full scale
    ((0.0, -0.995 * FS, 0.0), 0, 0, (0.0, -math.inf, 0.0)),       # near it (99 %)
    ((0.0, 0.98 * FS, 0.0), 0, 0, None),                          # 98 %: valid
    ((FS, 0.0, 0.0), 1, 0, None),                                 # FS_SEL 1: +-500 dps
    ((0.1, 0.2, -0.3), 0, GYRO_FLAG_FIFO_OVERFLOW, (math.inf, math.inf, -math.inf)),
])
def test_driver_flags_full_scale_and_frame_status(omega, fs_sel, flags, expect):
    v = SampleValidity(250, 0.99)
    reading = GyroReading(1.0, np.array(omega), 25.0, 0, fs_sel, flags)
    (got,) = v.flags([reading], [(1_000_000_000, np.array(omega), 25.0)])
    if expect is None:
        assert got is None and v.flagged == 0
    else:
        np.testing.assert_array_equal(got, expect)
        assert v.flagged == 1 and v.last_ns == 1_000_000_000


def test_injected_full_scale_reads_the_full_scale():
    v = SampleValidity(250, 0.99)
    samples = [(k * DT, np.array([0.01, -0.02, 0.0]), None) for k in range(4)]
    got = v.flags([None] * 4, samples, fault_end_ns=2 * DT)
    assert [g is not None for g in got] == [True, True, False, False]
    np.testing.assert_array_equal(got[0], (math.inf, -math.inf, math.inf))


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_propagator_publishes_nothing_from_a_saturated_arc(tmp_path):
    ros = RosTestContext('saturation_probe')
    ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    try:
        params = {'gyro_max_gap_s': 0.05}
        with propagator_probe(ros, tmp_path, params) as (out, pub_gyro, pub_adcs):
            t0 = (time.time_ns() // 1_000_000_000 - 30) * 1_000_000_000
            w = np.array([0.01, -0.02, 0.03])
            ref = QuaternionPropagator()
            q = {0: quat_from_rotvec([0.1, 0.0, 0.0])}
            ref.reset(0.0, q[0])
            pub_adcs.publish(convert.quaternion_stamped(t0, q[0], 'hexapod'))
            ros.wait_diagnostics('attitude_propagator',
                                 lambda d: d['values'].get('pending_updates') == '1'
                                 or d['values'].get('resets') == '1')
            flagged = range(240, 280)                    # 1.2-1.4 s: at full scale
            expected = {}
            for k in range(0, 601):
                t = t0 + k * DT
                if k in flagged:
                    pub_gyro.publish(convert.vector3_stamped(t, [math.inf] * 3, 'lct_body'))
                else:
                    pub_gyro.publish(convert.vector3_stamped(t, w, 'lct_body'))
                    qk = ref.propagate(k * DT * 1e-9, w)
                    if k < 240 or k >= 400:
                        expected[t] = qk
                if k in (200, 400):          # updates at 1 s (before) and 2 s (after): the truth
                    ref_q = ref.propagate(k * DT * 1e-9, w) if k == 200 else qk
                    pub_adcs.publish(convert.quaternion_stamped(t, ref_q, 'hexapod'))
                if k % 50 == 0:
                    n = len(expected) - 60
                    ros.wait(lambda n=n: len(out) >= n, 20.0, 'attitudes')
            ros.wait(lambda: len(out) >= len(expected), 20.0, f'{len(expected)} attitudes')
            d = ros.wait_diagnostics('attitude_propagator',
                                     lambda d: d['values'].get('gyro_saturated_samples') == '40')
            stamps = [convert.stamp_to_ns(m.header.stamp) for m in out]
            # nothing published from the first flagged sample to the update after the last one
            assert stamps == sorted(expected), (len(stamps), len(expected))
            np.testing.assert_allclose(convert.quaternion_batch(out)[1],
                                       [expected[t] for t in stamps], rtol=0, atol=1e-12)
            assert d['values']['adcs_skipped_saturated'] == '0'
    finally:
        ros.close()
