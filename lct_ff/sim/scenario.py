"""Body-rate scenarios ("motions"): the damped sinusoid of Eq 19 and simple reference motions.

A *motion* is anything with a method ``omega_body_rad_s(t_s) -> ndarray (N, 3)`` giving the true
body rate (rad/s, body frame) at the times ``t_s`` (s). It may also offer
``omega_dot_body_rad_s2(t_s)`` (the analytic derivative, rad/s²), which
:func:`lct_ff.sim.truth.integrate_attitude` uses for a fourth-order-exact attitude increment, and
``omega_on_grid(t0_s, dt_s, n)`` (fast rates and derivatives on a uniform grid). Other scenarios
(turntable, bench cases, hold) implement the same :class:`Motion` protocol.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from lct_ff.core.validation import as_times, finite_float
from lct_ff.errors import LctFfError

__all__ = ['SCENARIOS', 'ConstantRate', 'DampedSinusoid', 'Motion', 'acceleration_statistics',
           'motion_from_file', 'scenario_motion']

#: the named scenarios of the source nodes, the emulators and the bench
SCENARIOS = ('paper', 'case1', 'case2', 'hil', 'turntable', 'hold', 'file')


@runtime_checkable
class Motion(Protocol):
    """Anything that gives the true body rate (rad/s, shape (N, 3)) at times ``t_s`` (s)."""

    def omega_body_rad_s(self, t_s) -> np.ndarray:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True)
class DampedSinusoid:
    """Eq 19: ``ω_i(t) = G e^{-d t} sin(f t + Φ_i)`` per body axis ``i``.

    Parameters
    ----------
    amplitude_rad_s : float
        Initial amplitude ``G`` (rad/s); the paper uses 0.2.
    frequency_rad_s : float
        Angular frequency ``f`` (rad/s); the paper uses 0.1.
    phase_rad : tuple of 3 float
        Phases ``Φ`` (rad) of the x, y, z body rates; the paper uses (0, 5, -5).
    damping_per_s : float
        Damping ``d`` (1/s, >= 0); the paper uses 0.01.
    """

    amplitude_rad_s: float = 0.2
    frequency_rad_s: float = 0.1
    phase_rad: tuple = (0.0, 5.0, -5.0)
    damping_per_s: float = 0.01
    _phase: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        amp = finite_float('amplitude_rad_s', self.amplitude_rad_s)
        freq = finite_float('frequency_rad_s', self.frequency_rad_s)
        damp = finite_float('damping_per_s', self.damping_per_s)
        if amp < 0:
            raise LctFfError(f'amplitude_rad_s must be >= 0, got {amp}')
        if freq < 0:
            raise LctFfError(f'frequency_rad_s must be >= 0, got {freq}')
        if damp < 0:
            raise LctFfError(f'damping_per_s must be >= 0 (a decaying motion), got {damp}')
        phase = np.asarray(self.phase_rad, dtype=float) if not isinstance(
            self.phase_rad, str) else np.array([])
        if phase.shape != (3,) or not np.all(np.isfinite(phase)):
            raise LctFfError(f'phase_rad must be 3 finite values (rad), got {self.phase_rad!r}')
        object.__setattr__(self, 'amplitude_rad_s', amp)
        object.__setattr__(self, 'frequency_rad_s', freq)
        object.__setattr__(self, 'damping_per_s', damp)
        object.__setattr__(self, 'phase_rad', tuple(float(p) for p in phase))
        phase.setflags(write=False)
        object.__setattr__(self, '_phase', phase)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        """Eq 19 at times ``t_s`` (s): body rates (rad/s), shape ``(N, 3)``."""
        t = as_times(t_s)[:, None]
        return (self.amplitude_rad_s * np.exp(-self.damping_per_s * t)
                * np.sin(self.frequency_rad_s * t + self._phase))

    def omega_dot_body_rad_s2(self, t_s) -> np.ndarray:
        """Analytic time derivative of Eq 19 (rad/s²), shape ``(N, 3)``."""
        t = as_times(t_s)[:, None]
        arg = self.frequency_rad_s * t + self._phase
        return (self.amplitude_rad_s * np.exp(-self.damping_per_s * t)
                * (self.frequency_rad_s * np.cos(arg) - self.damping_per_s * np.sin(arg)))

    def omega_on_grid(self, t0_s: float, dt_s: float, n: int, *, derivative: bool = False):
        """Eq 19 (and optionally its derivative) on the uniform grid ``t0 + k dt``, k < n.

        The same values as :meth:`omega_body_rad_s` to a few ulp, about ten times faster: the
        grid is split into rows of ``m`` points, and ``sin(a + b)``, ``e^{-d(a+b)}`` are formed
        from per-row and per-column tables by the angle-addition theorem, so no transcendental
        function is evaluated per point.

        Returns
        -------
        omega : ndarray, shape (n, 3)
            Body rates (rad/s).
        omega_dot : ndarray, shape (n, 3)
            Derivative (rad/s²); only when ``derivative`` is true.
        """
        n = int(n)
        if n < 0:
            raise LctFfError(f'n must be >= 0, got {n}')
        m = 512                                            # points per table row
        f, d, g = self.frequency_rad_s, self.damping_per_s, self.amplitude_rad_s
        t_col = np.arange(m, dtype=float) * dt_s
        env_col = np.exp(-d * t_col)
        sb, cb = np.sin(f * t_col), np.cos(f * t_col)
        omega = np.empty((n, 3))
        omega_dot = np.empty((n, 3)) if derivative else None
        rows_per_chunk = 32                     # ~16 k points: temporaries stay in cache
        for k0 in range(0, n, m * rows_per_chunk):
            cnt = min(n - k0, m * rows_per_chunk)
            rows = -(-cnt // m)
            t_row = t0_s + (k0 + np.arange(rows, dtype=float) * m) * dt_s
            env = (g * np.exp(-d * t_row))[:, None] * env_col
            for i in range(3):
                a = f * t_row + self._phase[i]
                sa, ca = np.sin(a)[:, None], np.cos(a)[:, None]
                s = sa * cb
                s += ca * sb                               # sin(a + b)
                w = (env * s).reshape(-1)[:cnt]
                omega[k0:k0 + cnt, i] = w
                if derivative:
                    c = ca * cb
                    c -= sa * sb                           # cos(a + b)
                    c *= f
                    c -= d * s
                    c *= env
                    omega_dot[k0:k0 + cnt, i] = c.reshape(-1)[:cnt]
        if derivative:
            return omega, omega_dot
        return omega

    def to_dict(self) -> dict:
        """The parameters as plain Python values (for JSON / YAML)."""
        return {'amplitude_rad_s': self.amplitude_rad_s,
                'frequency_rad_s': self.frequency_rad_s,
                'phase_rad': list(self.phase_rad),
                'damping_per_s': self.damping_per_s}


@dataclass(frozen=True)
class ConstantRate:
    """A constant body rate (rad/s); ``(0, 0, 0)`` is a hold. Truth has a closed form."""

    rate_rad_s: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        r = np.asarray(self.rate_rad_s, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise LctFfError(f'rate_rad_s must be 3 finite values (rad/s), '
                             f'got {self.rate_rad_s!r}')
        object.__setattr__(self, 'rate_rad_s', tuple(float(x) for x in r))

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = as_times(t_s)
        return np.broadcast_to(np.asarray(self.rate_rad_s), (t.size, 3)).copy()

    def omega_dot_body_rad_s2(self, t_s) -> np.ndarray:
        return np.zeros((as_times(t_s).size, 3))


def acceleration_statistics(motion, t0_s: float, t1_s: float, dt_s: float = 0.005) -> dict:
    """RMS angular acceleration and jerk per axis of ``motion`` over ``[t0_s, t1_s]``.

    From the true rate on a ``dt_s`` grid by central differences (the bench motions have no
    content above 1 Hz, so 5 ms resolves them). ``accel_rms_rad_s2`` and ``jerk_rms_rad_s3``
    are the RMS over the three axes pooled (the rate model's ``q_α`` is the same per axis:
    :func:`lct_ff.core.tuning.angular_accel_psd_for`), ``angular_accel_psd_rad2_s3`` is that
    ``q_α``.
    """
    t0, t1 = finite_float('t0_s', t0_s), finite_float('t1_s', t1_s)
    dt = finite_float('dt_s', dt_s, positive=True)
    if not t1 > t0 + 4 * dt:
        raise LctFfError(f'need t1_s > t0_s + 4 dt_s, got [{t0}, {t1}] with dt_s {dt}')
    # lazy: sim.scenario is loaded by every node (sim.streams); keep core.tuning out of it
    from lct_ff.core.tuning import angular_accel_psd_for
    t = np.arange(t0, t1 + 0.5 * dt, dt)
    w = np.asarray(motion.omega_body_rad_s(t), dtype=float)
    a = np.gradient(w, dt, axis=0)
    j = np.gradient(a, dt, axis=0)
    a_rms, j_rms = float(np.sqrt(np.mean(a * a))), float(np.sqrt(np.mean(j * j)))
    if not (a_rms > 0 and j_rms > 0):
        raise LctFfError(f'the motion has no angular acceleration or jerk over [{t0}, {t1}] s '
                         f'(accel_rms {a_rms}, jerk_rms {j_rms}): set the rate model\'s '
                         f'angular_accel_psd_rad2_s3 directly')
    return {'accel_rms_rad_s2': a_rms, 'jerk_rms_rad_s3': j_rms,
            'angular_accel_psd_rad2_s3': angular_accel_psd_for(a_rms, j_rms)}


def rate_rms_rad_s(motion, t0_s: float, t1_s: float, dt_s: float = 0.005) -> float:
    """RMS body rate per axis (rad/s, three axes pooled) of ``motion`` over ``[t0_s, t1_s]``
    (the harmonic rate model's spread, :func:`lct_ff.core.tuning.harmonic_settings`)."""
    t0, t1 = finite_float('t0_s', t0_s), finite_float('t1_s', t1_s)
    dt = finite_float('dt_s', dt_s, positive=True)
    if not t1 > t0 + dt:
        raise LctFfError(f'need t1_s > t0_s + dt_s, got [{t0}, {t1}] with dt_s {dt}')
    w = np.asarray(motion.omega_body_rad_s(np.arange(t0, t1 + 0.5 * dt, dt)), dtype=float)
    return float(np.sqrt(np.mean(w * w)))


# --------------------------------------------------------------------------------------------
# named scenarios
# --------------------------------------------------------------------------------------------
def scenario_motion(name: str, scenario_file: str = ''):
    """The motion object of a named scenario (or of a scenario YAML file for ``file``)."""
    if name == 'paper':
        return DampedSinusoid()
    if name == 'hold':
        return ConstantRate((0.0, 0.0, 0.0))
    if name == 'turntable':
        # lazy: sim.scenario is loaded by every node (sim.streams); keep sim.turntable out of it
        from lct_ff.sim.turntable import TurntableProfile
        return TurntableProfile()
    if name == 'case1':
        # lazy: lct_ff.sim.cases loads scipy at import; only scenario_motion() needs it
        from lct_ff.sim.cases import SlowSinusoids
        return SlowSinusoids()
    if name == 'case2':
        # the Table 4 case 2 bursts; an hour of them (a node does not know the run length)
        # lazy: lct_ff.sim.cases loads scipy at import; only scenario_motion() needs it
        from lct_ff.sim.cases import BurstManoeuvre
        return BurstManoeuvre(duration_s=3600.0)
    if name == 'hil':
        # the Section IV.C HIL manoeuvres (spot centred at the start); an hour of them
        # lazy: sim.hil_experiment loads the FSM chain and optical head; only hil needs them
        from lct_ff.sim.hil_experiment import HilManoeuvre
        return HilManoeuvre(duration_s=3600.0)
    if name == 'file':
        return motion_from_file(scenario_file)
    raise LctFfError(f'scenario must be one of {", ".join(SCENARIOS)}, got {name!r}')


def motion_from_file(path: str):
    """A motion from a scenario YAML file: ``{type: damped_sinusoid | constant_rate, ...}``.

    ``damped_sinusoid`` takes the :class:`~lct_ff.sim.scenario.DampedSinusoid` fields
    (``amplitude_rad_s``, ``frequency_rad_s``, ``phase_rad``, ``damping_per_s``),
    ``constant_rate`` takes ``rate_rad_s`` (3 floats), ``acquisition_trials`` the fields of
    :class:`lct_ff.sim.acquisition_trials.AcquisitionTrials` (the acquisition Monte-Carlo's
    trials back to back, ``lct-ff bench --acquire`` writes one).
    """
    import yaml  # lazy: only a file scenario needs it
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
    # lazy: every node loads sim.scenario; keep sim.acquisition_trials out of it
    from lct_ff.sim.acquisition_trials import AcquisitionTrials
    kinds = {'damped_sinusoid': DampedSinusoid, 'constant_rate': ConstantRate,
             'acquisition_trials': AcquisitionTrials}
    if kind not in kinds:
        raise LctFfError(f'scenario file {path}: type must be one of {", ".join(kinds)}, '
                         f'got {kind!r}')
    try:
        return kinds[kind](**spec)
    except TypeError as exc:
        raise LctFfError(f'scenario file {path}: {exc}') from None
