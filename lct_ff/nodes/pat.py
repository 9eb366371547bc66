"""``pat``: pointing, acquisition and tracking (Fig 2's search pattern and tracking controller).

Subscribes ``optical/qpd_signals`` (Vector3Stamped: x, y the QPD's normalised quadrant
differences, z the sum signal, normalised; a non-finite message is refused by the input gate
and counts as a missing reading). Publishes,
per reading and with its stamp:

- ``pat/offset`` (Vector3Stamped, frame ``fsm``): x, y the ex-aperture offset (rad) that
  ``fsm_commander`` (``offset_source: pat``) adds to its feed-forward compensation in the
  pattern's place (Fig 2): the search pattern around its centre, or the tracking controller's
  output; z the state number (0 search, 1 acquired, 2 track, 3 lost);
- ``pat/state`` (std_msgs/String, latched): the state's name, on every change.

``/diagnostics``: the state, acquisitions, losses, stale-stream events, saturated tracking
commands, the loop's margins; WARN while ``lost`` and for a while after a clipped command.

All the mathematics is :class:`lct_ff.core.pat.PatMachine` (state machine, pattern, PI tracking
loop checked against the mirror's bandwidth) and :func:`lct_ff.core.qpd.offset_from_differences`
(spot offset from the normalised differences with the calibrated spot width). The stale-stream
rule runs on a timer: with no valid reading for ``stale_after_s`` (node clock since the last
one arrived) the state becomes ``lost`` with a WARN, the offset holds (the last one published
stays the commander's) and nothing is integrated until readings return.

Why a node of its own: the tracking loop runs on the QPD's stream and the commander on the
attitude stream; the PAT node can be restarted, replaced (a hardware PAT on the terminal's
FPGA publishing the same ``pat/offset``) or left out (``offset_source: pattern``) without
touching the feed-forward chain, and the commander keeps the one summing junction and every
actuator limit (docs/pat.md).
"""
from __future__ import annotations

from dataclasses import MISSING, fields
import math
import sys
import time
from types import SimpleNamespace

from geometry_msgs.msg import Vector3Stamped
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from lct_ff.core.pat import (
    PatMachine,
    PatSettings,
    PatState,
    QpdSample,
    TrackingLoopSettings,
    loop_margins,
)
from lct_ff.core.qpd import offset_from_differences
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics
from lct_ff.ros.gates import accept_input, frame_of, input_params, make_gates
from lct_ff.ros.node import LctNode, frame_param_check
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import STREAM_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.timing import TimeBase
from lct_ff.ros.topics import Topics

SIGNALS_TOPIC = Topics.QPD_SIGNALS
OFFSET_TOPIC = Topics.PAT_OFFSET
STATE_TOPIC = Topics.PAT_STATE
#: WARN this long after a clipped tracking command (s)
SATURATION_WARN_S = 5.0
STATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

# the dataclasses' declared defaults, not instances: building PatSettings checks the loop's
# margins with scipy, which the node would otherwise import before it reads its parameters
_S = SimpleNamespace(**{f.name: f.default for f in fields(PatSettings)
                        if f.default is not MISSING})
_L = SimpleNamespace(**{f.name: f.default for f in fields(TrackingLoopSettings)
                        if f.default is not MISSING})

PARAMS = [
    Param('acquire_threshold', _S.acquire_threshold, 'Detection: the normalised sum at or above '
          'this for detect_samples readings (the upper hysteresis threshold).', min_value=1e-6,
          max_value=0.999999),
    Param('loss_threshold', _S.loss_threshold, 'Below this the sum counts towards a loss (the '
          'lower hysteresis threshold, < acquire_threshold).', min_value=1e-6,
          max_value=0.999999),
    Param('detect_samples', _S.detect_samples, 'Consecutive readings at or above the '
          'acquisition threshold for a detection.', min_value=1, max_value=1000),
    Param('track_confirm_s', _S.track_confirm_s, 'acquired -> track after the sum stayed at or '
          'above the loss threshold this long (s).', min_value=0.0, max_value=3600.0),
    Param('lost_after_s', _S.lost_after_s, 'track -> lost after the sum stayed below the loss '
          'threshold this long (s).', min_value=0.0, max_value=3600.0),
    Param('lost_hold_s', _S.lost_hold_s, 'lost holds the offset this long before searching '
          'again (s).', min_value=0.0, max_value=3600.0),
    Param('stale_after_s', _S.stale_after_s, 'No valid QPD reading for this long (s): lost, '
          'WARN, the offset holds.', min_value=1e-3, max_value=3600.0),
    Param('pattern', _S.pattern, 'The full search pattern (Fig 1).', choices=('spiral', 'grid'),
          read_only=True),
    Param('fou_half_angle_deg', math.degrees(_S.fou_half_angle_rad), 'Field of uncertainty '
          'the full pattern covers (deg, ex-aperture).', min_value=1e-5, max_value=10.0,
          read_only=True),
    Param('pattern_pitch_deg', math.degrees(_S.pattern_pitch_rad), 'Arm/line spacing of the '
          'patterns (deg).', min_value=1e-6, max_value=10.0, read_only=True),
    Param('pattern_period_s', 0.0, 'Full pattern period (s); 0 = the paper\'s scaled by the FOU '
          'area.', min_value=0.0, max_value=3600.0, read_only=True),
    Param('reacq_fou_deg', math.degrees(_S.reacq_fou_rad), 'Radius of the smaller spiral '
          'searched first after a loss, around the last tracked direction (deg).',
          min_value=1e-6, max_value=10.0, read_only=True),
    Param('reacq_search_s', _S.reacq_search_s, 'How long the smaller spiral repeats before the '
          'full pattern (s).', min_value=0.0, max_value=3600.0),
    Param('kp', _L.kp, 'Tracking PI: proportional gain (> 0).', min_value=1e-9, max_value=100.0),
    Param('ki_per_s', _L.ki_per_s, 'Tracking PI: integral gain (1/s, > 0).', min_value=1e-9,
          max_value=1e5),
    Param('rate_hz', _L.rate_hz, 'QPD reading rate the loop is designed for (Hz).',
          min_value=1.0, max_value=1e5, read_only=True),
    Param('mirror_bandwidth_hz', _L.mirror_bandwidth_hz, 'The mirror\'s natural frequency the '
          'loop is checked against (Hz).', min_value=1e-3, max_value=1e5, read_only=True),
    Param('mirror_damping', _L.mirror_damping, 'The mirror\'s damping ratio.', min_value=0.05,
          max_value=1.5, read_only=True),
    Param('loop_delay_s', _L.loop_delay_s, 'Delay from a reading to the mirror moving on it '
          '(s): read-out, transport, command period.', min_value=0.0, max_value=1.0,
          read_only=True),
    Param('offset_limit_deg', math.degrees(_L.offset_limit_rad), 'Tracking output clipped to '
          '± this per axis (deg, ex-aperture; the mirror\'s range), counted.', min_value=1e-6,
          max_value=10.0, read_only=True),
    Param('min_phase_margin_deg', _L.min_phase_margin_deg, 'A loop with less phase margin is '
          'refused (deg).', min_value=0.0, max_value=90.0, read_only=True),
    Param('min_gain_margin_db', _L.min_gain_margin_db, 'A loop with less gain margin is '
          'refused (dB).', min_value=0.0, max_value=60.0, read_only=True),
    Param('spot_sigma_deg', 0.01, 'Calibrated angular width of the QPD spot (deg): the read-out '
          'offset = sqrt(2) sigma erfinv(normalised difference).', min_value=1e-7,
          max_value=5.0, read_only=True),
    Param('search_start_ns', 0, 'Stamp (ns) from which the search restarts from the FOU centre '
          '(state search, counters kept); until then the offset holds the centre. 0 = at the '
          'first reading. Settable at run time (lct-ff bench --pat restarts each trial).',
          min_value=0, max_value=2 ** 62),
    Param('frame_id', 'fsm', 'Frame id of pat/offset.', read_only=True),
] + input_params({'qpd_frame_id': ('qpd', 'optical/qpd_signals (the QPD)')})
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md

def pat_settings(values: dict) -> PatSettings:
    """The :class:`PatSettings` of the node's parameters (LctFfError naming the bad one)."""
    return PatSettings.from_params(values)


def _validate(values: dict) -> None:
    pat_settings(values)
    frame_param_check('frame_id', values['frame_id'])


class PatNode(LctNode):
    """Thin node over :class:`lct_ff.core.pat.PatMachine`."""

    NODE_NAME = 'pat'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, _validate, on_change=self._on_change)
        self.settings = pat_settings(self.params.values)
        self.margins = loop_margins(self.settings.loop)
        self.time = TimeBase()
        self.machine: PatMachine | None = None
        self.sigma = math.radians(self.params['spot_sigma_deg'])
        self.diag = Diagnostics(self, self._status)
        (self.gate,) = make_gates(self, 1)
        self.frame = frame_of(self.params['qpd_frame_id'])
        self.pub_offset = self.create_publisher(Vector3Stamped, OFFSET_TOPIC, STREAM_QOS)
        self.pub_state = self.create_publisher(String, STATE_TOPIC, STATE_QOS)
        self.w_offset = convert.Vector3StampedWriter(self.params['frame_id'])
        self.last_state: PatState | None = None
        self.last_arrival_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.last_saturated_ns: int | None = None
        self.n_readings = 0
        self.pending_start_ns = self.params['search_start_ns'] or None
        self.create_subscription(Vector3Stamped, SIGNALS_TOPIC, self.on_signals, STREAM_QOS,
                                 raw=True)
        self.create_timer(0.02, self.on_timer)

    def _on_change(self, changed: dict) -> None:
        if 'search_start_ns' in changed:
            self.pending_start_ns = int(changed['search_start_ns']) or None
        live = {'acquire_threshold', 'loss_threshold', 'detect_samples', 'track_confirm_s',
                'lost_after_s', 'lost_hold_s', 'stale_after_s', 'reacq_search_s', 'kp',
                'ki_per_s'}
        if live & set(changed):
            # validated with the others in the on-set callback; the running machine keeps its
            # state and counters, the controller its integrator
            self.settings = pat_settings(self.params.values)
            self.margins = loop_margins(self.settings.loop)
            if self.machine is not None:
                self.machine.s = self.settings
                self.machine.controller.s = self.settings.loop

    def _new_machine(self, t_s: float) -> None:
        old = self.machine
        self.machine = PatMachine(self.settings, t0_s=t_s)
        if old is not None:        # a restarted search keeps the counts
            self.machine.carry_counts(old)

    def on_signals(self, msg: bytes) -> None:
        got = accept_input(self.diag, self.gate, msg, convert.vector3_from_msg, 'QPD signals',
                           'qpd', SIGNALS_TOPIC, frame=self.frame)
        if got is None:
            return
        t_ns, v = got
        t_s = self.time.s(t_ns)
        if self.pending_start_ns is not None:
            # a search scheduled (search_start_ns) starts now: from its stamp on the pattern
            # runs; until then the machine holds the FOU centre and no reading detects
            # (PatMachine.step), so the last trial's pointing is not taken for this one's
            self._new_machine(max(t_s, self.time.s(self.pending_start_ns)))
            self.pending_start_ns = None
        elif self.machine is None:
            self._new_machine(t_s)
        s = float(v[2])
        diff = np.array([v[0], v[1]], float)
        valid = math.isfinite(s)
        off = offset_from_differences(diff, self.sigma) if np.all(np.isfinite(diff)) else \
            np.zeros(2)
        out = self.machine.step(t_s, QpdSample(t_s, s if valid else 0.0, tuple(off), valid))
        self.n_readings += 1
        self.last_arrival_ns = self.now_ns()
        self.last_stamp_ns = t_ns
        if out.saturated:
            self.last_saturated_ns = time.monotonic_ns()
        self._publish(t_ns, out.state, out.offset_rad, out.event)

    def _publish(self, t_ns: int, state: PatState, offset, event) -> None:
        self.pub_offset.publish(self.w_offset.fill(
            t_ns, (float(offset[0]), float(offset[1]), float(int(state)))))
        self.diag.count(OFFSET_TOPIC, t_ns)
        if state != self.last_state:
            self.pub_state.publish(String(data=state.label))
            self.last_state = state
            if event and state == PatState.LOST:
                self.get_logger().warning(f'PAT {event}')
            elif event:
                self.get_logger().info(f'PAT {event}')

    def on_timer(self) -> None:
        if self.machine is None or self.last_arrival_ns is None:
            return
        age_s = (self.now_ns() - self.last_arrival_ns) * 1e-9
        if age_s <= self.settings.stale_after_s:
            return
        # the node clock since the last reading, on the stamps' time line
        t_s = self.time.s(self.last_stamp_ns) + age_s
        event = self.machine.check_stale(t_s)
        if event:
            self._publish(self.last_stamp_ns + int(age_s * 1e9), self.machine.state,
                          self.machine.controller.hold(), event)

    def _status(self):
        m = self.machine
        values = {'readings': self.n_readings,
                  'loop/kp': self.settings.loop.kp, 'loop/ki_per_s': self.settings.loop.ki_per_s,
                  'loop/crossover_hz': round(self.margins.crossover_hz, 3),
                  'loop/phase_margin_deg': round(self.margins.phase_margin_deg, 2),
                  'loop/gain_margin_db': round(self.margins.gain_margin_db, 2)}
        if m is None:
            return WARN, f'waiting for {SIGNALS_TOPIC}', values
        values.update(m.summary())
        if m.state == PatState.LOST:
            why = 'QPD stream stale: holding' if m.stale else 'link lost: holding'
            return WARN, why, values
        if self.last_saturated_ns is not None and \
                time.monotonic_ns() - self.last_saturated_ns < SATURATION_WARN_S * 1e9:
            return WARN, f'{m.controller.n_saturated} tracking commands clipped', values
        return OK, m.state.label, values


main = main_for(PatNode)

if __name__ == '__main__':
    sys.exit(main())
