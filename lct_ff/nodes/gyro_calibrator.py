"""``gyro_calibrator``: raw gyro rates to calibrated body rates (Eq 1-3) with online bias.

Subscribes ``/gyro/rate_raw`` (Vector3Stamped, sensor frame, rad/s) and ``/adcs/attitude``;
publishes ``/gyro/rate`` (Vector3Stamped, body frame, rad/s, one per raw sample, same stamp) and
``/gyro/bias`` (Vector3Stamped, body frame, rad/s, on every ADCS update).

The static calibration of Eq 2, ``ω̂ = C (ω̃ + b)`` (:class:`lct_ff.core.calibration.
StaticCalibration`, parameters ``static_c`` row-major and ``static_b_rad_s``), is applied first;
then :class:`lct_ff.core.online_bias.OnlineBiasEstimator` (``mode``: ``static``, ``online``,
``online_limited``) estimates the residual bias from the ADCS attitude increments (Eq 3), and
the published rate is the statically calibrated rate plus that bias (Eq 3 defines ``b`` as
reference minus gyro). ``/gyro/bias`` carries, stamped with each ADCS update ``t_k``, the
estimate that applies from ``t_k`` on: it is published once the raw gyro stream has reached
``t_k`` (the interval ending there is then evaluated), whichever of the two inputs arrived
first. Its value is therefore a function of the stamped inputs alone, not of their arrival
order, and ``lct-ff regress`` reproduces it exactly from any bag (publishing at the update's
arrival instead gave the old or the new estimate depending on a race between the ADCS and the
gyro processes, which a loaded host lost differently at the calibrator and at the recorder).
"""
from __future__ import annotations

from collections import deque
import dataclasses
import sys

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np

from lct_ff.core.bias_state import BiasState
from lct_ff.core.calibration import StaticCalibration
from lct_ff.core.online_bias import OnlineBiasConfig, OnlineBiasEstimator
from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics
from lct_ff.ros.gates import accept_input, frame_of, input_params, make_gates
from lct_ff.ros.node import LctNode, frame_param_check
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import ADCS_QOS, ADCS_SUB_QOS, ESTIMATOR_QOS, HISTORY_STREAM_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.timing import TimeBase, hand_off
from lct_ff.ros.topics import Topics

_DEFAULT_BIAS = OnlineBiasConfig()

#: the rate published for a sample the driver flagged (every axis: the calibration mixes them)
SATURATED = (float('inf'), float('inf'), float('inf'))

PARAMS = [
    Param('mode', _DEFAULT_BIAS.mode, 'Bias estimation: static (C, b only), online (Eq 3 '
          'window estimate), online_limited (online, rejecting windows with rate changes).',
          choices=('static', 'online', 'online_limited'), read_only=True),
    Param('static_c', [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
          'Static calibration matrix C (Eq 1-3, sensor -> body), 9 floats row-major.',
          length=9),
    Param('static_b_rad_s', [0.0, 0.0, 0.0], 'Static offset b of Eq 2 (rad/s, sensor '
          'frame), added to the raw reading before C.', length=3),
    Param('window_updates', int(_DEFAULT_BIAS.window_updates), 'ADCS updates per online '
          'bias window.', min_value=1, max_value=10000, read_only=True),
    Param('rate_change_threshold_rad_s', float(_DEFAULT_BIAS.rate_change_threshold_rad_s),
          'online_limited: a window whose rate changes more than this (rad/s) is rejected.',
          min_value=0.0, max_value=10.0, read_only=True),
    Param('max_gap_s', float(_DEFAULT_BIAS.max_gap_s), 'Online bias: a gyro gap longer than '
          'this (s) inside an ADCS interval rejects that interval.', min_value=1e-4,
          max_value=10.0, read_only=True),
    Param('max_interval_s', float(_DEFAULT_BIAS.max_interval_s), 'Online bias: a longer ADCS '
          'interval (s, a dropout) is not used.', min_value=0.01, max_value=3600.0,
          read_only=True),
    Param('max_rate_rad_s', 40.0, 'A raw rate with a component beyond this (rad/s) is '
          'rejected as implausible (the IAM-20380 full scale is at most 34.9 rad/s).',
          min_value=0.01, max_value=1000.0),
    Param('frame_id', 'lct_body', 'Frame id of /gyro/rate and /gyro/bias (body frame).',
          read_only=True),
    Param('state_file', '', 'File (JSON) the online bias estimate is saved to whenever it '
          'changes and restored from at start-up, so a restarted calibrator goes on with the '
          'bias it had learned; empty = none.', read_only=True),
] + input_params({'raw_frame_id': ('gyro', '/gyro/rate_raw (the gyro sensor frame)'),
                  'adcs_frame_id': ('hexapod', '/adcs/attitude (the ADCS reference frame)')})
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def _calibration(values: dict) -> StaticCalibration:
    try:
        return StaticCalibration(np.reshape(values['static_c'], (3, 3)),
                                 np.asarray(values['static_b_rad_s'], float))
    except LctFfError as exc:
        raise LctFfError(f'parameters static_c / static_b_rad_s: {exc}') from None


def _bias_config(values: dict) -> OnlineBiasConfig:
    try:
        return OnlineBiasConfig(mode=values['mode'], window_updates=values['window_updates'],
                                rate_change_threshold_rad_s=values[
                                    'rate_change_threshold_rad_s'],
                                max_gap_s=values['max_gap_s'],
                                max_interval_s=values['max_interval_s'])
    except LctFfError as exc:
        raise LctFfError(f'parameters mode / window_updates / rate_change_threshold_rad_s / '
                         f'max_gap_s / max_interval_s: {exc}') from None


def _validate(values: dict) -> None:
    _calibration(values)
    _bias_config(values)
    frame_param_check('frame_id', values['frame_id'])


class GyroCalibratorNode(LctNode):
    """Thin node over :mod:`lct_ff.core.calibration` and :mod:`lct_ff.core.online_bias`."""

    NODE_NAME = 'gyro_calibrator'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, _validate, on_change=self._on_change)
        self.calibration = _calibration(self.params.values)
        self.diag = Diagnostics(self, self._status)
        self.state = BiasState(self.params['state_file'], self._state_key())
        restored, note = self.state.load()
        if note:
            self.get_logger().warning(note)
        self.restored = restored is not None
        self._new_arc(bias_rad_s=restored)
        if restored is not None:
            self.get_logger().info(f'bias {restored.tolist()} rad/s restored from '
                                   f'{self.params["state_file"]}')
        self.raw_gate, self.adcs_gate = make_gates(self, 2)
        self.saturated = 0
        self.last_saturated_ns: int | None = None
        self.raw_frame = frame_of(self.params['raw_frame_id'])
        self.adcs_frame = frame_of(self.params['adcs_frame_id'])
        self.pub_rate = self.create_publisher(Vector3Stamped, Topics.GYRO_RATE,
                                              HISTORY_STREAM_QOS)
        self.pub_bias = self.create_publisher(Vector3Stamped, Topics.GYRO_BIAS, ADCS_QOS)
        self.w_rate = convert.Vector3StampedWriter(self.params['frame_id'])
        # serialized (convert's CDR fast path): no message objects at the stream rate, nor
        # on the 1 Hz ADCS input, whose deep queue must drain a flood of bad messages fast
        self.create_subscription(Vector3Stamped, Topics.GYRO_RAW, self.on_raw, ESTIMATOR_QOS,
                                 raw=True)
        self.create_subscription(QuaternionStamped, Topics.ADCS, self.on_adcs, ADCS_SUB_QOS,
                                 raw=True)

    def _state_key(self) -> dict:
        """What a saved bias belongs to: the mode and the static calibration it corrects."""
        return {'mode': self.params['mode'], 'static_c': list(self.params['static_c']),
                'static_b_rad_s': list(self.params['static_b_rad_s'])}

    def _new_arc(self, t_ns: int | None = None, bias_rad_s=None,
                 keep_window: bool = False) -> None:
        """A fresh estimator on a fresh time base, starting from ``bias_rad_s`` (default:
        the current estimate): at start-up, and when a stamp gate re-synchronised (the
        windows were built on a time line the inputs no longer follow). ``keep_window``
        (a clock step of an input, :meth:`_on_clock_step`): the same estimator on the new
        time line, its window of accepted samples kept
        (:meth:`~lct_ff.core.online_bias.OnlineBiasEstimator.new_time_base`)."""
        if keep_window and hasattr(self, 'estimator'):
            self.estimator.new_time_base()
        else:
            config = _bias_config(self.params.values)
            if bias_rad_s is None and hasattr(self, 'estimator'):
                bias_rad_s = self.estimator.bias_rad_s
            if bias_rad_s is not None:
                config = dataclasses.replace(config, initial_bias_rad_s=np.asarray(bias_rad_s))
            self.estimator = OnlineBiasEstimator(config)
        self.time = TimeBase()
        #: ADCS stamps whose /gyro/bias waits for the raw stream to reach them
        self.bias_due: deque[int] = deque()
        self.last_raw_ns: int | None = None
        if t_ns is not None:
            for gate in (self.raw_gate, self.adcs_gate):
                if gate.last_ns is not None and gate.last_ns > t_ns:
                    gate.reset()

    def _on_clock_step(self, t_ns: int) -> None:
        """A clock step of an input: the windows go on on the new time line with the samples
        accepted before it (the bias does not change with a clock); restarted from one
        sample, the bias would carry one interval's noise for the next ``window_updates``
        updates, and every arc the propagator runs on it with it."""
        self._new_arc(t_ns, keep_window=True)

    def _on_change(self, changed: dict) -> None:
        if {'static_c', 'static_b_rad_s'} & changed.keys():
            self.calibration = _calibration(self.params.values)
            # the learned bias and the half-filled averaging windows belong to the old
            # calibration: the saved bias now carries the new key, and the estimate restarts
            # from a bias saved for this calibration, else from the configured initial one
            self.state.key = self._state_key()
            restored, _ = self.state.load()
            self.restored = restored is not None
            self._new_arc(bias_rad_s=restored if restored is not None
                          else _bias_config(self.params.values).initial_bias_rad_s)
            self.get_logger().info('static calibration replaced at run time: online bias '
                                   + ('restored for it' if self.restored else 'restarted'))

    def on_raw(self, msg: bytes) -> None:
        got = accept_input(self.diag, self.raw_gate, msg, convert.rate_from_msg,
                           'raw gyro rate', 'gyro', Topics.GYRO_RAW,
                           max_abs=self.params['max_rate_rad_s'], frame=self.raw_frame,
                           on_resync=self._new_arc, saturation=True,
                           on_step=self._on_clock_step)
        if got is None:
            return
        t_ns, omega_raw = got
        if convert.is_saturated(omega_raw):
            # flagged by the driver (at full scale): passed on flagged, kept out of the bias
            # windows (the interval it falls in is then not covered: rejected)
            self.saturated += 1
            self.last_saturated_ns = self.last_raw_ns = t_ns
            self.pub_rate.publish(self.w_rate.fill(t_ns, SATURATED))
            hand_off()
            self.diag.count(Topics.GYRO_RATE, t_ns)
            if self.bias_due:
                self._publish_due_bias()
            return
        omega_cal = self.calibration.apply(omega_raw)
        # corrected with the bias known before this sample: an update it completes (one that
        # arrived first and waited for it) corrects the next samples, as when the sample
        # arrives first (OnlineBiasTrack.bias_at)
        omega_body = self.estimator.correct(omega_cal)
        new_bias = self.estimator.add_gyro(self.time.s(t_ns), omega_cal)
        self.last_raw_ns = t_ns
        self.pub_rate.publish(self.w_rate.fill(t_ns, omega_body))
        hand_off()                   # the next node first (ros.timing.hand_off)
        self.diag.count(Topics.GYRO_RATE, t_ns)
        if new_bias is not None:
            self._save(t_ns)
        if self.bias_due:
            self._publish_due_bias()

    def on_adcs(self, msg: bytes | QuaternionStamped) -> None:
        got = accept_input(self.diag, self.adcs_gate, msg, convert.quaternion_from_msg,
                           'ADCS attitude', 'adcs', Topics.ADCS, frame=self.adcs_frame,
                           on_resync=self._new_arc, on_step=self._on_clock_step)
        if got is None:
            return
        t_ns, q = got
        if self.estimator.on_adcs(self.time.s(t_ns), q) is not None:
            self._save(t_ns)
        self.bias_due.append(t_ns)
        self._publish_due_bias()

    def _publish_due_bias(self) -> None:
        """Publish ``/gyro/bias`` for every waiting update the raw stream has reached (module
        docstring); without raw samples, at most ``max_pending_updates`` wait (the estimator
        gives up on older intervals too) and the oldest goes out with the current estimate."""
        limit = self.estimator.config.max_pending_updates
        last = self.last_raw_ns
        while self.bias_due and ((last is not None and self.bias_due[0] <= last)
                                 or len(self.bias_due) > limit):
            t_ns = self.bias_due.popleft()
            self.pub_bias.publish(convert.vector3_stamped(t_ns, self.estimator.bias_rad_s,
                                                          self.params['frame_id']))
            self.diag.count(Topics.GYRO_BIAS, t_ns)

    def _save(self, t_ns: int) -> None:
        error = self.state.save(self.estimator.bias_rad_s, t_ns)
        if error:
            self.diag.fault(error, 'state_file')

    def _status(self):
        b = np.asarray(self.estimator.bias_rad_s, float)
        values = {'mode': self.params['mode'],
                  'bias_rad_s/x': float(b[0]), 'bias_rad_s/y': float(b[1]),
                  'bias_rad_s/z': float(b[2]),
                  'windows_accepted': self.estimator.accepted,
                  'windows_rejected': self.estimator.rejected,
                  'last_window': self.estimator.last_reason or 'none',
                  'bias_restored': self.restored, 'state_saves': self.state.saves,
                  'gyro_saturated_samples': self.saturated}
        if self.last_saturated_ns is not None and self.last_raw_ns is not None and \
                self.last_raw_ns - self.last_saturated_ns < 5e9:
            return WARN, (f'gyro at full scale: {self.saturated} samples flagged by the driver '
                          '(passed on flagged, kept out of the bias windows)'), values
        return OK, f'calibrating ({self.params["mode"]})', values


main = main_for(GyroCalibratorNode)

if __name__ == '__main__':
    sys.exit(main())
