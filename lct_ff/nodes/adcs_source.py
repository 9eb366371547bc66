"""``adcs_source`` (hexapod bridge): the ADCS attitude and the reference (truth) attitude.

Publishes ``/adcs/attitude`` (QuaternionStamped, ``adcs_rate_hz``, 1 Hz by default, 0.1-10 Hz,
optional knowledge noise and latency; stamped with the sample time, published ``latency_s``
later) and ``/truth/attitude`` (QuaternionStamped, ``reference_rate_hz`` >= 200 Hz). Frame id:
``reference_frame``; the quaternion is the body attitude relative to it (scalar last).

Backends (parameter ``backend``, read-only): ``sim`` moves a simulated platform through the
scenario ``scenario`` (``paper`` = Eq 19, ``case1``, ``case2``, ``turntable``, ``hold``, or
``file`` with ``scenario_file``) from the common epoch ``epoch_ns`` (0: the time the node starts).
The hexapod backend registers itself in :data:`lct_ff.nodes.backend_registry.ADCS_BACKENDS`.
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import QuaternionStamped

from lct_ff.errors import LctFfError
from lct_ff.nodes.backend_registry import ADCS_BACKENDS, adcs_samples, load_plugins
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import Diagnostics
from lct_ff.ros.lifecycle import LIFECYCLE_PARAMS, ManagedSource
from lct_ff.ros.node import frame_param_check, plugin_specs
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import ADCS_QOS, STREAM_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.sources import EPOCH_DESCRIPTION
from lct_ff.ros.topics import Topics
from lct_ff.sim.scenario import SCENARIOS, scenario_motion

PARAMS = [
    Param('backend', 'sim', 'Where attitudes come from: sim (simulated platform) or a '
          'registered hardware backend.', read_only=True),
    Param('scenario', 'paper', 'Simulated motion (sim backend).', choices=SCENARIOS,
          read_only=True),
    Param('scenario_file', '', 'Scenario YAML file when scenario is file.', read_only=True),
    Param('adcs_rate_hz', 1.0, 'ADCS attitude rate (Hz).', min_value=0.1, max_value=10.0,
          read_only=True),
    Param('reference_rate_hz', 200.0, 'Reference (truth) attitude rate (Hz); an integer '
          'multiple of adcs_rate_hz.', min_value=200.0, max_value=2000.0, read_only=True),
    Param('knowledge_noise_rad', 0.0, 'ADCS knowledge error: standard deviation per axis of a '
          'random small rotation (rad).', min_value=0.0, max_value=0.1),
    Param('latency_s', 0.0, 'ADCS latency: each attitude is published this long after its '
          'sample time (s).', min_value=0.0, max_value=1.0),
    Param('epoch_ns', 0, EPOCH_DESCRIPTION, min_value=-1, max_value=2 ** 62),
    Param('seed', 1, 'Seed of the simulated knowledge noise.', min_value=0,
          max_value=2 ** 31 - 1, read_only=True),
    Param('reference_frame', 'hexapod', 'Frame id of both topics (the reference frame).',
          read_only=True),
    Param('clock_offset_s', 0.0, 'Error of this source\'s clock (s), added to every stamp it '
          'publishes on /adcs/attitude (not to the truth): a step of it is a clock step of '
          'the source, as when its computer\'s clock is corrected. Fault injection '
          '(lct_ff.bench.faults); 0 in operation.', min_value=-1e6, max_value=1e6),
] + LIFECYCLE_PARAMS
# real-time as the chain: its ADCS updates reset the propagator, and in simulation its truth
# stream is the plant the optical head points against (a starved source was seconds late)
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def _validate(values: dict) -> None:
    if values['backend'] not in ADCS_BACKENDS:
        raise LctFfError(f"parameter 'backend' = {values['backend']!r} is not one of "
                         f'{", ".join(sorted(ADCS_BACKENDS))}')
    ratio = values['reference_rate_hz'] / values['adcs_rate_hz']
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise LctFfError(f"parameters 'reference_rate_hz' / 'adcs_rate_hz' = {ratio:g} must be "
                         'an integer (ADCS samples lie on the reference grid)')
    if values['backend'] == 'sim':
        scenario_motion(values['scenario'], values['scenario_file'])
    frame_param_check('reference_frame', values['reference_frame'])


class AdcsSourceNode(ManagedSource):
    """Thin node over an ADCS backend (``poll(now_ns) -> (truth, adcs)``)."""

    NODE_NAME = 'adcs_source'

    @classmethod
    def plugin_params(cls) -> list:
        """Parameters of the registered backends (checked in params files before start-up)."""
        load_plugins()
        return plugin_specs(ADCS_BACKENDS.values())

    BACKENDS = ADCS_BACKENDS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        load_plugins()
        self.params = ParameterSet(self, PARAMS, self._validate, on_change=self._on_change)
        self.pub_truth = self.create_publisher(QuaternionStamped, Topics.TRUTH, STREAM_QOS)
        self.pub_adcs = self.create_publisher(QuaternionStamped, Topics.ADCS, ADCS_QOS)
        self.w_truth = convert.QuaternionStampedWriter(self.params['reference_frame'])
        self.w_adcs = convert.QuaternionStampedWriter(self.params['reference_frame'])
        self.diag = Diagnostics(self, self.lifecycle_status(self._status),
                                hardware_id=self.params['backend'])
        self.max_batch = 0
        self.late_ticks = 0
        self.period_ns = round(1e9 / self.params['reference_rate_hz'])
        self.init_source()            # then configure + activate with autostart

    def _validate(self, values: dict) -> None:
        _validate(values)
        self.check_epoch_change(values)

    def _on_change(self, changed: dict) -> None:
        self.epoch_changed(changed)
        if self.backend is None:
            return
        if 'knowledge_noise_rad' in changed and hasattr(self.backend, 'set_noise'):
            self.backend.set_noise(changed['knowledge_noise_rad'])
        if 'latency_s' in changed and hasattr(self.backend, 'set_latency'):
            self.backend.set_latency(changed['latency_s'])

    def on_tick(self) -> None:
        now = self.now_ns()
        if not self.backend_ready(now):
            return
        truth, adcs = adcs_samples(self.backend.poll(now))
        for t_ns, q in truth:
            self.pub_truth.publish(self.w_truth.fill(t_ns, q))
            self.diag.count(Topics.TRUTH, t_ns)
        offset = int(round(self.params['clock_offset_s'] * 1e9))
        for t_ns, q in adcs:
            self.pub_adcs.publish(self.w_adcs.fill(t_ns + offset, q))
            self.diag.count(Topics.ADCS, t_ns + offset)
        self.max_batch = max(self.max_batch, len(truth))
        if len(truth) > 1:
            self.late_ticks += 1
        self.prepare_backend()             # the next block, off the latency path

    def _status(self):
        values = {'backend': self.params['backend'], 'scenario': self.params['scenario'],
                  'max_samples_per_tick': self.max_batch, 'late_ticks': self.late_ticks}
        return self.source_status(values)


main = main_for(AdcsSourceNode)

if __name__ == '__main__':
    sys.exit(main())
