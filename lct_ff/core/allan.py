"""Allan deviation of a static gyro recording and the fitted noise terms (IEEE Std 952).

The overlapping Allan deviation ``σ(τ)`` of each axis comes from the ``allantools`` library
(``oadev`` on the rate samples, ``data_type='freq'``). The standard noise terms add in Allan
variance::

    σ²(τ) = 3 Q² / τ²  +  N² / τ  +  (2 ln 2 / π) B²  +  K² τ / 3

(quantisation ``Q``, angle random walk ``N`` with the ``τ^-1/2`` slope, bias instability ``B``
with the flat floor, rate random walk ``K`` with the ``τ^+1/2`` slope). They are fitted per
axis by non-negative least squares on ``σ²`` with each point weighted by its relative
confidence (``√(clusters) / σ²``), which is how the slopes are read off a log-log plot but
uses every ``τ`` at once. ``B`` is the IEEE value (floor / 0.664); ``adev_min`` is the floor
itself, as data sheets quote it.

Input checks: fewer than 100 samples or stamps that do not increase are an error; gaps
(a step more than 1.5 times the median) are a stated warning (the samples are taken as
uniformly spaced at the median period, which biases the long-τ end); a rate more than 5 %
off the nominal one, if given, is a warning too.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from lct_ff.errors import LctFfError

__all__ = ['AllanResult', 'allan_deviation', 'fit_noise_terms', 'MIN_SAMPLES']

MIN_SAMPLES = 100
_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)        # σ_floor = 0.664 B


@dataclass(frozen=True)
class AllanResult:
    """Allan deviation per axis and the fitted terms (rad/s based units).

    Attributes
    ----------
    tau_s : ndarray (T,)
    adev_rad_s : ndarray (T, 3)
    clusters : ndarray (T,)
        Number of overlapping clusters behind each ``τ`` (its confidence).
    sample_rate_hz : float
    n_samples : int
    arw_rad_per_sqrt_s, bias_instability_rad_s, rrw_rad_per_s_sqrt_s, quantisation_rad : 3 lists
        ``N``, ``B`` (IEEE), ``K`` and ``Q`` per axis.
    adev_min_rad_s, tau_min_s : 3 lists
        The measured floor and where it is.
    warnings : list of str
    """

    tau_s: np.ndarray
    adev_rad_s: np.ndarray
    clusters: np.ndarray
    sample_rate_hz: float
    n_samples: int
    arw_rad_per_sqrt_s: list
    bias_instability_rad_s: list
    rrw_rad_per_s_sqrt_s: list
    quantisation_rad: list
    adev_min_rad_s: list
    tau_min_s: list
    warnings: list = field(default_factory=list)

    def model_adev(self, tau_s, axis: int) -> np.ndarray:
        """The fitted ``σ(τ)`` of ``axis`` (rad/s)."""
        t = np.asarray(tau_s, dtype=float)
        q, n = self.quantisation_rad[axis], self.arw_rad_per_sqrt_s[axis]
        b, k = self.bias_instability_rad_s[axis], self.rrw_rad_per_s_sqrt_s[axis]
        return np.sqrt(3 * q * q / t ** 2 + n * n / t + (_FLOOR * b) ** 2 + k * k * t / 3)

    def to_json_dict(self) -> dict:
        return {
            'sample_rate_hz': self.sample_rate_hz, 'n_samples': self.n_samples,
            'duration_s': self.n_samples / self.sample_rate_hz,
            'arw_rad_per_sqrt_s': list(self.arw_rad_per_sqrt_s),
            'bias_instability_rad_s': list(self.bias_instability_rad_s),
            'rrw_rad_per_s_sqrt_s': list(self.rrw_rad_per_s_sqrt_s),
            'quantisation_rad': list(self.quantisation_rad),
            'adev_min_rad_s': list(self.adev_min_rad_s), 'tau_min_s': list(self.tau_min_s),
            'arw_deg_per_sqrt_h': [v * 180 / math.pi * 60 for v in self.arw_rad_per_sqrt_s],
            'bias_instability_deg_h': [v * 180 / math.pi * 3600
                                       for v in self.bias_instability_rad_s],
            'tau_s': self.tau_s.tolist(), 'adev_rad_s': self.adev_rad_s.T.tolist(),
            'warnings': list(self.warnings),
        }

    def yaml_block(self) -> str:
        """Parameters for the gyro model and the calibrator's gate (YAML text).

        ``gyro_model`` holds :class:`lct_ff.sim.gyro_model.GyroModelConfig` fields (the white
        noise PSD is ``N²`` in (deg/s)²/Hz, the largest axis); ``mekf`` the MEKF's noise
        settings; ``gyro_calibrator`` a parameter file block for the online-limited gate
        ``rate_change_threshold_rad_s``: the Allan deviation at 1 s (the ADCS period) of the
        noisiest axis, i.e. the noise of one Eq 3 sample. A rate change below it cannot be
        told from noise; with the paper's 0.02 deg/√s this gives 0.020 deg/s, the value
        ``scripts/study.py sweep_bias_threshold`` chose by sweeping.
        """
        n_dps = max(self.arw_rad_per_sqrt_s) * 180 / math.pi
        b_dps = max(self.bias_instability_rad_s) * 180 / math.pi
        k_dps = max(self.rrw_rad_per_s_sqrt_s) * 180 / math.pi
        gate = max(float(self.model_adev(1.0, a)) for a in range(3))
        return ('# from lct-ff allan: fitted per axis, largest axis used\n'
                'gyro_model:\n'
                f'  noise_psd_dps2_per_hz: {n_dps ** 2:.6g}\n'
                f'  bias_instability_dps: {b_dps:.6g}\n'
                f'  rate_random_walk_dps_per_sqrt_s: {k_dps:.6g}\n'
                'mekf:\n'
                f'  arw_rad_per_sqrt_s: {max(self.arw_rad_per_sqrt_s):.6g}\n'
                f'  bias_instability_rad_s: {max(self.bias_instability_rad_s):.6g}\n'
                f'  rrw_rad_per_s_sqrt_s: {max(self.rrw_rad_per_s_sqrt_s):.6g}\n'
                'gyro_calibrator:\n'
                '  ros__parameters:\n'
                f'    rate_change_threshold_rad_s: {gate:.6g}\n')


def _check(t_s, omega_rad_s, nominal_rate_hz):
    t = np.asarray(t_s, dtype=float)
    w = np.asarray(omega_rad_s, dtype=float)
    if t.ndim != 1 or w.shape != (t.size, 3):
        raise LctFfError(f'need stamps (N,) and rates (N, 3), got {t.shape} and {w.shape}')
    if t.size < MIN_SAMPLES:
        raise LctFfError(f'an Allan deviation needs at least {MIN_SAMPLES} samples, got '
                         f'{t.size}')
    if not np.all(np.isfinite(t)):
        raise LctFfError('stamps must be finite')
    bad = ~np.all(np.isfinite(w), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise LctFfError(f'rates must be finite; sample {i} (t = {t[i]!r} s) is {w[i].tolist()}')
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise LctFfError(f'stamps must increase strictly; sample {i + 1} (t = {t[i + 1]!r} s) '
                         f'does not follow sample {i} (t = {t[i]!r} s)')
    period = float(np.median(dt))
    warnings = []
    gaps = dt > 1.5 * period
    if np.any(gaps):
        j = int(np.argmax(dt))
        warnings.append(f'{int(gaps.sum())} gap(s) in the stamps (largest {dt[j]:.6g} s at '
                        f't = {t[j]:.6g} s, median period {period:.6g} s); the samples are '
                        f'treated as evenly spaced, so the long-tau end is biased')
    rate = 1.0 / period
    if nominal_rate_hz is not None and abs(rate / nominal_rate_hz - 1.0) > 0.05:
        warnings.append(f'median sample rate {rate:.6g} Hz is not the nominal '
                        f'{nominal_rate_hz:g} Hz')
    return w, rate, warnings


def allan_deviation(t_s, omega_rad_s, *, taus='octave', nominal_rate_hz=None,
                    min_clusters: int = 10) -> AllanResult:
    """Overlapping Allan deviation per axis (``allantools.oadev``) and the fitted terms.

    Parameters
    ----------
    t_s : array_like (N,)
        Sample stamps (s), strictly increasing.
    omega_rad_s : array_like (N, 3)
        Rates (rad/s) of a static recording.
    taus : 'octave', 'decade', 'all' or array_like
        The ``τ`` grid, as ``allantools`` takes it.
    nominal_rate_hz : float, optional
        The expected rate; a median rate 5 % off it is a warning.
    min_clusters : int
        ``τ`` with fewer overlapping clusters than this are dropped (too uncertain to fit).
    """
    # lazy: allantools is slow to import; only allan_deviation() needs it
    import allantools
    w, rate, warnings = _check(t_s, omega_rad_s, nominal_rate_hz)
    taus_out, adevs, ns = None, [], None
    for a in range(3):
        tau, dev, _err, n = allantools.oadev(w[:, a], rate=rate, data_type='freq', taus=taus)
        if taus_out is None:
            taus_out, ns = np.asarray(tau, dtype=float), np.asarray(n, dtype=float)
        adevs.append(np.asarray(dev, dtype=float))
    adev = np.column_stack(adevs)
    keep = ns >= min_clusters
    if keep.sum() < 4:
        raise LctFfError(f'only {int(keep.sum())} tau values have {min_clusters} clusters or '
                         f'more: the recording ({w.shape[0]} samples) is too short to fit')
    tau, adev, ns = taus_out[keep], adev[keep], ns[keep]
    fit = [fit_noise_terms(tau, adev[:, a], ns) for a in range(3)]
    i_min = np.argmin(adev, axis=0)
    return AllanResult(tau_s=tau, adev_rad_s=adev, clusters=ns, sample_rate_hz=rate,
                       n_samples=int(w.shape[0]),
                       quantisation_rad=[f[0] for f in fit],
                       arw_rad_per_sqrt_s=[f[1] for f in fit],
                       bias_instability_rad_s=[f[2] for f in fit],
                       rrw_rad_per_s_sqrt_s=[f[3] for f in fit],
                       adev_min_rad_s=[float(adev[i_min[a], a]) for a in range(3)],
                       tau_min_s=[float(tau[i_min[a]]) for a in range(3)],
                       warnings=warnings)


def fit_noise_terms(tau_s, adev, clusters=None) -> tuple[float, float, float, float]:
    """``(Q, N, B, K)`` fitted to one axis's ``σ(τ)`` (see the module docstring).

    Non-negative least squares on ``σ²`` with rows weighted by ``√clusters / σ²_model``,
    iterated: weighting by the *measured* ``σ²`` would favour the points that came out low
    and bias every term down (by ~15 % for ``B`` on a one-hour record).
    """
    # lazy: scipy is slow to import; only fit_noise_terms() needs it
    from scipy.optimize import nnls
    tau = np.asarray(tau_s, dtype=float)
    s2 = np.asarray(adev, dtype=float) ** 2
    conf = np.ones_like(tau) if clusters is None else np.sqrt(np.asarray(clusters, float))
    design = np.column_stack([3.0 / tau ** 2, 1.0 / tau, np.full_like(tau, _FLOOR ** 2),
                              tau / 3.0])
    model = s2
    for _ in range(6):
        wgt = conf / np.maximum(model, 1e-300)
        coef, _ = nnls(design * wgt[:, None], s2 * wgt)
        new = design @ coef
        if np.allclose(new, model, rtol=1e-6, atol=0):
            break
        model = new
    q2, n2, b2, k2 = coef
    return (float(math.sqrt(q2)), float(math.sqrt(n2)), float(math.sqrt(b2)),
            float(math.sqrt(k2)))
