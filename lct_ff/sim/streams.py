"""Simulated sample streams: the ``sim`` backends of ``adcs_source`` and ``gyro_driver``.

A backend is the seam between a source node and where its samples come from: an object with
``poll(now_ns) -> samples due at or before now_ns`` and ``close()``. The two here move a
simulated platform through a named scenario (:func:`lct_ff.sim.scenario.scenario_motion`); the
nodes find them (and the hardware backends of :mod:`lct_ff.drivers`) in the registry of
:mod:`lct_ff.nodes.backend_registry`.

Both share the motion through a common epoch: scenario time is
``t = (stamp_ns - epoch_ns) / 1e9`` and sample ``k`` is stamped ``epoch_ns + k * period``, so
the ADCS source's truth grid and the gyro driver's sample grid coincide (the bench passes the
same ``epoch_ns`` to both; run alone, each node takes the current time at start-up).

Samples are generated in short blocks ahead of need (the future of a simulation is known), so a
poll only slices arrays; a late poll returns every sample that has become due (catch-up).
Truth is :func:`lct_ff.sim.truth.integrate_attitude`, the sensor is
:class:`lct_ff.sim.gyro_model.GyroSensor` (imported when a gyro stream is built: it pulls in
``scipy.signal``). No ROS import.
"""
from __future__ import annotations

import numpy as np

from lct_ff.core.quaternion import IDENTITY, quat_from_rotvec, quat_multiply
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.truth import integrate_attitude

__all__ = ['GYRO_MODEL_FIELDS', 'NS_PER_S', 'SimAdcsBackend', 'SimGyroBackend', 'TruthStream',
           'gyro_model_config']

NS_PER_S = 1_000_000_000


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

    def extend_to(self, k_needed: int, keep_from: int | None = None) -> None:
        """Make samples up to index ``k_needed`` (inclusive) available, keeping those from
        ``keep_from`` on (a caller about to read ``[keep_from, k_needed]``).

        Without ``keep_from`` a catch-up of more than a block after a stall could drop the
        first samples it is about to read (the window kept is sized by the extension, which
        starts at the known end, not at the first sample asked for)."""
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
            if keep_from is not None:
                drop = min(drop, max(0, int(keep_from) - self._k0))
            self._q = q_all[drop:]
            self._k0 += drop

    def at(self, k) -> np.ndarray:
        """Truth quaternions (N, 4) at grid indices ``k`` (recent or future ones)."""
        k = np.asarray(k, dtype=np.int64)
        if k.size == 0:
            return np.zeros((0, 4))
        self.extend_to(int(k.max()), keep_from=int(k.min()))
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
            # a running backend resumed: updates sampled before now are not released late
            self._pending_adcs = [a for a in self._pending_adcs if a[0] >= now_ns]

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
            self.truth.extend_to(self.next_truth_k + self.truth.block,
                                 keep_from=self.next_truth_k)

    def next_due_ns(self) -> int:
        """Stamp of the next sample this backend will release."""
        t_truth = self.epoch_ns + self.next_truth_k * self.ref_period_ns
        if self._pending_adcs:
            return min(t_truth, self._pending_adcs[0][0] + self.latency_ns)
        return t_truth

    def close(self) -> None:
        pass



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
    # lazy: only a simulated gyro needs sim.gyro_model; every node loads this module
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
        # lazy: only a simulated gyro needs sim.gyro_model; every node loads this module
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
        """Release only samples after ``now_ns``, the sensor model starting there too.

        A driver (re)started after the epoch resumes from now: the model's filters start in
        their steady state for the true rate at that time (as a sensor that has been running)
        with new noise, instead of re-running the model from the epoch (1.1 s of CPU after a
        10-minute run, growing with the run). The motion, a function of scenario time, is the
        same as for an uninterrupted driver.
        """
        if now_ns > self.epoch_ns:
            self.next_n = int((now_ns - self.epoch_ns) // self.period_ns + 1)
            if self._k_fine == 0:
                self._k_fine = self.next_n * self.fine_per_sample
            # a running backend resumed (a re-activated driver): the block generated ahead
            # before the pause is in the past now
            keep = self._t_ns >= self.epoch_ns + self.next_n * self.period_ns
            self._t_ns, self._omega = self._t_ns[keep], self._omega[keep]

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
