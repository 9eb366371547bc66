"""Simulation backends of ``adcs_source`` and ``gyro_driver``, and the bench's offline twin.

A backend is the seam between a source node and where its samples come from: an object with
``poll(now_ns) -> samples due at or before now_ns`` and ``close()``. The ``sim`` backends here
move a simulated platform through a scenario of :mod:`lct_ff.sim`; hardware backends (serial
MCU, hexapod TCP) register under another name with :func:`register_backend` and the nodes need
no change.

Both sim backends share the motion through a common epoch: scenario time is
``t = (stamp_ns - epoch_ns) / 1e9`` and sample ``k`` is stamped ``epoch_ns + k * period``, so
the ADCS source's truth grid and the gyro driver's sample grid coincide (the bench passes the
same ``epoch_ns`` to both; run alone, each node takes the current time at start-up).

Samples are generated in short blocks ahead of need (the future of a simulation is known), so a
poll only slices arrays; a late poll returns every sample that has become due (catch-up).
No mathematics lives here: truth is :func:`lct_ff.sim.truth.integrate_attitude`, the sensor is
:class:`lct_ff.sim.gyro_model.GyroSensor`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from lct_ff.core.quaternion import IDENTITY, quat_from_rotvec, quat_multiply
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import ConstantRate, DampedSinusoid
from lct_ff.sim.truth import integrate_attitude

NS_PER_S = 1_000_000_000
SCENARIOS = ('paper', 'case1', 'case2', 'turntable', 'hold', 'file')

#: backend registries: name -> factory(node, params: dict, epoch_ns: int) -> backend. The
#: factory may declare further parameters on ``node`` (device path, baud rate, ...).
ADCS_BACKENDS: dict = {}
GYRO_BACKENDS: dict = {}
#: modules imported (when present) before a node looks a backend up; a driver module registers
#: its backends there with :func:`register_backend` (and FSM outputs with
#: :func:`lct_ff.nodes.fsm_commander.register_output`)
PLUGIN_MODULES = ('lct_ff.drivers.node_backends',)


def register_backend(kind: str, name: str, factory) -> None:
    """Register ``factory(node, params, epoch_ns)`` as backend ``name`` of 'adcs' / 'gyro'."""
    {'adcs': ADCS_BACKENDS, 'gyro': GYRO_BACKENDS}[kind][name] = factory


def load_plugins() -> None:
    """Import the driver modules that register hardware backends (missing ones are skipped)."""
    import importlib
    for name in PLUGIN_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise


def adcs_samples(polled) -> tuple[list, list]:
    """An ADCS backend's poll result as ``(truth, adcs)`` lists of ``(t_ns, q)``.

    Accepts the sim form (that pair already) or a list of readings with ``t_s``, ``q`` and
    ``is_adcs`` (hardware backends: every reading is truth, ``is_adcs`` ones also ADCS).
    """
    if isinstance(polled, tuple):
        return polled
    truth, adcs = [], []
    for r in polled:
        s = (round(r.t_s * NS_PER_S), np.asarray(r.q, float))
        truth.append(s)
        if r.is_adcs:
            adcs.append(s)
    return truth, adcs


def gyro_samples(polled) -> list:
    """A gyro backend's poll result as ``[(t_ns, omega_sensor_rad_s, temperature_c), ...]``.

    Accepts those tuples or readings with ``t_s``, ``omega_sensor_rad_s``, ``temperature_c``.
    """
    out = []
    for r in polled:
        if isinstance(r, tuple):
            out.append(r)
        else:
            out.append((round(r.t_s * NS_PER_S), np.asarray(r.omega_sensor_rad_s, float),
                        getattr(r, 'temperature_c', None)))
    return out


# --------------------------------------------------------------------------------------------
# scenarios
# --------------------------------------------------------------------------------------------
def scenario_motion(name: str, scenario_file: str = ''):
    """The motion object of a named scenario (or of a scenario YAML file for ``file``)."""
    if name == 'paper':
        return DampedSinusoid()
    if name == 'hold':
        return ConstantRate((0.0, 0.0, 0.0))
    if name == 'turntable':
        from lct_ff.sim.turntable import TurntableProfile
        return TurntableProfile()
    if name == 'case1':
        from lct_ff.sim.cases import SlowSinusoids
        return SlowSinusoids()
    if name == 'case2':
        # the Table 4 case 2 bursts; an hour of them (a node does not know the run length)
        from lct_ff.sim.cases import BurstManoeuvre
        return BurstManoeuvre(duration_s=3600.0)
    if name == 'file':
        return motion_from_file(scenario_file)
    raise LctFfError(f'scenario must be one of {", ".join(SCENARIOS)}, got {name!r}')


def motion_from_file(path: str):
    """A motion from a scenario YAML file: ``{type: damped_sinusoid | constant_rate, ...}``.

    ``damped_sinusoid`` takes the :class:`~lct_ff.sim.scenario.DampedSinusoid` fields
    (``amplitude_rad_s``, ``frequency_rad_s``, ``phase_rad``, ``damping_per_s``),
    ``constant_rate`` takes ``rate_rad_s`` (3 floats).
    """
    p = Path(path)
    if not path or not p.is_file():
        raise LctFfError(f'parameter scenario_file: {path!r} is not a readable file')
    try:
        spec = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise LctFfError(f'parameter scenario_file: {path} is not valid YAML: {exc}') from None
    if not isinstance(spec, dict):
        raise LctFfError(f'parameter scenario_file: {path} must hold a mapping')
    spec = dict(spec)
    kind = spec.pop('type', None)
    kinds = {'damped_sinusoid': DampedSinusoid, 'constant_rate': ConstantRate}
    if kind not in kinds:
        raise LctFfError(f'scenario file {path}: type must be one of {", ".join(kinds)}, '
                         f'got {kind!r}')
    try:
        return kinds[kind](**spec)
    except TypeError as exc:
        raise LctFfError(f'scenario file {path}: {exc}') from None


# --------------------------------------------------------------------------------------------
# truth in blocks
# --------------------------------------------------------------------------------------------
class TruthStream:
    """Exact truth of ``motion`` on the grid ``k * period`` (scenario time), block by block.

    Blocks of ``block`` samples are integrated from the last known attitude; the most recent
    ``2 * block`` samples stay available to :meth:`at`.
    """

    def __init__(self, motion, period_ns: int, q0=IDENTITY, block: int = 64):
        self.motion = motion
        self.period_s = int(period_ns) / NS_PER_S
        self.block = int(block)
        self._k0 = 0                                   # index of self._q[0]
        self._q = np.asarray(q0, float)[None, :].copy()

    @property
    def k_end(self) -> int:
        """Samples ``[k0, k_end)`` are known."""
        return self._k0 + len(self._q)

    def extend_to(self, k_needed: int) -> None:
        """Make samples up to index ``k_needed`` (inclusive) available."""
        while self.k_end <= k_needed:
            n = max(self.block, k_needed + 1 - self.k_end)
            k = np.arange(self.k_end - 1, self.k_end + n)
            t_s = k * self.period_s
            w = np.asarray(self.motion.omega_body_rad_s(t_s), float)
            wd = (np.asarray(self.motion.omega_dot_body_rad_s2(t_s), float)
                  if hasattr(self.motion, 'omega_dot_body_rad_s2') else None)
            q = integrate_attitude(t_s, w, self._q[-1], wd)
            q_all = np.concatenate([self._q, q[1:]])
            drop = max(0, len(q_all) - 2 * max(self.block, n))
            self._q = q_all[drop:]
            self._k0 += drop

    def at(self, k) -> np.ndarray:
        """Truth quaternions (N, 4) at grid indices ``k`` (recent or future ones)."""
        k = np.asarray(k, dtype=np.int64)
        if k.size == 0:
            return np.zeros((0, 4))
        self.extend_to(int(k.max()))
        if k.min() < self._k0:
            raise LctFfError(f'truth index {int(k.min())} is no longer kept '
                             f'(oldest {self._k0})')
        return self._q[k - self._k0]


class SimAdcsBackend:
    """Simulated platform for ``adcs_source``: truth at the reference rate, ADCS at 1 Hz.

    ``poll(now_ns)`` returns ``(truth, adcs)``, lists of ``(stamp_ns, q)`` due at ``now_ns``:
    truth samples whose stamp is <= now, and ADCS samples whose stamp + latency is <= now
    (stamped with their sample time). ADCS knowledge noise is a random small rotation
    (per-axis standard deviation ``knowledge_noise_rad``) applied to the truth, seeded.
    """

    def __init__(self, params: dict, epoch_ns: int):
        self.epoch_ns = int(epoch_ns)
        self.ref_period_ns = round(NS_PER_S / params['reference_rate_hz'])
        self.adcs_every = round(params['reference_rate_hz'] / params['adcs_rate_hz'])
        self.latency_ns = round(params['latency_s'] * NS_PER_S)
        self.noise_rad = float(params['knowledge_noise_rad'])
        self.rng = np.random.default_rng(params['seed'])
        self.truth = TruthStream(scenario_motion(params['scenario'], params['scenario_file']),
                                 self.ref_period_ns, block=max(8, self.adcs_every // 4))
        self.next_truth_k = 0
        self.next_adcs_j = 0
        self._pending_adcs: list[tuple[int, np.ndarray]] = []

    def set_noise(self, noise_rad: float) -> None:
        self.noise_rad = float(noise_rad)

    def set_latency(self, latency_s: float) -> None:
        self.latency_ns = round(latency_s * NS_PER_S)

    def start_at(self, now_ns: int) -> None:
        """Skip samples already in the past (a source (re)started after the epoch)."""
        if now_ns > self.epoch_ns:
            k = (now_ns - self.epoch_ns) // self.ref_period_ns + 1
            self.next_truth_k = int(k)
            self.next_adcs_j = int(-(-k // self.adcs_every))

    def poll(self, now_ns: int):
        if now_ns < self.epoch_ns:
            return [], []
        k_last = (now_ns - self.epoch_ns) // self.ref_period_ns
        truth = []
        if k_last >= self.next_truth_k:
            k = np.arange(self.next_truth_k, k_last + 1)
            q = self.truth.at(k)
            truth = [(self.epoch_ns + int(kk) * self.ref_period_ns, qq) for kk, qq in zip(k, q)]
            self.next_truth_k = int(k_last) + 1
            # ADCS samples are truth samples on every adcs_every-th grid point
            while self.next_adcs_j * self.adcs_every <= k_last:
                kk = self.next_adcs_j * self.adcs_every
                q_adcs = self.truth.at([kk])[0]
                if self.noise_rad > 0:
                    noise = self.rng.normal(0.0, self.noise_rad, 3)
                    # knowledge error: a small rotation of the body frame (Markley product)
                    q_adcs = quat_multiply(quat_from_rotvec(noise), q_adcs)
                self._pending_adcs.append((self.epoch_ns + kk * self.ref_period_ns, q_adcs))
                self.next_adcs_j += 1
        adcs = [s for s in self._pending_adcs if s[0] + self.latency_ns <= now_ns]
        if adcs:
            self._pending_adcs = self._pending_adcs[len(adcs):]
        return truth, adcs

    def prepare(self) -> None:
        """Integrate the next block of truth ahead of need (after publishing, off the hot
        path; and once at start-up)."""
        if self.truth.k_end <= self.next_truth_k + self.truth.block // 2:
            self.truth.extend_to(self.next_truth_k + self.truth.block)

    def next_due_ns(self) -> int:
        """Stamp of the next sample this backend will release."""
        t_truth = self.epoch_ns + self.next_truth_k * self.ref_period_ns
        if self._pending_adcs:
            return min(t_truth, self._pending_adcs[0][0] + self.latency_ns)
        return t_truth

    def close(self) -> None:
        pass


ADCS_BACKENDS['sim'] = lambda node, params, epoch_ns: SimAdcsBackend(params, epoch_ns)


# --------------------------------------------------------------------------------------------
# gyro
# --------------------------------------------------------------------------------------------
#: GyroModelConfig fields exposed as gyro_driver parameters (same names)
GYRO_MODEL_FIELDS = ('natural_frequency_hz', 'damping', 'lowpass_hz', 'noise_psd_dps2_per_hz',
                     'noise_ts_s', 'gain_matrix', 'offset_rad_s',
                     'offset_temp_coeff_rad_s_per_k', 'reference_temperature_c',
                     'full_scale_dps', 'quantise', 'saturate', 'dynamics')


def gyro_model_config(params: dict):
    """:class:`lct_ff.sim.gyro_model.GyroModelConfig` from gyro_driver parameters."""
    from lct_ff.sim.gyro_model import GyroModelConfig
    kw = {f: params[f] for f in GYRO_MODEL_FIELDS if f in params}
    if 'gain_matrix' in kw:
        g = np.asarray(kw['gain_matrix'], float)
        if g.size != 9:
            raise LctFfError(f"parameter 'gain_matrix' must have 9 elements, got {g.size}")
        kw['gain_matrix'] = g.reshape(3, 3)
    return GyroModelConfig(sample_rate_hz=params['rate_hz'], **kw)


class SimGyroBackend:
    """Simulated IAM-20380 for ``gyro_driver``: the sensor model on the scenario's true rate.

    The true body rate is evaluated on the fine grid ``k * fine_step_s`` of scenario time and
    fed to :class:`lct_ff.sim.gyro_model.GyroSensor` block by block (the chunked stream equals
    the batch :func:`~lct_ff.sim.gyro_model.simulate_gyro` of the same seed exactly); sample
    ``n`` is stamped ``epoch_ns + n / rate_hz``. ``poll(now_ns)`` returns every sample due at
    ``now_ns`` as ``(stamp_ns, omega_sensor_rad_s (3,), temperature_c)``.
    """

    def __init__(self, params: dict, epoch_ns: int):
        from lct_ff.sim.gyro_model import GyroSensor
        self.epoch_ns = int(epoch_ns)
        self.rate_hz = float(params['rate_hz'])
        self.period_ns = round(NS_PER_S / self.rate_hz)
        self.fine_step_s = float(params['fine_step_s'])
        per = 1.0 / (self.rate_hz * self.fine_step_s)
        if abs(per - round(per)) > 1e-9 * per:
            raise LctFfError(f"parameters 'fine_step_s' ({self.fine_step_s:g} s) must divide "
                             f"the sample period 1/rate_hz ({1.0 / self.rate_hz:g} s)")
        self.fine_per_sample = int(round(per))
        self.temperature_c = float(params['temperature_c'])
        self.motion = scenario_motion(params['scenario'], params['scenario_file'])
        self.sensor = GyroSensor(gyro_model_config(params), np.random.default_rng(params['seed']))
        self.block_samples = max(1, int(params.get('block_s', 0.02) * self.rate_hz))
        self._k_fine = 0                   # next fine-grid index to feed
        self._t_ns = np.zeros(0, dtype=np.int64)
        self._omega = np.zeros((0, 3))
        self.next_n = 0                    # next sample index to release

    def start_at(self, now_ns: int) -> None:
        """Release only samples after ``now_ns`` (the model still runs from the epoch)."""
        if now_ns > self.epoch_ns:
            self.next_n = int((now_ns - self.epoch_ns) // self.period_ns + 1)

    def _generate(self, n_until: int) -> None:
        """Run the model until sample ``n_until`` (inclusive) has been produced."""
        have = (self._k_fine - 1) // self.fine_per_sample if self._k_fine else -1
        while have < n_until:
            n_new = max(self.block_samples, n_until - have)
            k_end = (have + n_new) * self.fine_per_sample + 1   # through that sample
            k = np.arange(self._k_fine, k_end)
            t_s = k * self.fine_step_s
            if hasattr(self.motion, 'omega_on_grid'):
                w = self.motion.omega_on_grid(float(t_s[0]), self.fine_step_s, k.size)
            else:
                w = self.motion.omega_body_rad_s(t_s)
            t_samp, omega = self.sensor.step(t_s, w, self.temperature_c)
            n = np.rint(t_samp * self.rate_hz).astype(np.int64)
            keep = n >= self.next_n
            self._t_ns = np.concatenate([self._t_ns, self.epoch_ns + n[keep] * self.period_ns])
            self._omega = np.concatenate([self._omega, omega[keep]])
            self._k_fine = k_end
            have = (self._k_fine - 1) // self.fine_per_sample

    def poll(self, now_ns: int) -> list:
        if now_ns < self.epoch_ns:
            return []
        n_last = (now_ns - self.epoch_ns) // self.period_ns
        if n_last < self.next_n:
            return []
        self._generate(int(n_last))
        due = int(np.searchsorted(self._t_ns, self.epoch_ns + n_last * self.period_ns,
                                  side='right'))
        out = [(int(t), w, self.temperature_c)
               for t, w in zip(self._t_ns[:due], self._omega[:due])]
        self._t_ns, self._omega = self._t_ns[due:], self._omega[due:]
        self.next_n = int(n_last) + 1
        return out

    def prepare(self) -> None:
        """Generate the next block ahead of need (call after publishing, off the hot path)."""
        if self._t_ns.size < self.block_samples // 2 + 1:
            self._generate(self.next_n + self._t_ns.size + self.block_samples)

    def close(self) -> None:
        pass


GYRO_BACKENDS['sim'] = lambda node, params, epoch_ns: SimGyroBackend(params, epoch_ns)


# --------------------------------------------------------------------------------------------
# the offline twin of the simulated bench
# --------------------------------------------------------------------------------------------
def offline_pipeline(params: dict, window_s) -> dict:
    """The bench graph of ``params`` (``{node: {param: value}}``) simulated offline in batch.

    Same scenario, seed and rates as the nodes, through the batch forms of the same core:
    truth (:func:`lct_ff.sim.truth.truth_from_motion` on the reference grid), gyro
    (:func:`lct_ff.sim.gyro_model.simulate_gyro`, the batch twin of the driver's stream),
    static calibration (Eq 2), online bias (:func:`lct_ff.core.online_bias.estimate_bias_batch`,
    Eq 3), propagation reset at every ADCS sample
    (:func:`lct_ff.core.propagation.quaternion_propagation_batch` or
    :func:`~lct_ff.core.propagation.linear_extrapolation_batch`). Returns the RMSE of the
    pointing error α (deg, Eq 21-22) at the gyro sample times within ``window_s = [t0, t1]``
    (s from the epoch).
    """
    from lct_ff.core.calibration import StaticCalibration
    from lct_ff.core.online_bias import OnlineBiasConfig, estimate_bias_batch
    from lct_ff.core.propagation import linear_extrapolation_batch, quaternion_propagation_batch
    from lct_ff.core.quaternion import pointing_error_angle
    from lct_ff.sim.gyro_model import simulate_gyro
    from lct_ff.sim.truth import truth_from_motion

    src, gyro = params['adcs_source'], params['gyro_driver']
    cal, prop = params['gyro_calibrator'], params['attitude_propagator']
    if src['scenario'] != gyro['scenario']:
        raise LctFfError(f"adcs_source scenario {src['scenario']!r} differs from gyro_driver "
                         f"scenario {gyro['scenario']!r}")
    note = ('ADCS knowledge noise / latency are not reproduced offline'
            if src.get('knowledge_noise_rad', 0.0) or src.get('latency_s', 0.0) else '')
    motion = scenario_motion(gyro['scenario'], gyro.get('scenario_file', ''))
    t_end = float(window_s[1]) + 1.0
    ref_dt = 1.0 / float(src['reference_rate_hz'])
    truth = truth_from_motion(motion, t_end, ref_dt)
    every = round(float(src['reference_rate_hz']) / float(src['adcs_rate_hz']))
    t_adcs, q_adcs = truth.t_s[::every], truth.q[::every]
    # the driver's fine grid, in one batch
    fine = float(gyro.get('fine_step_s', 1e-4))
    n_fine = int(round(t_end / fine)) + 1
    t_fine = np.arange(n_fine) * fine
    w_true = (motion.omega_on_grid(0.0, fine, n_fine) if hasattr(motion, 'omega_on_grid')
              else motion.omega_body_rad_s(t_fine))
    t_g, w_raw = simulate_gyro(t_fine, w_true, gyro_model_config(gyro),
                               np.random.default_rng(gyro['seed']),
                               gyro.get('temperature_c', 25.0))
    static = StaticCalibration(np.reshape(cal.get('static_c', np.eye(3).ravel()), (3, 3)),
                               np.asarray(cal.get('static_b_rad_s', np.zeros(3)), float))
    w_cal = static.apply(w_raw)
    d = OnlineBiasConfig()
    track = estimate_bias_batch(t_g, w_cal, t_adcs, q_adcs, OnlineBiasConfig(
        mode=cal.get('mode', d.mode), window_updates=cal.get('window_updates',
                                                               d.window_updates),
        rate_change_threshold_rad_s=cal.get('rate_change_threshold_rad_s',
                                            d.rate_change_threshold_rad_s),
        max_gap_s=cal.get('max_gap_s', d.max_gap_s),
        max_interval_s=cal.get('max_interval_s', d.max_interval_s)))
    w_body = w_cal + track.bias_at(t_g)                       # Eq 3: the bias is added
    method = prop.get('method', 'quaternion')
    if method == 'quaternion':
        q_out = quaternion_propagation_batch(t_adcs, q_adcs, t_g, w_body)
    else:
        q_out = linear_extrapolation_batch(t_adcs, q_adcs, t_g)
    k = np.rint(t_g / ref_dt).astype(np.int64)
    sel = (t_g >= window_s[0] - 1e-9) & (t_g <= window_s[1] + 1e-9) & ~np.isnan(q_out[:, 0])
    alpha = pointing_error_angle(q_out[sel], truth.q[k[sel]])
    return {'rmse_alpha_deg': float(np.degrees(np.sqrt(np.mean(alpha ** 2)))),
            'samples': int(sel.sum()), 'method': method, 'note': note,
            'bias_updates_accepted': int(np.sum(track.accepted)),
            # the estimates themselves, for a per-sample comparison (stamps from the epoch)
            't_ns': np.rint(t_g[sel] * NS_PER_S).astype(np.int64), 'q': q_out[sel]}
