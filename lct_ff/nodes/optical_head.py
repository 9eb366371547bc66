"""``optical_head``: the emulated optical ground support equipment and QPD (where the beam lands).

Subscribes ``fsm/dac`` (Vector3Stamped, frame ``dac_frame_id``: x, y DAC codes, the codes the
mirror gets; a command is applied when it arrives here, which stands in for the wire to the
mirror driver). Every command passes the input gate of every node
(:func:`lct_ff.ros.gates.accept_input`): a malformed or non-finite message, a wrong
``frame_id`` or a stamp that is in the future, repeated or going backwards is rejected and
counted on ``/diagnostics``, never applied. Publishes, on
the gyro grid ``epoch + k / rate_hz`` (the stamps of the gyro samples in simulation):

- ``optical/spot_offset`` (Vector3Stamped, frame ``qpd``): x, y the spot offset on the QPD as
  ex-aperture angles (rad), z its magnitude (rad, the pointing residual); NaN when invalid;
- ``optical/qpd`` (Vector3Stamped, frame ``qpd``): x the normalised sum signal, y the in-FOV
  flag (1.0 when the sum is at or above ``tracking_threshold``, else 0.0), z the status (0 ok,
  1 no FSM command yet, 2 the last FSM command is older than ``fsm_timeout_s``): a missing
  input is reported and never counted as in FOV;
- ``optical/qpd_signals`` (Vector3Stamped, frame ``qpd``): what the tracking sensor gives, x, y
  the normalised quadrant differences ``(A + D − B − C)/Σ``, ``(A + B − C − D)/Σ`` (0 when
  the sum is not positive or the reading is invalid), z the sum ``Σ`` (the same number as
  ``optical/qpd``'s x); the quadrants are a Gaussian spot of ``spot_sigma_deg`` with the sum
  noise split over them (:func:`lct_ff.sim.qpd.qpd_readout`).

A blocked beacon (a fault for the PAT tests and ``lct-ff bench --pat``): ``block_windows_s``
(pairs ``[start, end, ...]`` in seconds from the epoch) or ``beacon_blocked: true`` at run time;
a blocked reading has no light (sum = noise only).

All the mathematics is :class:`lct_ff.sim.optical_head.OpticalHeadStream` on the as-built plant
:mod:`lct_ff.sim.plant` (DAC → the true actuator response → second-order mirror → reflection
off the true mirror normal, telescope, mounting → spot against the lab-fixed beacon → QPD); the
true attitude is the scenario's exact motion from the common epoch (``epoch_ns``,
set by the bench like the sources'), the same motion the simulated sources and the hexapod
emulator move through. A scenario that moves the beacon (``scenario: file`` with an
``acquisition_trials`` file, ``lct-ff bench --acquire``) sets the beacon per trial, over
``beacon_lab``. Readings are made ``eval_delay_s`` behind real time so that every command
applied before a grid point has arrived when that point is read. The plant's true parameters
come from ``plant_file`` (config/plant.yaml: nominal values and tolerances, drawn
deterministically); the node reads nothing of the commander's.
"""
from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import Vector3Stamped
import numpy as np

from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics
from lct_ff.ros.gates import accept_input, frame_of, input_params, make_gates
from lct_ff.ros.node import LctNode, frame_param_check
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import STREAM_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.sources import EPOCH_DESCRIPTION, EpochSource
from lct_ff.ros.topics import Topics
from lct_ff.sim.optical_head import (
    STATUS_FSM_STALE,
    STATUS_NO_FSM,
    OpticalHeadConfig,
    OpticalHeadStream,
    trial_beacon_at,
)
from lct_ff.sim.plant import load_plant
from lct_ff.sim.qpd import qpd_readout
from lct_ff.sim.scenario import SCENARIOS, scenario_motion
from lct_ff.sim.streams import TruthStream

SPOT_TOPIC = Topics.OPTICAL_SPOT
#: grid points per timer tick
TICKS_EVERY = 10
QPD_TOPIC = Topics.OPTICAL_QPD
SIGNALS_TOPIC = Topics.QPD_SIGNALS

_HEAD = OpticalHeadConfig()
HEAD_KEYS = ('fov_half_angle_deg', 'tracking_threshold', 'qpd_noise', 'mirror_bandwidth_hz',
             'mirror_damping', 'beacon_lab')
#: a DAC code beyond this is not a code (a 32-bit DAC's range with margin): rejected
MAX_ABS_CODE = 2.0 ** 33

PARAMS = [
    Param('backend', 'sim', 'Where the true attitude comes from: sim (the scenario\'s exact '
          'motion from the epoch).', choices=('sim',), read_only=True),
    Param('scenario', 'hil', 'The motion of the emulated lab (as adcs_source / gyro_driver).',
          choices=SCENARIOS, read_only=True),
    Param('scenario_file', '', 'Scenario YAML file when scenario is file.', read_only=True),
    Param('rate_hz', 200.0, 'Reading rate (Hz): the gyro rate.', min_value=1.0,
          max_value=2000.0, read_only=True),
    Param('epoch_ns', 0, EPOCH_DESCRIPTION, min_value=-1, max_value=2 ** 62),
    Param('seed', 1, 'Seed of the sum-signal noise.', min_value=0, max_value=2 ** 31 - 1,
          read_only=True),
    Param('eval_delay_s', 0.05, 'A grid point is read this long after it (s), so that every '
          'command applied before it has arrived.', min_value=0.0, max_value=1.0,
          read_only=True),
    Param('fsm_timeout_s', 0.1, 'A reading whose last FSM command is older than this (s) is '
          'invalid (FSM input missing, not in FOV).', min_value=1e-3, max_value=10.0,
          read_only=True),
    Param('fov_half_angle_deg', math.degrees(_HEAD.fov_half_angle_rad), 'QPD field-of-view '
          'half-angle, ex-aperture (deg).', min_value=1e-6, max_value=5.0, read_only=True),
    Param('tracking_threshold', _HEAD.tracking_threshold, 'In FOV when the normalised sum '
          'signal is at least this.', min_value=1e-6, max_value=0.999999, read_only=True),
    Param('qpd_noise', _HEAD.qpd_noise, 'Sum-signal noise, standard deviation (normalised).',
          min_value=0.0, max_value=1.0, read_only=True),
    Param('mirror_bandwidth_hz', _HEAD.mirror_bandwidth_hz, 'Natural frequency of the mirror\'s '
          'second-order response (Hz).', min_value=1e-3, max_value=1e5, read_only=True),
    Param('mirror_damping', _HEAD.mirror_damping, 'Damping ratio of that response.',
          min_value=0.05, max_value=0.95, read_only=True),
    Param('beacon_lab', [0.0, 0.0, 0.0], 'Beacon direction in the lab frame; [0, 0, 0] = the '
          'line of sight with the mirror at its rest codes at the identity attitude (spot '
          'centred at the start).', length=3, read_only=True),
    Param('plant_file', '', 'The as-built plant (nominal values, tolerances, seed of the '
          'draw; docs/optical_head.md); empty = config/plant.yaml.', read_only=True),
    Param('frame_id', 'qpd', 'Frame id of optical/spot_offset and optical/qpd.',
          read_only=True),
    Param('spot_sigma_deg', 0.01, 'Angular width of the spot on the QPD quadrants (deg, '
          'ex-aperture): sets the normalised differences of optical/qpd_signals.',
          min_value=1e-7, max_value=5.0, read_only=True),
    Param('block_windows_s', [0.0, 0.0], 'Beacon blocked over [start, end) pairs (s from the '
          'epoch), flat list; [0, 0] = never.', read_only=True),
    Param('beacon_blocked', False, 'Block the beacon now (a fault injected at run time).'),
    Param('ticks_every', TICKS_EVERY, 'Grid points read per timer tick: 10 saves wake-ups; 1 '
          'hands each reading on as soon as it is due (a tracking loop closes through it).',
          min_value=1, max_value=100, read_only=True),
] + input_params({'dac_frame_id': ('fsm', 'fsm/dac (the FSM frame)')})
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def head_config(values: dict) -> OpticalHeadConfig:
    """The :class:`OpticalHeadConfig` of the node's parameters (LctFfError naming the bad one):
    the QPD and mirror settings on the as-built plant of ``plant_file``."""
    plant = load_plant(values.get('plant_file') or None).draw()
    return OpticalHeadConfig.from_params({k: values[k] for k in HEAD_KEYS}, plant)


def block_windows(values: dict) -> np.ndarray:
    """The ``block_windows_s`` pairs as an (M, 2) array (LctFfError naming a bad one)."""
    w = np.asarray(values['block_windows_s'], float)
    if w.size % 2 or not np.all(np.isfinite(w)):
        raise LctFfError(f"parameter 'block_windows_s' must be [start, end] pairs of finite "
                         f"seconds, got {list(values['block_windows_s'])!r}")
    w = w.reshape(-1, 2)
    if np.any(w[:, 1] < w[:, 0]):
        raise LctFfError(f"parameter 'block_windows_s': a window ends before it starts: "
                         f'{w[w[:, 1] < w[:, 0]].tolist()}')
    return w[w[:, 1] > w[:, 0]]


def _validate(values: dict) -> None:
    head_config(values)
    block_windows(values)
    scenario_motion(values['scenario'], values['scenario_file'])
    frame_param_check('frame_id', values['frame_id'])
    if values['dac_frame_id']:
        frame_param_check('dac_frame_id', values['dac_frame_id'])


def _sim_backend(node, params: dict, epoch_ns: int) -> OpticalHeadStream:
    period_ns = round(1e9 / params['rate_hz'])
    motion = scenario_motion(params['scenario'], params['scenario_file'])
    truth = TruthStream(motion, period_ns, block=max(8, int(params['rate_hz'] // 4)))
    beacon_at = None
    cfg = head_config(params)
    if hasattr(motion, 'beacon_lab_at'):
        # a scenario that moves the beacon (the acquisition trials): it overrides beacon_lab.
        # Each trial's beacon sits at the Monte-Carlo's offset from *this plant's* rest line of
        # sight (its true mounting), at the trial's start attitude
        beacon_at = trial_beacon_at(cfg, motion, period_ns * 1e-9)
    return OpticalHeadStream(cfg, truth.at, epoch_ns, period_ns,
                             eval_delay_ns=round(params['eval_delay_s'] * 1e9),
                             fsm_timeout_ns=round(params['fsm_timeout_s'] * 1e9),
                             noise_seed=params['seed'], beacon_at=beacon_at)


class OpticalHeadNode(EpochSource, LctNode):
    """Thin node over :class:`lct_ff.sim.optical_head.OpticalHeadStream`."""

    NODE_NAME = 'optical_head'
    BACKENDS = {'sim': _sim_backend}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, self._validate, on_change=self.epoch_changed)
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        frame = self.params['frame_id']
        self.pub_spot = self.create_publisher(Vector3Stamped, SPOT_TOPIC, STREAM_QOS)
        self.pub_qpd = self.create_publisher(Vector3Stamped, QPD_TOPIC, STREAM_QOS)
        self.pub_sig = self.create_publisher(Vector3Stamped, SIGNALS_TOPIC, STREAM_QOS)
        self.w_spot = convert.Vector3StampedWriter(frame)
        self.w_qpd = convert.Vector3StampedWriter(frame)
        self.w_sig = convert.Vector3StampedWriter(frame)
        self.head_cfg = head_config(self.params.values)
        self.blocks_ns = block_windows(self.params.values)
        self.spot_sigma = math.radians(self.params['spot_sigma_deg'])
        self.n_blocked = 0
        self.diag = Diagnostics(self, self._status)
        self.n_read = self.n_in_fov = 0
        self.n_no_fsm = self.n_fsm_stale = self.n_rejected = 0
        self.sum_sq = 0.0
        self.n_valid = 0
        self.last_status = None
        # the ticker runs at a tenth of the reading rate: each tick reads the ~10 grid points
        # that became due (readings are made eval_delay_s behind, so the tick phase does not
        # change them), a tenth of the wake-ups
        self.period_ns = self.params['ticks_every'] * round(1e9 / self.params['rate_hz'])
        self.dac_gate, = make_gates(self, 1)
        self.dac_frame = frame_of(self.params['dac_frame_id'])
        self.create_subscription(Vector3Stamped, Topics.FSM_DAC, self.on_dac, STREAM_QOS,
                                 raw=True)
        self.init_epoch()

    def _validate(self, values: dict) -> None:
        _validate(values)
        self.check_epoch_change(values)

    def _arrival_ns(self) -> int:
        return self.now_ns() if self.sim_time else time.time_ns()

    def on_dac(self, msg: bytes) -> None:
        t_arrive = self._arrival_ns()
        # the one input path (ros.gates.accept_input): decode (finite), frame, size, stamp gate
        got = accept_input(self.diag, self.dac_gate, msg, convert.vector3_from_msg,
                           'FSM DAC codes', 'dac', Topics.FSM_DAC, max_abs=MAX_ABS_CODE,
                           frame=self.dac_frame)
        if got is None:
            self.n_rejected += 1
            return
        if self.backend is None:
            return
        _, v = got
        self.backend.apply_dac(t_arrive, np.asarray(v[:2], float))

    def on_tick(self) -> None:
        now = self.now_ns()
        if not self.backend_ready(now):
            return
        got = self.backend.poll(now)
        if not got:
            return
        ks = np.array([k for k, _, _, _ in got], np.int64)
        t_all = np.array([t for _, t, _, _ in got], np.int64)
        rel_s = (t_all - self.backend.epoch_ns) * 1e-9
        blocked = np.full(ks.size, bool(self.params['beacon_blocked']))
        for a, b in self.blocks_ns:
            blocked |= (rel_s >= a) & (rel_s < b)
        ro = qpd_readout(np.array([r.offset_rad for _, _, r, _ in got]),
                         np.array([r.residual_rad for _, _, r, _ in got]),
                         np.array([r.valid for _, _, r, _ in got]), blocked, ks,
                         self.head_cfg, self.params['seed'], self.spot_sigma)
        for i, (_, t_ns, r, status) in enumerate(got):
            in_fov = bool(ro['in_fov'][i])
            self.pub_spot.publish(self.w_spot.fill(
                t_ns, (r.offset_rad[0], r.offset_rad[1], r.residual_rad)))
            self.pub_qpd.publish(self.w_qpd.fill(
                t_ns, (float(ro['sum'][i]), 1.0 if in_fov else 0.0, float(status))))
            self.pub_sig.publish(self.w_sig.fill(
                t_ns, (float(ro['diff'][i, 0]), float(ro['diff'][i, 1]), float(ro['sum'][i]))))
            self.diag.count(QPD_TOPIC, t_ns)
            self.n_read += 1
            self.n_in_fov += in_fov
            self.n_blocked += bool(blocked[i])
            self.n_no_fsm += status == STATUS_NO_FSM
            self.n_fsm_stale += status == STATUS_FSM_STALE
            if r.valid:
                self.n_valid += 1
                self.sum_sq += r.residual_rad ** 2
            self.last_status = status

    def _status(self):
        values = {'readings': self.n_read, 'in_fov': self.n_in_fov,
                  'in_fov_fraction': (self.n_in_fov / self.n_read) if self.n_read else 0.0,
                  'residual_rms_urad': (math.sqrt(self.sum_sq / self.n_valid) * 1e6
                                        if self.n_valid else float('nan')),
                  'missing_fsm/none_yet': self.n_no_fsm, 'missing_fsm/stale': self.n_fsm_stale,
                  'rejected_dac': self.n_rejected, 'beacon_blocked_readings': self.n_blocked}
        if self.backend is None:
            return WARN, 'waiting for the epoch (or the first /clock)', values
        if self.last_status == STATUS_FSM_STALE:
            return WARN, (f'no FSM command for more than {self.params["fsm_timeout_s"]:g} s: '
                          'readings not counted as in FOV'), values
        if self.n_read and self.last_status == STATUS_NO_FSM:
            return WARN, 'no FSM command yet: readings not counted as in FOV', values
        return OK, 'reading the QPD', values


main = main_for(OpticalHeadNode)

if __name__ == '__main__':
    sys.exit(main())
