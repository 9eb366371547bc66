"""``fsm_commander``: LCT attitude to FSM mechanical angles and DAC codes (Eq 8-18).

Subscribes ``/lct/attitude`` (QuaternionStamped) and ``/lct/target_attitude``
(QuaternionStamped, latched: transient local); publishes, per attitude sample and with its
stamp, ``/fsm/command`` (Vector3Stamped: x, y mechanical mirror angles, rad; z = 0, or 1 when
the command was withheld as stale) and
``/fsm/dac`` (Vector3Stamped: x, y DAC codes; z = the :class:`lct_ff.core.fsm.Limit` flags of
the sample as a number, 0 when no limit acted).

No stale command reaches the mirror (:mod:`lct_ff.core.staleness`): a command computed from a
sample older than ``max_command_age_s`` at send time (host clock) is withheld from the output
*and* from ``/fsm/dac`` (the codes the mirror gets), so the mirror holds its last command; it
is counted (``stale_commands_withheld`` on ``/diagnostics``) and still published on
``/fsm/command`` (every command computed; z = 1 marks a withheld one). Under
``use_sim_time`` (a bag replay, possibly faster than real time, where ages on the bag clock say
nothing about the data's freshness) the rule applies only when an actuator ``output`` is set,
against the node clock.

All the mathematics is :class:`lct_ff.core.fsm.FsmFeedForward` (pointing error against the
target, Eq 10 axis map, telescope, fold-mirror inverse, range and slew limits, Eq 18 DAC
polynomial, DAC range) with a search pattern from :mod:`lct_ff.core.patterns` superposed
(Fig 2). Commands are clamped there whatever arrives.

Output seam: parameter ``output`` (read-only) selects where DAC codes go besides the topic;
``none`` by default. A driver registers itself with :func:`register_output`
(``factory(node) -> object with send(t_ns, dac, limits) and close()``; optional
``factory.probe(node)``, the device check, and ``factory.declare(node)``, its parameters).

Managed node (:mod:`lct_ff.ros.lifecycle`): configure opens the output (a serial port that is
absent fails it: the node stays unconfigured and says why); only an *active* commander sends
anything (attitude samples that arrive otherwise are counted and dropped: no ``/fsm/command``,
no ``/fsm/dac``, nothing to the output); deactivate parks the mirror first: the DAC codes of
``park_angle_deg`` (mechanical, clamped to the range) go to the output and on ``/fsm/dac``
(with ``/fsm/command``, stamped with the node clock), and the mirror holds there; cleanup
closes the output. ``autostart`` (default true) configures and activates at start-up.

Why this file is longer than 250 lines: the mathematics is in :mod:`lct_ff.core.fsm`,
:mod:`lct_ff.core.patterns`, :mod:`lct_ff.core.pat` and :mod:`lct_ff.core.staleness`; what
stays is the wiring of an actuator node, which is longer than a plain one because it carries
the safety contract: the parameter declarations of the whole chain (~70 lines, each with its
range), the lifecycle (configure opens the output, deactivate parks the mirror, cleanup
closes it), the stale-command rule at send time and the PAT offset input. Each piece is short;
keeping them in one file keeps every path to the mirror in view at once.
"""
from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
from lct_ff.core.pat import JumpFilterSettings, KnowledgeJumpFilter
from lct_ff.core.patterns import pattern_from_params
from lct_ff.core.quaternion import as_quaternion
from lct_ff.core.staleness import DEFAULT_MAX_COMMAND_AGE_S, StaleCommandGuard, StalePolicy
from lct_ff.errors import LctFfError
from lct_ff.nodes.backend_registry import load_plugins
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics, LatencyHistogram
from lct_ff.ros.gates import accept_input, frame_of, input_params, make_gates
from lct_ff.ros.inprocess import CALLBACK_LOCK
from lct_ff.ros.lifecycle import LIFECYCLE_PARAMS, ManagedNode
from lct_ff.ros.node import frame_param_check, plugin_specs
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import CONTROL_QOS, STREAM_QOS, TARGET_SUB_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.timing import TimeBase
from lct_ff.ros.topics import Topics

#: output sinks for DAC codes: name -> factory(node) -> sink with send(t_ns, dac, limits), close()
OUTPUTS: dict = {'none': None}


#: the node reports WARN this long after it withheld a stale command (then OK again: the count
#: stays on /diagnostics)
STALE_WARN_S = 5.0


def register_output(name: str, factory) -> None:
    """Make ``output: <name>`` available (drivers call this on import)."""
    OUTPUTS[name] = factory


_CHAIN = FsmChainConfig().to_params()

#: chain parameters (names as in config/fsm.yaml; FsmChainConfig.from_params converts _deg)
CHAIN_KEYS = ('axis_map', 'magnification', 'static_angle_deg', 'theta_mech_max_deg',
              'slew_rate_max_rad_s', 'dac_min', 'dac_max', 'dac_round', 'dac_coeffs_x',
              'dac_coeffs_y', 'fsm_from_body')
PATTERN_KEYS = ('pattern', 'fou_half_angle_deg', 'pattern_footprint_deg', 'pattern_overlap',
                'pattern_period_s')

PARAMS = [
    Param('axis_map', list(_CHAIN['axis_map']), 'Eq 10 signed axis permutation, hexapod -> '
          'FSM, 9 integers row-major.', length=9, read_only=True),
    Param('fsm_from_body', [0.0] * 9, 'Calibrated mounting (row-major 3x3 proper rotation, '
          'body -> FSM), used in place of axis_map; all zeros = the nominal axis_map. Written '
          'by lct-ff calibrate bench (the Table 3 fit, Eq 24-26).', length=9, read_only=True),
    Param('magnification', float(_CHAIN['magnification']), 'Telescope angular magnification '
          'M of Eq 11.', min_value=0.01, max_value=1000.0, read_only=True),
    Param('static_angle_deg', math.degrees(_CHAIN['static_angle_rad']), 'Static fold angle of '
          'the FSM mount (deg).', min_value=10.0, max_value=80.0, read_only=True),
    Param('theta_mech_max_deg', math.degrees(_CHAIN['theta_mech_max_rad']), 'Mechanical range '
          'per axis (deg); commands are clamped to it.', min_value=1e-4, max_value=15.0,
          read_only=True),
    Param('slew_rate_max_rad_s', float(_CHAIN['slew_rate_max_rad_s']), 'Largest mechanical '
          'rate per axis (rad/s).', min_value=1e-6, max_value=1e4, read_only=True),
    Param('dac_min', float(_CHAIN['dac_min']), 'Lowest DAC code.', read_only=True),
    Param('dac_max', float(_CHAIN['dac_max']), 'Highest DAC code.', read_only=True),
    Param('dac_round', bool(_CHAIN['dac_round']), 'Round DAC codes to integers.',
          read_only=True),
    Param('dac_coeffs_x', list(_CHAIN['dac_coeffs_x']), 'Eq 18 DAC polynomial a0..a3, x axis '
          '(code per rad^k).', length=4, read_only=True),
    Param('dac_coeffs_y', list(_CHAIN['dac_coeffs_y']), 'Eq 18 DAC polynomial a0..a3, y axis '
          '(code per rad^k).', length=4, read_only=True),
    Param('pattern', 'none', 'Acquisition search pattern superposed on the compensation '
          '(Fig 1-2).', choices=('none', 'spiral', 'grid'), read_only=True),
    Param('fou_half_angle_deg', 0.1, 'Field of uncertainty half angle covered by the pattern '
          '(deg, ex-aperture).', min_value=1e-5, max_value=10.0, read_only=True),
    Param('pattern_footprint_deg', 0.0387939, 'Swept footprint of the pattern (deg, full '
          'angle).', min_value=1e-6, max_value=10.0, read_only=True),
    Param('pattern_overlap', 0.2, 'Overlap of adjacent arms/lines, [0, 1).', min_value=0.0,
          max_value=0.99, read_only=True),
    Param('pattern_period_s', 0.0, 'Pattern period (s); 0 = the paper\'s period scaled by the '
          'FOU area.', min_value=0.0, max_value=3600.0, read_only=True),
    Param('pattern_start_ns', 0, 'Stamp (ns, the attitude stamps\' clock) at which the search '
          'pattern starts; before it the pattern holds the FOU centre. 0 = at the first '
          'attitude sample. Settable at run time: lct-ff bench --acquire restarts the pattern '
          'for each trial.', min_value=0, max_value=2 ** 62),
    Param('compensate', True, 'Superpose the feed-forward compensation (false: bare pattern).'),
    Param('target_attitude', [0.0, 0.0, 0.0, 1.0], 'Target attitude [x, y, z, w] (unit, '
          'scalar last) until one arrives on /lct/target_attitude.', length=4),
    Param('max_command_age_s', DEFAULT_MAX_COMMAND_AGE_S, 'A command computed from a sample '
          'older than this at send time (s) is withheld: the mirror holds its last command.',
          min_value=1e-4, max_value=10.0),
    Param('hold_report_after_s', 0.1, 'While active, no command sent for longer than this '
          '(s, the send clock) is a hold: the mirror stays at the last good command (no fresh '
          '/lct/attitude: the estimate is invalid upstream; or only stale ones); reported as '
          'WARN "holding the last good command" and counted (holds, hold_max_s).',
          min_value=1e-3, max_value=3600.0),
    Param('output', 'none', 'Where DAC codes go besides /fsm/dac (registered outputs).',
          read_only=True),
    Param('offset_source', 'pattern', 'What is summed with the compensation (Fig 2): pattern '
          '(this node\'s own search pattern, or none) or pat (the latest pat/offset of the PAT '
          'node: its search pattern or tracking output; held when none arrives).',
          choices=('pattern', 'pat'), read_only=True),
    Param('ff_jump_filter', True, 'With offset_source pat, while the PAT node reports '
          'acquired/track: leave the attitude knowledge resets\' steps out of the compensation '
          '(lct_ff.core.pat.KnowledgeJumpFilter; the QPD loop holds the beacon, the body did '
          'not move).', read_only=True),
    Param('ff_jump_rad', 1e-4, 'A per-sample change of the pointing error beyond this (rad) '
          'is a knowledge reset.', min_value=1e-7, max_value=0.1, read_only=True),
    Param('ff_jump_leak_s', 10.0, 'The steps left out decay with this time constant (s).',
          min_value=1e-3, max_value=1e5, read_only=True),
    Param('ff_track_lowpass_s', 0.03, 'While acquired/track, the compensation is low-passed '
          'with this time constant (s; 0 = off): the gyro noise above the tracking loop\'s '
          'crossover is not passed to the spot. 0.03 s = 1/(2 pi 5 Hz), the default loop\'s '
          'crossover.', min_value=0.0, max_value=10.0, read_only=True),
    Param('pat_offset_timeout_s', 0.1, 'WARN when the latest pat/offset is older than this '
          '(s, host clock); the offset is held, never extrapolated.', min_value=1e-3,
          max_value=3600.0),
    Param('frame_id', 'fsm', 'Frame id of /fsm/command and /fsm/dac.', read_only=True),
    Param('park_angle_deg', [0.0, 0.0], 'Mechanical mirror angle [x, y] (deg) the mirror is '
          'parked at on deactivate (a safe angle; within theta_mech_max_deg).', length=2),
] + LIFECYCLE_PARAMS + input_params({
    'attitude_frame_id': ('lct_body', '/lct/attitude (the LCT body frame)'),
    'target_frame_id': ('hexapod', '/lct/target_attitude (the ADCS reference frame)')})
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def _chain(values: dict) -> FsmChainConfig:
    return FsmChainConfig.from_params({k: values[k] for k in CHAIN_KEYS})


def _pattern(values: dict):
    try:
        return pattern_from_params({k: values[k] for k in PATTERN_KEYS})
    except LctFfError as exc:
        raise LctFfError(f'pattern parameters: {exc}') from None


def _validate(values: dict) -> None:
    _chain(values)
    _pattern(values)
    as_quaternion(values['target_attitude'], 'parameter target_attitude',
                  tol=convert.WIRE_UNIT_NORM_TOL)
    if values['offset_source'] == 'pat' and values['pattern'] != 'none':
        raise LctFfError(f"offset_source 'pat' takes the PAT node's offset in the pattern's "
                         f"place: parameter 'pattern' must be 'none', got {values['pattern']!r}")
    lim = values['theta_mech_max_deg']
    park = values['park_angle_deg']
    if not all(math.isfinite(a) and abs(a) <= lim for a in park):
        raise LctFfError(f"parameter 'park_angle_deg' = {list(park)} must be 2 finite angles "
                         f"within +-theta_mech_max_deg ({lim:g} deg)")
    if values['output'] not in OUTPUTS:
        raise LctFfError(f"parameter 'output' = {values['output']!r} is not one of "
                         f'{", ".join(sorted(OUTPUTS))}')
    frame_param_check('frame_id', values['frame_id'])


class FsmCommanderNode(ManagedNode):
    """Thin node over :class:`lct_ff.core.fsm.FsmFeedForward`."""

    NODE_NAME = 'fsm_commander'

    @classmethod
    def plugin_params(cls) -> list:
        """Parameters of the registered outputs (checked in params files before start-up)."""
        load_plugins()
        return plugin_specs(OUTPUTS.values())

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        load_plugins()
        self.params = ParameterSet(self, PARAMS, _validate, on_change=self._on_change)
        self.ff = FsmFeedForward(_chain(self.params.values), _pattern(self.params.values),
                                 compensate=self.params['compensate'])
        self.time = TimeBase()
        if self.params['pattern_start_ns'] > 0:
            self._set_pattern_start(self.params['pattern_start_ns'])
        #: the output sink, opened at configure (lifecycle); None before and for output none
        self.output = None
        #: True while active: only then does a command reach /fsm/dac and the output
        self.commanding = False
        self.inactive_drops = 0
        self.parks = 0
        self.q_target = self._target_from_params()
        self.target_source = 'parameter'
        self.diag = Diagnostics(self, self.lifecycle_status(self._status))
        self.gate, self.target_gate = make_gates(self, 2)
        self.attitude_frame = frame_of(self.params['attitude_frame_id'])
        self.target_frame = frame_of(self.params['target_frame_id'])
        self.latency = LatencyHistogram()
        self.stale = StaleCommandGuard(StalePolicy(self.params['max_command_age_s']))
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        #: the send-time clock the stale rule ages samples against (ns): the host clock the
        #: stamps are taken on, the node clock (/clock) under use_sim_time; a deterministic
        #: re-run (lct-ff regress) sets its own
        self.send_clock_ns = self.now_ns if self.sim_time else time.time_ns
        self.stale_rule = not self.sim_time or self.params['output'] != 'none'
        self.last_withheld_ns = None
        #: holds (the last good command held, nothing sent): send clock of the last command
        #: sent (ns), holds begun, whether one is in progress, the longest and last (s)
        self.last_sent_ns: int | None = None
        self.holds = 0
        self.holding = False
        self.hold_max_s = self.hold_last_s = 0.0
        self.pub_cmd = self.create_publisher(Vector3Stamped, Topics.FSM_COMMAND, STREAM_QOS)
        self.pub_dac = self.create_publisher(Vector3Stamped, Topics.FSM_DAC, STREAM_QOS)
        self.w_cmd = convert.Vector3StampedWriter(self.params['frame_id'])
        self.w_dac = convert.Vector3StampedWriter(self.params['frame_id'])
        # serialized (convert's CDR fast path): no message objects at the stream rate
        self.create_subscription(QuaternionStamped, Topics.LCT_ATTITUDE, self.on_attitude,
                                 CONTROL_QOS, raw=True)
        self.create_subscription(QuaternionStamped, Topics.TARGET, self.on_target,
                                 TARGET_SUB_QOS)
        # Fig 2's other input: the PAT node's offset (search pattern or tracking output)
        self.pat_offset = None
        self.pat_state = -1
        self.pat_offset_rx_ns: int | None = None
        self.n_pat_offsets = 0
        self.jump_filter = None
        if self.params['offset_source'] == 'pat':
            if self.params['ff_jump_filter']:
                self.jump_filter = KnowledgeJumpFilter(JumpFilterSettings(
                    self.params['ff_jump_rad'], self.params['ff_jump_leak_s'],
                    self.params['ff_track_lowpass_s']))
            (self.pat_gate,) = make_gates(self, 1)
            self.create_subscription(Vector3Stamped, Topics.PAT_OFFSET, self.on_pat_offset,
                                     STREAM_QOS, raw=True)
        declare = getattr(OUTPUTS[self.params['output']], 'declare', None)
        if declare is not None:
            declare(self)             # the output's parameters: a bad one is a start-up error
        self.start_lifecycle()        # configure + activate now with autostart

    # ------------------------------------------------------------------ lifecycle
    def configure_node(self) -> None:
        factory = OUTPUTS[self.params['output']]
        if factory is None:
            return
        probe = getattr(factory, 'probe', None)
        if probe is not None:
            probe(self)               # LctFfError naming the absent device
        self.output = factory(self)

    def activate_node(self) -> None:
        with CALLBACK_LOCK:
            self.commanding = True
            # from the park (or nothing): no last good command to hold until one is sent
            self.last_sent_ns, self.holding = None, False

    def deactivate_node(self) -> None:
        with CALLBACK_LOCK:           # no command in flight on another thread meanwhile
            self.commanding = False
            self.park()

    def cleanup_node(self) -> None:
        with CALLBACK_LOCK:
            self.commanding = False
            if self.output is not None:
                self.output.close()
                self.output = None

    def park(self) -> None:
        """The mirror to ``park_angle_deg``: its DAC codes to the output and on ``/fsm/dac``
        (``/fsm/command`` too), stamped with the node clock; the next command starts a new
        time line from there (:meth:`lct_ff.core.fsm.FsmFeedForward.park`)."""
        mech, dac = self.ff.park(np.radians(self.params['park_angle_deg']))
        if self.params['pattern_start_ns'] > 0:
            self._set_pattern_start(self.params['pattern_start_ns'])
        t_ns = self.now_ns()
        if self.output is not None:
            self.output.send(t_ns, dac, 0)
        self.pub_cmd.publish(self.w_cmd.fill(t_ns, (mech[0], mech[1], 0.0)))
        self.pub_dac.publish(self.w_dac.fill(t_ns, (dac[0], dac[1], 0.0)))
        self.parks += 1
        self.get_logger().info(
            f'mirror parked at {np.degrees(mech).round(6).tolist()} deg mechanical '
            f'(DAC {dac.tolist()})')

    def inactive_text(self) -> str:
        return (f'no output; mirror parked at {list(self.params["park_angle_deg"])} deg'
                if self.parks else 'no output')

    def _target_from_params(self) -> np.ndarray:
        q = np.asarray(self.params['target_attitude'], float)
        return q / np.linalg.norm(q)

    def _on_change(self, changed: dict) -> None:
        if 'compensate' in changed:
            self.ff.compensate = bool(changed['compensate'])
        if 'pattern_start_ns' in changed:
            self._set_pattern_start(int(changed['pattern_start_ns']))
        if 'max_command_age_s' in changed:
            self.stale.policy = StalePolicy(changed['max_command_age_s'])
        if 'target_attitude' in changed:
            self._set_target(self._target_from_params(), 'parameter', step=True)

    def _set_target(self, q: np.ndarray, source: str, step: bool = False) -> None:
        """A new target: a step (a set parameter, or a topic sample that moved it by more
        than ff_jump_rad) is commanded, not taken for a knowledge jump by the jump filter."""
        if self.jump_filter is not None:
            self.jump_filter.new_target(self.q_target, q, step)
        self.q_target = q
        self.target_source = source

    def on_target(self, msg: QuaternionStamped) -> None:
        got = accept_input(self.diag, self.target_gate, msg, convert.quaternion_from_msg,
                           'target attitude', 'target', Topics.TARGET,
                           frame=self.target_frame)
        if got is None:
            return
        self._set_target(np.asarray(got[1], float), 'topic')

    def on_pat_offset(self, msg: bytes) -> None:
        got = accept_input(self.diag, self.pat_gate, msg, convert.vector3_from_msg,
                           'PAT offset', 'pat_offset', Topics.PAT_OFFSET)
        if got is None:
            return
        _, v = got
        if not (math.isfinite(v[0]) and math.isfinite(v[1])):
            self.diag.reject('pat_offset_non_finite', f'non-finite PAT offset {v[:2]}')
            return
        self.pat_offset = (float(v[0]), float(v[1]))
        self.pat_state = int(v[2]) if math.isfinite(v[2]) else -1
        self.pat_offset_rx_ns = time.monotonic_ns()
        self.n_pat_offsets += 1

    def on_attitude(self, msg: bytes) -> None:
        if not self.commanding:       # not active (lifecycle): nothing reaches the mirror
            self.inactive_drops += 1
            return
        got = accept_input(self.diag, self.gate, msg, convert.quaternion_from_msg,
                           'LCT attitude', 'attitude', Topics.LCT_ATTITUDE,
                           frame=self.attitude_frame, on_resync=self._restart_time)
        if got is None:
            return
        t_ns, q = got
        if self.params['offset_source'] == 'pat':
            # the latest PAT offset (zero until the first): Fig 2's summing junction
            t_s = self.time.s(t_ns)
            efilt = None
            if self.jump_filter is not None:
                engaged = self.pat_state in (1, 2)          # acquired, track

                def efilt(e, t_s=t_s, engaged=engaged):
                    return self.jump_filter.filter(t_s, e, engaged)
            cmd = self.ff.step(t_s, q, self.q_target, offset_rad=self.pat_offset or (0.0, 0.0),
                               error_filter=efilt)
        else:
            cmd = self.ff.step(self.time.s(t_ns), q, self.q_target)
        mech, dac = cmd.theta_mech_rad, cmd.dac
        now_ns = self.send_clock_ns()
        fresh = self.stale.check(t_ns, now_ns) if self.stale_rule else True
        if fresh and self.output is not None:   # the hardware first: it moves the mirror
            self.output.send(t_ns, dac, cmd.limits)
        # z: 1 when the command is withheld as stale (never sent), else 0
        self.pub_cmd.publish(self.w_cmd.fill(t_ns, (mech[0], mech[1], 0.0 if fresh else 1.0)))
        if not fresh:
            # computed from old data (a backlog, a stall): the mirror holds its last command
            self.last_withheld_ns = now_ns
            self.get_logger().warning(
                f'withheld a command computed from a sample {(now_ns - t_ns) * 1e-9:.3f} s old '
                f'(max_command_age_s {self.stale.policy.max_command_age_s:g}); '
                f'{self.stale.n_withheld} withheld so far', throttle_duration_sec=5.0)
            return
        # gyro sample stamp -> command sent, host clock (meaningful when stamps are host time)
        self.latency.add((time.time_ns() - t_ns) * 1e-6)
        self.pub_dac.publish(self.w_dac.fill(t_ns, (dac[0], dac[1], float(cmd.limits))))
        self.diag.count(Topics.FSM_COMMAND, t_ns)
        self._sent(now_ns)

    # ------------------------------------------------------------------ holds
    def _hold_s(self, now_ns: int) -> float:
        """How long (s) the mirror has held its last command (0 when not holding)."""
        if not self.commanding or self.last_sent_ns is None:
            return 0.0
        gap = (now_ns - self.last_sent_ns) * 1e-9
        return gap if gap > self.params['hold_report_after_s'] else 0.0

    def _sent(self, now_ns: int) -> None:
        """A command went out: a hold before it (seen by a report or not) ends, counted."""
        gap = self._hold_s(now_ns)
        if gap > 0.0:
            if not self.holding:
                self.holds += 1          # shorter than the report interval: counted here
            self.hold_last_s = gap
            self.hold_max_s = max(self.hold_max_s, gap)
        self.holding = False
        self.last_sent_ns = now_ns

    def _hold_text(self, gap: float) -> str:
        """Why the mirror holds (the last good command, not the pattern without feed-forward:
        docs/faults.md, "Sensor validity")."""
        if self.last_withheld_ns is not None and self.last_withheld_ns > self.last_sent_ns:
            why = 'the commands computed are stale (withheld)'
        else:
            why = ('no fresh /lct/attitude (the estimate is invalid upstream: gyro saturated, '
                   're-initialising after a clock step, or the input stopped)')
        return f'holding the last good command for {gap:.2f} s: {why}'

    def _set_pattern_start(self, t_ns: int) -> None:
        """The pattern's time origin at stamp ``t_ns`` (0: the next attitude sample)."""
        if t_ns > 0:
            self.ff.t_start_s = self.time.s(t_ns)
        else:
            self.ff.t_start_s = None

    def _restart_time(self, t_ns: int) -> None:
        self.time = TimeBase()
        self.ff.restart_time()
        if self.params['pattern_start_ns'] > 0:
            self._set_pattern_start(self.params['pattern_start_ns'])

    def _status(self):
        values = {'commands': self.ff.n_steps, 'saturated': self.ff.n_saturated,
                  'target_source': self.target_source,
                  'compensate': self.ff.compensate,
                  'stale_commands_withheld': self.stale.n_withheld,
                  'commands_sent': self.stale.n_sent, 'stale_rule': self.stale_rule,
                  'parks': self.parks, 'attitudes_dropped_inactive': self.inactive_drops,
                  # the oldest source sample of a command let through, at the check (ms)
                  'max_age_sent_ms': (round(self.stale.max_age_sent_s * 1e3, 3)
                                      if self.stale.n_sent else float('nan'))}
        hold = self._hold_s(self.send_clock_ns())
        if hold > 0.0 and not self.holding:
            self.holding = True
            self.holds += 1
        values.update({'holding': hold > 0.0, 'holds': self.holds,
                       'hold_s': round(hold, 3), 'hold_max_s': round(self.hold_max_s, 3),
                       'hold_last_s': round(self.hold_last_s, 3)})
        values.update({f'limit/{k}': v for k, v in self.ff.limit_counts.items()})
        if not self.get_parameter('use_sim_time').value:
            values.update(self.latency.summary())
        if self.params['offset_source'] == 'pat':
            age = ((time.monotonic_ns() - self.pat_offset_rx_ns) * 1e-9
                   if self.pat_offset_rx_ns is not None else math.inf)
            values.update({'pat/offsets': self.n_pat_offsets, 'pat/state': self.pat_state,
                           'pat/knowledge_steps_left_out': (self.jump_filter.n_jumps if
                                                            self.jump_filter else 0),
                           'pat/offset_age_s': round(age, 4) if math.isfinite(age) else -1.0})
        if self.ff.n_steps == 0:
            return WARN, 'waiting for /lct/attitude', values
        if hold > 0.0:
            return WARN, self._hold_text(hold), values
        if self.params['offset_source'] == 'pat' and age > self.params['pat_offset_timeout_s']:
            return WARN, (f'no pat/offset for {age:.3f} s: the last offset is held' if
                          math.isfinite(age) else 'no pat/offset yet: offset zero'), values
        if self.last_withheld_ns is not None and \
                (time.time_ns() - self.last_withheld_ns) < STALE_WARN_S * 1e9:
            return WARN, (f'{self.stale.n_withheld} stale commands withheld (older than '
                          f'{self.stale.policy.max_command_age_s:g} s)'), values
        if self.ff.n_saturated:
            return WARN, f'{self.ff.n_saturated} of {self.ff.n_steps} commands limited', values
        return OK, 'commanding', values



main = main_for(FsmCommanderNode)

if __name__ == '__main__':
    sys.exit(main())
