"""``gyro_driver``: raw gyro rates (rad/s, sensor frame) and the sensor temperature.

Publishes ``/gyro/rate_raw`` (Vector3Stamped, ``rate_hz``: 200 Hz by default, up to 1 kHz) and
``/gyro/temperature`` (sensor_msgs/Temperature, ``temperature_rate_hz``). Every sample carries
its sample time as stamp.

A late timer tick loses nothing: each tick publishes every sample that has become due since the
last one (catch-up), each with its own sample time. The timer is phase-aligned to the sample
grid (ticks fall just after each sample time), so a sample waits ~0.1 ms, not up to a period.

Backends (parameter ``backend``, read-only): ``sim`` applies the IAM-20380 model
(:mod:`lct_ff.sim.gyro_model`) to the true motion of the scenario, on the common epoch
``epoch_ns`` shared with ``adcs_source`` (see :mod:`lct_ff.sim.streams`); the serial
backend (terminal MCU) registers in :data:`lct_ff.nodes.backend_registry.GYRO_BACKENDS`.
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import Temperature

from lct_ff.drivers.iam20380 import SampleValidity
from lct_ff.errors import LctFfError
from lct_ff.nodes.backend_registry import GYRO_BACKENDS, gyro_samples, load_plugins
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, WARN, Diagnostics
from lct_ff.ros.lifecycle import LIFECYCLE_PARAMS, ManagedSource
from lct_ff.ros.node import frame_param_check, plugin_specs
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.qos import STREAM_QOS
from lct_ff.ros.realtime import REALTIME_PARAMS
from lct_ff.ros.runner import main_for
from lct_ff.ros.sources import EPOCH_DESCRIPTION
from lct_ff.ros.timing import hand_off
from lct_ff.ros.topics import Topics
from lct_ff.sim.gyro_model import GyroModelConfig
from lct_ff.sim.scenario import SCENARIOS, scenario_motion
from lct_ff.sim.streams import gyro_model_config

_M = GyroModelConfig()

PARAMS = [
    Param('backend', 'sim', 'Where samples come from: sim (IAM-20380 model on the scenario) '
          'or a registered hardware backend.', read_only=True),
    Param('scenario', 'paper', 'Simulated motion (sim backend); must match adcs_source.',
          choices=SCENARIOS, read_only=True),
    Param('scenario_file', '', 'Scenario YAML file when scenario is file.', read_only=True),
    Param('rate_hz', 200.0, 'Output data rate (Hz).', min_value=10.0, max_value=1000.0,
          read_only=True),
    Param('temperature_rate_hz', 10.0, 'Temperature publication rate (Hz).',
          min_value=0.1, max_value=100.0, read_only=True),
    Param('epoch_ns', 0, EPOCH_DESCRIPTION, min_value=-1, max_value=2 ** 62),
    Param('seed', 1, 'Seed of the simulated sensor noise.', min_value=0,
          max_value=2 ** 31 - 1, read_only=True),
    Param('fine_step_s', 1e-4, 'Fine time step (s) on which the sensor dynamics are '
          'simulated; divides 1/rate_hz.', min_value=1e-6, max_value=0.01, read_only=True),
    Param('block_s', 0.05, 'Simulated samples are generated this far (s) ahead of need '
          '(after a publish, off the latency path; longer blocks cost less per sample).',
          min_value=0.001, max_value=1.0, read_only=True),
    Param('temperature_c', 25.0, 'Simulated die temperature (deg C).', min_value=-40.0,
          max_value=85.0, read_only=True),
    Param('natural_frequency_hz', float(_M.natural_frequency_hz), 'Sense-mode natural '
          'frequency (Hz).', min_value=1.0, max_value=1e5, read_only=True),
    Param('damping', float(_M.damping), 'Sense-mode damping ratio.', min_value=0.01,
          max_value=10.0, read_only=True),
    Param('lowpass_hz', float(_M.lowpass_hz), 'DLPF corner (Hz).', min_value=1.0,
          max_value=1e5, read_only=True),
    Param('noise_psd_dps2_per_hz', float(_M.noise_psd_dps2_per_hz), 'White-noise PSD '
          '((deg/s)^2/Hz); 0 disables noise.', min_value=0.0, max_value=1.0, read_only=True),
    Param('noise_ts_s', float(_M.noise_ts_s), 'Hold time of the band-limited noise (s), a '
          'whole number of sample periods.', min_value=1e-4, max_value=1.0, read_only=True),
    Param('gain_matrix', [float(x) for row in _M.gain_matrix for x in row], 'Eq 1 gain A '
          '(9 floats row-major).', length=9, read_only=True),
    Param('offset_rad_s', [float(x) for x in _M.offset_rad_s], 'Eq 1 offset o (rad/s).',
          length=3, read_only=True),
    Param('offset_temp_coeff_rad_s_per_k', [float(x) for x in _M.offset_temp_coeff_rad_s_per_k],
          'Offset change per kelvin (rad/s/K).', length=3, read_only=True),
    Param('reference_temperature_c', float(_M.reference_temperature_c), 'Temperature of '
          'offset_rad_s (deg C).', min_value=-40.0, max_value=85.0, read_only=True),
    Param('full_scale_dps', int(_M.full_scale_dps), 'Full-scale range (250, 500, 1000, 2000 '
          'deg/s).', min_value=250, max_value=2000, read_only=True),
    Param('quantise', bool(_M.quantise), '16-bit quantisation of the output.', read_only=True),
    Param('saturate', bool(_M.saturate), 'Clip at the full-scale range.', read_only=True),
    Param('dynamics', bool(_M.dynamics), 'Apply the sensor dynamics H(s).', read_only=True),
    Param('frame_id', 'gyro', 'Frame id of the published samples (sensor frame).',
          read_only=True),
    Param('clock_offset_s', 0.0, 'Error of this source\'s clock (s), added to every stamp it '
          'publishes on /gyro/rate_raw (not to the truth): a step of it is a clock step of '
          'the source, as when its computer\'s clock is corrected. Fault injection '
          '(lct_ff.bench.faults); 0 in operation.', min_value=-1e6, max_value=1e6),
    Param('saturation_fraction', 0.99, 'A sample with an axis at or beyond this fraction of '
          'the full-scale range (the configured one, or the frame\'s FS_SEL on the serial '
          'path) is flagged: that axis is published as +-inf (beyond the measurement range, '
          'REP 117), and the estimate built on it is marked invalid downstream.',
          min_value=0.5, max_value=1.0, read_only=True),
    Param('fault_full_scale_s', 0.0, 'Fault injection: the next this many seconds of samples '
          'read the full scale on every axis (a saturated sensor); set at run time, it resets '
          'itself. 0 in operation.', min_value=0.0, max_value=60.0),
] + LIFECYCLE_PARAMS
PARAMS += REALTIME_PARAMS   # thread_priority, lock_memory, cpu_affinity: docs/realtime.md


def _validate(values: dict) -> None:
    if values['backend'] not in GYRO_BACKENDS:
        raise LctFfError(f"parameter 'backend' = {values['backend']!r} is not one of "
                         f'{", ".join(sorted(GYRO_BACKENDS))}')
    if values['backend'] == 'sim':
        scenario_motion(values['scenario'], values['scenario_file'])
        try:
            gyro_model_config(values)
        except LctFfError as exc:
            raise LctFfError(f'gyro model parameters: {exc}') from None
        per = 1.0 / (values['rate_hz'] * values['fine_step_s'])
        if abs(per - round(per)) > 1e-9 * per:
            raise LctFfError(f"parameters 'fine_step_s' and 'rate_hz': the step "
                             f"{values['fine_step_s']:g} s must divide 1/rate_hz")
    frame_param_check('frame_id', values['frame_id'])


class GyroDriverNode(ManagedSource):
    """Thin node over a gyro backend (``poll(now_ns) -> [(t_ns, omega, temperature_c)]``)."""

    NODE_NAME = 'gyro_driver'

    @classmethod
    def plugin_params(cls) -> list:
        """Parameters of the registered backends (checked in params files before start-up)."""
        load_plugins()
        return plugin_specs(GYRO_BACKENDS.values())

    BACKENDS = GYRO_BACKENDS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        load_plugins()
        self._fault_request_s = 0.0
        self.params = ParameterSet(self, PARAMS, self._validate, on_change=self._on_change)
        self.pub_rate = self.create_publisher(Vector3Stamped, Topics.GYRO_RAW, STREAM_QOS)
        self.pub_temp = self.create_publisher(Temperature, Topics.GYRO_TEMPERATURE, 10)
        self.w_rate = convert.Vector3StampedWriter(self.params['frame_id'])
        self.diag = Diagnostics(self, self.lifecycle_status(self._status),
                                hardware_id=self.params['backend'])
        self.max_batch = 0
        self.catchup_ticks = 0
        self.last_temp_ns = None
        self.temp_period_ns = round(1e9 / self.params['temperature_rate_hz'])
        self.period_ns = round(1e9 / self.params['rate_hz'])
        self.validity = SampleValidity(self.params['full_scale_dps'],
                                       self.params['saturation_fraction'])
        self._fault_end_ns = None
        self.init_source()            # then configure + activate with autostart

    def _validate(self, values: dict) -> None:
        _validate(values)
        self.check_epoch_change(values)

    def on_tick(self) -> None:
        now = self.now_ns()
        if not self.backend_ready(now):
            return
        polled = self.backend.poll(now)
        samples = gyro_samples(polled)
        frame = self.params['frame_id']
        offset = int(round(self.params['clock_offset_s'] * 1e9))
        flags = self.validity.flags(polled, samples, self._fault_until(samples))
        for (t_ns, omega, _temp), flagged in zip(samples, flags):
            if flagged is not None:
                omega = flagged                       # the flagged axes are +-inf
            self.pub_rate.publish(self.w_rate.fill(t_ns + offset, omega))
            hand_off()                   # the next node first (ros.timing.hand_off)
            self.diag.count(Topics.GYRO_RAW, t_ns + offset)
        if len(samples) > 1:
            self.catchup_ticks += 1
        self.max_batch = max(self.max_batch, len(samples))
        if samples:
            t_ns, _, temp = samples[-1]
            if temp is not None and (self.last_temp_ns is None
                                     or t_ns - self.last_temp_ns >= self.temp_period_ns):
                self.pub_temp.publish(convert.temperature_msg(t_ns, temp, frame))
                self.last_temp_ns = t_ns
        self.prepare_backend()             # the next block, off the latency path

    def _fault_until(self, samples) -> int | None:
        """The injected full-scale fault (``fault_full_scale_s``): its end stamp while it
        lasts (armed at the first sample after the parameter was set)."""
        if self._fault_request_s > 0 and samples:
            self._fault_end_ns = samples[0][0] + int(self._fault_request_s * 1e9)
            self._fault_request_s = 0.0
        end = self._fault_end_ns
        if end is not None and samples and samples[0][0] >= end:
            self._fault_end_ns = end = None
        return end

    def _on_change(self, changed: dict) -> None:
        self.epoch_changed(changed)
        if changed.get('fault_full_scale_s', 0.0) > 0:
            self._fault_request_s = float(changed['fault_full_scale_s'])

    def _status(self):
        values = {'backend': self.params['backend'], 'catchup_ticks': self.catchup_ticks,
                  'max_samples_per_tick': self.max_batch}
        values.update(self.validity.status())
        level, message, values = self.source_status(values)
        if self.validity.flagged and level == OK:
            level, message = WARN, self.validity.message()
        return level, message, values


main = main_for(GyroDriverNode)

if __name__ == '__main__':
    sys.exit(main())
