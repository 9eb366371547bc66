"""``attitude_propagator``: the ADCS attitude propagated with the calibrated gyro (Eq 4-7).

Subscribes ``/adcs/attitude`` (QuaternionStamped, ~1 Hz) and ``/gyro/rate`` (Vector3Stamped,
body frame, rad/s); publishes ``/lct/attitude`` (QuaternionStamped) once per gyro sample,
stamped with that sample's time.

- ``method: quaternion`` — :class:`lct_ff.core.propagation.QuaternionPropagator` (Eq 6-7):
  reset to each ADCS attitude, forward-propagated with the measured rates.
- ``method: linear`` — :class:`lct_ff.core.propagation.LinearExtrapolator` (Eq 4-5): the gyro
  only clocks the output.
- ``method: mekf`` — :class:`lct_ff.core.mekf.Mekf` (beyond the paper): attitude and gyro-bias
  states fused with every ADCS attitude, applied at ``stamp − mekf_adcs_latency_s`` and
  re-propagated; also publishes ``/lct/attitude_covariance``
  (``geometry_msgs/PoseWithCovarianceStamped``: the same attitude, its error covariance about
  the reference axes in the rotation block, rad²; position unused, zero) every
  ``covariance_every_n`` samples. Feed it statically calibrated rates (calibrator
  ``mode: static``): the MEKF estimates the bias itself. A covariance that stops being
  positive definite is an ERROR on ``/diagnostics``.
- ``method: mekf_rate`` — the same filter with angular-rate states (``MekfConfig.rate_states``):
  the rate follows a random walk driven by an angular acceleration of PSD
  ``mekf_angular_accel_psd_rad2_s3`` and every gyro sample is a measurement of rate plus bias;
  same topics and diagnostics as ``mekf``.
- ``method: mekf_harmonic`` — the rate states as two oscillators per axis whose frequencies the
  filter identifies once a second from its last ``mekf_harmonic_window_s`` of gyro samples
  inside ``mekf_harmonic_band_hz`` (``MekfConfig.rate_model = 'harmonic'``): for motions made
  of sinusoids in a known band (the Table 4 case 2 bursts); same topics and diagnostics.

Arrival order does not change the estimate: the propagator keeps the last
``replay_window_s`` of gyro samples and, on an ADCS update stamped ``t_k``, resets at ``t_k``
and re-propagates the samples stamped after it (an ADCS message delayed by latency, or overtaken
by a gyro sample, still resets at its own sample time). Samples stamped before the last reset
that arrive after it are not published (they belong to an older propagation arc; counted;
quaternion and linear only: the MEKF orders samples and updates by their stamps itself).
Nor are the estimates of an arc the node joined in its middle (its first gyro sample stamped
after the update: started or restarted inside the arc, so the samples since the update were
never received; ``skipped_partial_arc``): the first estimate after a start is on the first
complete arc.
An update that arrives *before* the gyro samples preceding its stamp waits until the gyro
stream reaches its stamp, so every sample is propagated on the arc its stamp belongs to and the
output equals the offline batch propagation whatever the arrival order.

Restart: a propagator started into a running graph (after a crash, ``SIGKILL``) does not wait
for the next ADCS update. It runs on live data at once (publishing nothing on the arc it joined
in its middle, see above) and, for its first moments (at most
:data:`~lct_ff.nodes._propagator_bootstrap.BOOTSTRAP_WAIT_S`), also
subscribes the publishers' histories (transient local: the latest ``/adcs/attitude`` updates
and the last :data:`lct_ff.ros.qos.STREAM_DEPTH` ``/gyro/rate`` samples, see
:mod:`lct_ff.ros.qos`). Once the ADCS history has been quiet for
:data:`~lct_ff.nodes._propagator_bootstrap.HISTORY_SETTLE_S`
(its messages reach the node one per callback, other callbacks between them: the newest update
of the burst must be in) and the history holds an update, a gyro sample before it (the rate
of the first step) and every sample from it to the first live one, the node rebuilds its state:
a fresh estimator fed the update and the samples since, history then live, through the same
path as live data (counted once). Its next estimate is then the one an uninterrupted
propagator (and the offline batch propagation) has; estimates of samples already received are
not published (no stale burst). Without a usable history (no transient-local publisher, as
with a bag recorded before, or too short a history) it starts as before, at the next update.
``/diagnostics``: ``restart/*``; the log says which.

Degraded states (reported on ``/diagnostics`` and propagated through): ADCS older than
``adcs_max_age_s`` at the latest gyro stamp (keeps propagating on the gyro), a gyro gap longer
than ``gyro_max_gap_s`` (propagated across with the last rate held); one longer than
``gyro_max_bridge_s`` ends the arc: nothing is published until the next ADCS update after it
(``gyro_gap_restarts``), rather than one held rate integrated across the missing samples.

Why this file is longer than 250 lines: it holds no mathematics (the estimators are in
:mod:`lct_ff.core`, the restart bootstrap in :mod:`lct_ff.nodes._propagator_bootstrap`), but
one node serves six methods, and three things cannot be cut without splitting the contract a
reader must see at once: this docstring (the arrival-order, restart and degraded-state rules
the tests hold the node to, ~70 lines), the parameter declarations (each with its descriptor,
range and the method it applies to, ~70 lines) and the per-method ``/diagnostics`` values
(~60 lines). The node's own wiring (callbacks, arcs, publishing) is ~230 lines.
"""
from __future__ import annotations

from collections import deque
import math
import sys

from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped, Vector3Stamped
import numpy as np

from lct_ff.core.auto import AutoEstimator
from lct_ff.core.mekf import Mekf, covariance_in_reference_axes
from lct_ff.core.mekf_config import MekfConfig, config_from_parameters
from lct_ff.core.propagation import LinearExtrapolator, QuaternionPropagator
from lct_ff.core.tuning import (
    DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3,
    DEFAULT_RATE_SIGMA_RAD_S,
    IDENTIFICATION_WINDOW_S,
    SEARCH_BAND_HZ,
)
from lct_ff.errors import LctFfError
from lct_ff.nodes._propagator_bootstrap import _Bootstrap
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import ERROR, OK, WARN, Diagnostics
from lct_ff.ros.gates import accept_input, frame_of, input_params, make_gates
from lct_ff.ros.node import LctNode, frame_param_check
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import (
    ADCS_SUB_QOS,
    ESTIMATOR_QOS,
    STREAM_QOS,
)
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.timing import TimeBase, hand_off
from lct_ff.ros.topics import Topics

DEG = math.pi / 180.0

PARAMS = [
    Param('method', 'quaternion', 'Propagation method: quaternion (Eq 6-7, gyro), linear '
          '(Eq 4-5, ADCS extrapolation), mekf (multiplicative EKF with gyro-bias states and '
          'a covariance; beyond the paper), mekf_rate (the MEKF with angular-rate states and '
          'the gyro as a measurement), mekf_harmonic (rate states as oscillators on the lines '
          'identified in the gyro stream, the rate-state model without one) or auto (linear, '
          'quaternion and mekf_harmonic side by side, the output from whichever predicted the '
          'last ADCS attitudes best; the choice on /diagnostics).',
          choices=('quaternion', 'linear', 'mekf', 'mekf_rate', 'mekf_harmonic', 'auto'),
          read_only=True),
    Param('adcs_max_age_s', 1.5, 'ADCS attitude older than this (s, at the latest gyro stamp) '
          'is stale: the node keeps propagating on the gyro and reports DEGRADED.',
          min_value=0.01, max_value=3600.0),
    Param('gyro_max_gap_s', 0.05, 'A gap between consecutive gyro stamps longer than this '
          '(s) is counted and reported.', min_value=1e-4, max_value=60.0),
    Param('gyro_max_bridge_s', 0.2, 'The longest gyro gap (s) propagated across with the last '
          'rate held (its error grows as half the angular acceleration times the gap '
          'squared); a longer one ends the arc (not for method linear): nothing is published '
          'until the next ADCS update after it (the commander holds the last good command).',
          min_value=1e-4, max_value=60.0),
    Param('max_rate_rad_s', 40.0, 'A gyro rate with a component beyond this (rad/s) is '
          'rejected as implausible (the IAM-20380 full scale is at most 34.9 rad/s).',
          min_value=0.01, max_value=1000.0),
    Param('replay_window_s', 2.0, 'Gyro history kept (s) to re-propagate from a late ADCS '
          'update.', min_value=0.0, max_value=30.0, read_only=True),
    Param('mekf_arw_rad_per_sqrt_s', 0.02 * DEG, 'MEKF: gyro angle random walk (rad/sqrt(s)), '
          'e.g. from lct-ff allan.', min_value=1e-9, max_value=1.0, read_only=True),
    Param('mekf_bias_rw_rad_per_s_sqrt_s', 1e-3 * DEG, 'MEKF: rate random walk of the bias '
          'states (rad/s/sqrt(s)): bias instability and drift.', min_value=0.0,
          max_value=1.0, read_only=True),
    Param('mekf_adcs_noise_rad', 0.0005 * DEG, 'MEKF: 1-sigma ADCS attitude noise per axis '
          '(rad).', min_value=1e-12, max_value=1.0, read_only=True),
    Param('mekf_adcs_latency_s', 0.0, 'MEKF: age of an ADCS attitude at its stamp (s); the '
          'update is applied that far back and re-propagated. Must be below replay_window_s.',
          min_value=0.0, max_value=10.0, read_only=True),
    Param('mekf_adcs_latency_jitter_s', 0.0, 'MEKF: 1-sigma of the unknown part of that age '
          '(s).', min_value=0.0, max_value=1.0, read_only=True),
    Param('mekf_initial_bias_sigma_rad_s', 0.5 * DEG, 'MEKF: 1-sigma of the initial bias '
          '(rad/s).', min_value=1e-12, max_value=10.0, read_only=True),
    Param('mekf_estimate_scale', False, 'MEKF: add scale-factor states (not with '
          'mekf_rate).', read_only=True),
    Param('mekf_angular_accel_psd_rad2_s3', DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3,
          'mekf_rate/mekf_harmonic: PSD of the angular acceleration driving the rate states '
          '(rad^2/s^3) until the gyro window identifies it (mekf_identify_online), or for '
          'good; lct-ff calibrate estimator BAG finds it in a recording (default: a '
          'conservative 3e-6: the rate may change by 0.1 deg/s within a second).',
          min_value=1e-15, max_value=100.0, read_only=True),
    Param('mekf_attitude_jitter_rad', 0.0, 'mekf_rate/mekf_harmonic: 1-sigma per axis (rad) '
          'of attitude motion the rate model does not follow (above the ADCS rate, below the '
          'gyro noise), added to the ADCS noise and to the published covariance; lct-ff '
          'calibrate estimator BAG finds it from the ADCS attitudes when the gyro shows no '
          'motion, and so does mekf_identify_online from the window\'s ADCS fixes (this '
          'value is used whenever they do not set it; default 0).', min_value=0.0,
          max_value=1.0, read_only=True),
    Param('mekf_identify_online', True, 'mekf_rate/mekf_harmonic: identify q_alpha and the '
          'oscillator spread from the sliding gyro window at every ADCS update; when the '
          'gyro shows no motion above its noise, q_alpha and the attitude jitter from the '
          'ADCS fixes of that window (false: keep the parameters, e.g. from lct-ff '
          'calibrate estimator).', read_only=True),
    Param('mekf_harmonic_band_hz', list(SEARCH_BAND_HZ), 'mekf_harmonic: [low, high] band '
          '(Hz) searched for significant lines in the gyro window (motion-neutral default: '
          'from what the window resolves up to the 1 Hz ADCS rate).',
          length=2, read_only=True),
    Param('mekf_harmonic_window_s', IDENTIFICATION_WINDOW_S, 'mekf_harmonic: sliding gyro '
          'window (s) searched for lines; until it is full the filter runs the rate-state '
          'model and says so on /diagnostics.',
          min_value=4.0, max_value=3600.0, read_only=True),
    Param('mekf_harmonic_coherence_s', 2.5, 'mekf_harmonic: time (s) over which an '
          'oscillator forgets its amplitude.', min_value=0.01, max_value=1e5, read_only=True),
    Param('mekf_harmonic_rate_sigma_rad_s', DEFAULT_RATE_SIGMA_RAD_S, 'mekf_harmonic: RMS '
          'rate per axis (rad/s) the oscillators start with (identified online with '
          'mekf_identify_online).', min_value=1e-9, max_value=100.0, read_only=True),
    Param('covariance_every_n', 10, 'MEKF: publish /lct/attitude_covariance every n-th gyro '
          'sample (0: never; default 10: 20 Hz at 200 Hz, 100 Hz at 1 kHz, where a message '
          'per sample would double what the node publishes).', min_value=0, max_value=100000),
    Param('frame_id', 'lct_body', 'Frame id written on /lct/attitude (the LCT body frame; '
          'the attitude is of this frame relative to the ADCS reference frame).',
          read_only=True),
] + input_params({'adcs_frame_id': ('hexapod', '/adcs/attitude (the ADCS reference frame)'),
                  'gyro_frame_id': ('lct_body', '/gyro/rate (the LCT body frame)')})
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def _validate(values: dict) -> None:
    frame_param_check('frame_id', values['frame_id'])
    if values['gyro_max_bridge_s'] < values['gyro_max_gap_s']:
        raise LctFfError(f"gyro_max_bridge_s ({values['gyro_max_bridge_s']:g} s) must be >= "
                         f"gyro_max_gap_s ({values['gyro_max_gap_s']:g} s): a gap that ends "
                         'the arc is a counted gap')
    if values['method'] in MEKF_METHODS:
        _mekf_config(values)            # LctFfError names the bad combination


#: the methods run by :class:`lct_ff.core.mekf.Mekf` (auto: :class:`AutoEstimator`, which
#: orders its inputs the same way)
MEKF_METHODS = ('mekf', 'mekf_rate', 'mekf_harmonic', 'auto')


def _mekf_config(values: dict) -> MekfConfig:
    if values.get('method') == 'auto':
        values = {**values, 'method': 'mekf_harmonic'}
    return config_from_parameters(values)


class AttitudePropagatorNode(LctNode):
    """Thin node over :mod:`lct_ff.core.propagation`."""

    NODE_NAME = 'attitude_propagator'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, _validate)
        self.method = self.params['method']
        self.diag = Diagnostics(self, self._status)
        self.adcs_gate, self.gyro_gate = make_gates(self, 2)
        self.adcs_frame = frame_of(self.params['adcs_frame_id'])
        self.gyro_frame = frame_of(self.params['gyro_frame_id'])
        self._new_arc()
        self.resets = self.gyro_gaps = self.skipped_old = self.skipped_partial = 0
        self.saturated = self.skipped_saturated = 0
        self.bias_carried = self.gap_restarts = 0
        self.saturated_last_ns: int | None = None
        self.max_gap_s = 0.0
        self.pub = self.create_publisher(QuaternionStamped, Topics.LCT_ATTITUDE, STREAM_QOS)
        self.writer = convert.QuaternionStampedWriter(self.params['frame_id'])
        self.cov_pub = self.cov_writer = None
        self.cov_count = 0
        if self.method in MEKF_METHODS:
            # frame of the pose: the reference frame the attitude is relative to
            self.cov_pub = self.create_publisher(PoseWithCovarianceStamped,
                                                 Topics.LCT_ATTITUDE_COVARIANCE, STREAM_QOS)
            self.cov_writer = convert.PoseWithCovarianceStampedWriter(self.params['frame_id'])
        self.boot = _Bootstrap(self)
        # serialized too (the 1 Hz ADCS input): its deep queue must drain a flood of bad
        # messages fast, and building message objects costs several times the CDR fast path
        self.adcs_sub = self.create_subscription(QuaternionStamped, Topics.ADCS,
                                                 self.on_adcs_live, ADCS_SUB_QOS, raw=True)
        # serialized (convert's CDR fast path): no message objects at the stream rate
        self.gyro_sub = self.create_subscription(Vector3Stamped, Topics.GYRO_RATE,
                                                 self.on_gyro_live, ESTIMATOR_QOS, raw=True)

    # ---------------------------------------------------------------------------------------
    def on_adcs_live(self, msg: bytes) -> None:
        if self.boot.active:
            self.boot.on_live_adcs(msg)
        self.on_adcs(msg)

    def on_gyro_live(self, msg: bytes) -> None:
        if self.boot.active:
            self.boot.on_live_gyro(msg)
        self.on_gyro(msg)

    def _on_clock_step(self, t_ns: int) -> None:
        """A clock step of an input: a new arc on the new time base, the MEKF's bias kept
        (:meth:`_new_arc_keeping_bias`)."""
        self._new_arc_keeping_bias(t_ns)

    def _new_arc_keeping_bias(self, t_ns: int | None = None) -> None:
        """:meth:`_new_arc`, but the MEKF's bias (and its covariance, grown by the bias random
        walk until the new first update) kept: a clock step or a gap in the gyro breaks the
        attitude's arc, not the gyro's bias (:meth:`lct_ff.core.mekf.Mekf.seed_bias`)."""
        old = getattr(self.estimator, 'bias_state', None)
        carried = old() if old is not None else None
        origin = self.time.origin_ns
        self._new_arc(t_ns)
        if carried is not None and origin is not None:
            b, P_bb, t_s = carried
            self.estimator.seed_bias(b, P_bb, self.time.s(origin + int(round(t_s * 1e9))))
            self.bias_carried += 1

    def _gap(self, t_ns: int, gap_s: float) -> None:
        """A gap in the gyro longer than ``gyro_max_bridge_s`` (an upstream gate refused the
        samples of a clock step being confirmed, a stalled source): propagating across it
        would integrate one held rate over the samples never received, so the arc ends
        here. A new one starts at the next ADCS update stamped at or after this sample
        (updates in the gap are dropped: they would be propagated across the rest of it);
        nothing is published meanwhile (the commander holds the last good command)."""
        self.get_logger().warning(
            f'gyro gap of {gap_s:.3f} s (more than gyro_max_bridge_s '
            f'{self.params["gyro_max_bridge_s"]:g} s): estimate invalid, nothing published until '
            'the next ADCS update after it', throttle_duration_sec=5.0)
        pending = [p for p in self.pending if p[0] >= t_ns]
        self._new_arc_keeping_bias()
        self.pending.extend(pending)
        self.gap_restarts += 1

    def _new_arc(self, t_ns: int | None = None) -> None:
        """Start from nothing: at start-up, and when a stamp gate re-synchronised or confirmed
        a clock step of an input (the state was built on a time line the inputs no longer
        follow, or on samples stamped on the stepped clock before the step was confirmed): the
        estimator re-initialises from the next ADCS update on the new time line, and nothing
        is published until it has a complete arc (the commander sends nothing meanwhile: the
        mirror holds its last command)."""
        if self.method == 'quaternion':
            self.estimator = QuaternionPropagator(history_s=self.params['replay_window_s'],
                                                  gap_s=self.params['gyro_max_gap_s'])
        elif self.method == 'auto':
            self.estimator = AutoEstimator(
                _mekf_config({p.name: self.params[p.name] for p in PARAMS}),
                history_s=self.params['replay_window_s'], gap_s=self.params['gyro_max_gap_s'])
        elif self.method in MEKF_METHODS:
            self.estimator = Mekf(_mekf_config({p.name: self.params[p.name] for p in PARAMS}))
        else:
            self.estimator = LinearExtrapolator()
        self.time = TimeBase()
        self.reset_ns: int | None = None
        self.last_pub_ns: int | None = None
        self.pending: deque[tuple[int, object]] = deque()
        self.last_gyro_ns: int | None = None
        # stamps of the gyro samples taken before the first update (no estimate yet)
        self.unpublished: deque[int] = deque()
        if t_ns is not None:
            for gate in (self.adcs_gate, self.gyro_gate):
                if gate.last_ns is not None and gate.last_ns > t_ns:
                    gate.reset()        # the other input's stamps are on the old line too

    # ---------------------------------------------------------------------------------------
    def on_adcs(self, msg: bytes | QuaternionStamped) -> None:
        got = accept_input(self.diag, self.adcs_gate, msg, convert.quaternion_from_msg,
                           'ADCS attitude', 'adcs', Topics.ADCS, frame=self.adcs_frame,
                           on_resync=self._new_arc, on_step=self._on_clock_step)
        if got is None:
            return
        t_ns, q = got
        if self.saturated_last_ns is not None and t_ns <= self.saturated_last_ns:
            # an update from before the end of a saturation: the samples after it are unknown
            self.skipped_saturated += 1
            return
        if (self.method not in MEKF_METHODS and self.last_gyro_ns is not None
                and t_ns < self.last_gyro_ns - self.params['replay_window_s'] * 1e9):
            # older than the gyro history: a reset there would integrate the missing samples
            # with one held rate (a source whose clock stepped back before the step is
            # confirmed, a message stuck for seconds); the estimate goes on on the gyro
            self.diag.reject('adcs_older_than_history', t_ns)
            return
        if self.method in MEKF_METHODS:
            # the MEKF orders updates and samples by their stamps itself (an update valid after
            # the newest sample waits inside it)
            if self.estimator.update(self.time.s(t_ns), q):
                self.reset_ns = t_ns
                self.resets += 1
                if self.last_pub_ns is None and self.estimator.ready:
                    self._publish_first_arc(t_ns)
            return
        if self.last_gyro_ns is None or self.last_gyro_ns < t_ns:
            # gyro samples older than the update may still be on their way (the gyro stream
            # is ordered): apply it when the gyro reaches its stamp, so every sample is
            # propagated on the arc its stamp belongs to, whatever the arrival order
            self.pending.append((t_ns, q))
            return
        self._reset(t_ns, q)
        if self.last_pub_ns is None:
            self._publish_first_arc(t_ns)

    def _publish_first_arc(self, t_k_ns: int) -> None:
        """The first update arrived after gyro samples of its own time or later: publish the
        estimate of each of them, in stamp order (the replayed states, the MEKF's re-propagated
        history, or the extrapolation). It used to publish the newest one only, so the others
        were never published (a sample lost on the chain whenever the first update reached the
        node a sample or more late)."""
        if self.method in MEKF_METHODS:
            # every sample from the update's validity instant (stamp − latency) on has a state
            stamps = list(self.unpublished)
            self.unpublished.clear()
            est = self.estimator.attitudes_at([self.time.s(t) for t in stamps])
            for t, q in zip(stamps, est):
                if q is not None:
                    self._publish(t, q)
            return
        stamps = [t for t in self.unpublished if t >= t_k_ns]
        self.unpublished.clear()
        if self.method == 'quaternion':
            if not self.estimator.arc_complete:
                return
            # both are the newest samples of the same stream, so they pair from the end
            est = self.estimator.replayed
            n = min(len(stamps), len(est))
            for t, q in zip(stamps[len(stamps) - n:], est[len(est) - n:]):
                self._publish(t, q)
        else:
            for t in stamps:
                self._publish(t, self.estimator.estimate(self.time.s(t)))

    def _reset(self, t_ns: int, q) -> None:
        # the quaternion propagator re-propagates samples already received with later stamps
        # (an update that arrives late, e.g. with ADCS latency)
        self.estimator.reset(self.time.s(t_ns), q)
        self.reset_ns = t_ns
        self.resets += 1

    def on_gyro(self, msg: bytes) -> None:
        got = accept_input(self.diag, self.gyro_gate, msg, convert.rate_from_msg,
                           'gyro rate', 'gyro', Topics.GYRO_RATE,
                           max_abs=self.params['max_rate_rad_s'], frame=self.gyro_frame,
                           on_resync=self._new_arc, saturation=True,
                           on_step=self._on_clock_step)
        if got is None:
            return
        t_ns, omega = got
        if convert.is_saturated(omega):
            # the driver flagged it (at full scale): the motion since the last update is
            # unknown, so is the estimate; start again from the next update after it, publish
            # nothing meanwhile (the commander sends nothing: the mirror holds its command)
            if self.saturated_last_ns is None or (self.reset_ns is not None
                                                  and self.reset_ns > self.saturated_last_ns):
                self.get_logger().warning(
                    f'gyro saturated at {t_ns} ns (flagged by the driver): estimate invalid, '
                    'nothing published until the next ADCS update after the saturation')
            self.saturated += 1
            self.saturated_last_ns = t_ns
            self._new_arc()
            return
        if self.last_gyro_ns is not None:
            gap_s = (t_ns - self.last_gyro_ns) * 1e-9
            self.max_gap_s = max(self.max_gap_s, gap_s)
            if gap_s > self.params['gyro_max_gap_s']:
                self.gyro_gaps += 1
            if (gap_s > self.params['gyro_max_bridge_s'] and self.method != 'linear'
                    and self.reset_ns is not None):
                self._gap(t_ns, gap_s)
        self.last_gyro_ns = t_ns
        while self.pending and self.pending[0][0] <= t_ns:
            self._reset(*self.pending.popleft())
        if (self.method not in MEKF_METHODS and self.reset_ns is not None
                and t_ns < self.reset_ns):
            self.skipped_old += 1           # cannot happen with an ordered gyro stream
            return
        # (the MEKF takes an update valid after its newest sample as pending and the samples
        # before it in stamp order: an ADCS message that overtook the gyro stream, e.g. while
        # the driver catches up after a stall, must not make the node drop those samples)
        t_s = self.time.s(t_ns)
        if self.method in ('quaternion',) + MEKF_METHODS:
            # before the first ADCS update this only holds the rate (returns None)
            q = self.estimator.propagate(t_s, omega)
            if q is not None and self.method == 'quaternion' and not self.estimator.arc_complete:
                # started inside this arc: its first step spans gyro samples never received,
                # so it is not the propagation of these stamps; the next update starts a
                # complete one (a restart, or a new arc after a stamp-gate resync)
                self.skipped_partial += 1
                return
        else:
            q = self.estimator.estimate(t_s) if self.reset_ns is not None else None
        if q is not None:
            self._publish(t_ns, q)
        else:
            self.unpublished.append(t_ns)
            oldest = t_ns - self.params['replay_window_s'] * 1e9
            while self.unpublished and self.unpublished[0] < oldest:
                self.unpublished.popleft()

    def _publish(self, t_ns: int, q) -> None:
        if t_ns < self.boot.publish_from_ns:
            return          # a history sample of the restart: estimated, not published
        self.pub.publish(self.writer.fill(t_ns, q))
        hand_off()                   # the next node first (ros.timing.hand_off)
        self.diag.count(Topics.LCT_ATTITUDE, t_ns)
        self.last_pub_ns = t_ns
        if self.cov_pub is not None:
            every = self.params['covariance_every_n']
            self.cov_count += 1
            if every and self.cov_count >= every:
                self.cov_count = 0
                cov = covariance_in_reference_axes(q, self.estimator.attitude_covariance_rad2)
                self.cov_pub.publish(self.cov_writer.fill(t_ns, q, cov))
                self.diag.count(Topics.LCT_ATTITUDE_COVARIANCE, t_ns)

    # ---------------------------------------------------------------------------------------
    def adcs_age_s(self) -> float | None:
        if self.reset_ns is None or self.last_gyro_ns is None:
            return None
        return (self.last_gyro_ns - self.reset_ns) * 1e-9

    def _status(self):
        age = self.adcs_age_s()
        values = {'method': self.method, 'resets': self.resets,
                  'pending_updates': len(self.pending),
                  'replayed': getattr(self.estimator, 'replayed_samples', 0),
                  'gyro_gaps': self.gyro_gaps, 'gyro_gap_max_s': self.max_gap_s,
                  'gyro_gap_restarts': self.gap_restarts,
                  'skipped_before_reset': self.skipped_old,
                  'skipped_partial_arc': self.skipped_partial,
                  'age_s/adcs': 'none' if age is None else age}
        values.update(self.boot.status())
        note = ''
        if self.method == 'auto':
            values.update({'auto/choice': self.estimator.choice,
                           'auto/switches': self.estimator.switches})
            note = f'; auto: {self.estimator.choice}'
        if self.method in MEKF_METHODS:
            e = self.estimator.mekf if self.method == 'auto' else self.estimator
            if e.config.rate_states:
                values['mekf/identification'] = e.identification
                values['mekf/angular_accel_psd_rad2_s3'] = e.angular_accel_psd_rad2_s3
                values['mekf/attitude_jitter_rad'] = e.attitude_jitter_rad
                values['mekf/recoveries'] = e.recoveries
                values['mekf/bias_reopenings'] = e.bias_reopenings
                if e.config.harmonic:
                    values['mekf/fallbacks'] = e.fallbacks
                    values['mekf/modes'] = ' '.join('/'.join(m) for m in e.modes)
                if self.method != 'mekf_rate' or e.config.identify_online:
                    note += f'; {e.identification}'
            values.update({'mekf/updates': e.updates, 'mekf/rejected_updates': e.rejected_updates,
                           'mekf/stale_updates': e.stale_updates,
                           'mekf/not_positive_definite': e.not_positive_definite,
                           'mekf/bias_carried': self.bias_carried,
                           'mekf/last_nis': 'none' if e.last_nis is None else e.last_nis})
            cov = e.attitude_covariance_rad2
            if cov is not None:
                values['mekf/attitude_sigma_deg'] = float(np.degrees(np.sqrt(np.trace(cov))))
                b = e.bias_rad_s
                values['mekf/bias_deg_s'] = ' '.join(f'{v:.5f}' for v in np.degrees(b))
            if not e.covariance_ok:
                return (ERROR, 'MEKF covariance stopped being positive definite '
                        f'({e.not_positive_definite} times); repaired, estimate suspect',
                        values)
        values['gyro_saturated_samples'] = self.saturated
        values['adcs_skipped_saturated'] = self.skipped_saturated
        sat = self.saturated_last_ns
        if sat is not None and (self.reset_ns is None or self.reset_ns <= sat):
            values['degraded'] = True
            return WARN, (f'DEGRADED: gyro saturated ({self.saturated} samples flagged by the '
                          f'driver, the last stamped {sat} ns): estimate invalid, nothing '
                          'published until the next ADCS update after it'), values
        if self.reset_ns is None:
            return WARN, 'waiting for the first ADCS attitude', values
        problems = []
        if age is not None and age > self.params['adcs_max_age_s']:
            problems.append(f'DEGRADED: ADCS stale ({age:.2f} s), propagating on the gyro')
        if self.last_gyro_ns is not None:
            wall_gap = (self.now_ns() - self.last_gyro_ns) * 1e-9
            values['age_s/gyro'] = wall_gap
            if wall_gap > max(self.params['gyro_max_gap_s'], 0.5):
                problems.append(f'gyro silent for {wall_gap:.2f} s')
        values['degraded'] = bool(problems)
        if problems:
            return WARN, '; '.join(problems) + note, values
        return OK, 'propagating' + note, values


main = main_for(AttitudePropagatorNode)

if __name__ == '__main__':
    sys.exit(main())
