"""Spectral identification of a gyro record: its lines (with a significance test) and its
motion statistics.

Why a module of its own: finding what a rate record contains (which sinusoids, how strong,
how fast the rate changes) is signal analysis on arrays, used by the filter's online retune,
by the offline ``lct-ff calibrate estimator`` and by the ``auto`` choice; none of it is
filter arithmetic. Everything here takes only the recorded samples and their interval, never
a description of the motion.

The significance test (:func:`significant_lines`): for a stationary Gaussian rate of smooth
spectrum ``S(f)`` (white gyro noise, a random-walk or Gauss-Markov rate), each bin of a
Hann-windowed periodogram is ``S(f) E`` with ``E`` exponential of mean 1, so the ratio of a
bin to the local mean of its neighbours exceeds ``x`` with probability ``e^{-x}``. A line is
accepted only where that ratio beats a threshold set for a false-alarm probability ``α`` of
the whole search (``N`` candidate peaks, Bonferroni), so a record without a sinusoid yields no
line in all but ``α`` of the windows. The local mean is the median of the bins on either side
(the larger of the two halves, :func:`_background`) divided by ``ln 2`` (the median of an
exponential): a line, a few bins wide, does not move it. That estimate is itself noisy, so
the exponential tail becomes ``(1 + x/ν)^(−ν)`` (:func:`line_threshold`);
checked on white noise and on a Gauss-Markov rate in the tests.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

__all__ = ['BACKGROUND_HALF_WIDTH_BINS', 'DEFAULT_FALSE_ALARM', 'LineSearch', 'MotionStatistics',
           'motion_statistics', 'line_threshold', 'significant_lines', 'spectral_lines']

#: bins (natural) of each half of the background estimate
BACKGROUND_HALF_WIDTH_BINS = 12
#: false-alarm probability of one whole line search (all bins, one axis)
DEFAULT_FALSE_ALARM = 1e-2
#: effective degrees of freedom of the background estimate (the larger of two medians of k
#: exponentials): measured on white noise, 400 records of 32 s at 200 Hz, where the 99 % and
#: 99.9 % quantiles of the largest ratio (12.9 and 17.2) are those of ν = 1.6 k (13.2, 17.8)
BACKGROUND_DOF = 1.6 * BACKGROUND_HALF_WIDTH_BINS
#: candidate peaks per natural bin: the zero-padded spectrum's maximum falls between bins
OVERSAMPLING_FACTOR = 2.0


def line_threshold(n_bins: int, false_alarm: float) -> float:
    """The ratio a peak must beat so that a line-free record of ``n_bins`` natural bins
    yields a line with probability ``false_alarm``: with an exponential bin over a background
    estimate of ``ν`` degrees of freedom, ``P(ratio > x) = (1 + x/ν)^(−ν)``; over ``N``
    candidates (natural bins × :data:`OVERSAMPLING_FACTOR`), ``x = ν ((N/α)^{1/ν} − 1)``."""
    nu = BACKGROUND_DOF
    n = OVERSAMPLING_FACTOR * max(1, int(n_bins))
    return nu * ((n / false_alarm) ** (1.0 / nu) - 1.0)


def _decimate(y: np.ndarray, dt_s: float, top_hz: float):
    """Block means down to about ten samples per period of ``top_hz`` (the lines lie far below
    that Nyquist limit); returns the decimated record and its interval."""
    dec = max(1, int(1.0 / (10.0 * top_hz * dt_s)))
    m = (y.shape[0] // dec) * dec
    yd = y[y.shape[0] - m:].reshape(m // dec, dec, y.shape[1]).mean(axis=1)
    return yd, dt_s * dec


def _padded_spectrum(yd: np.ndarray, dtd: float, pad: int):
    n = yd.shape[0]
    nfft = int(n * pad)
    spec = np.abs(np.fft.rfft((yd - yd.mean(axis=0)) * np.hanning(n)[:, None], nfft,
                              axis=0)) ** 2
    return np.fft.rfftfreq(nfft, dtd), spec


def _refine(f: np.ndarray, spec: np.ndarray, g: int) -> float:
    """Parabolic interpolation of the log spectrum around bin ``g``."""
    d = 0.0
    if 0 < g < f.size - 1:
        lm, mid, hm = np.log(spec[g - 1:g + 2] + 1e-300)
        curv = lm - 2.0 * mid + hm
        if curv < 0:
            d = min(1.0, max(-1.0, 0.5 * (lm - hm) / curv))
    return float(f[g] + d * (f[1] - f[0]))


def spectral_lines(y, dt_s: float, band_hz, window_s: float) -> np.ndarray:
    """The two strongest lines (Hz) per column of ``y`` (M, 3) inside ``band_hz``, whether or
    not they are significant (see :func:`significant_lines` for the tested search).

    Block means down to about ten samples per period of the band's top, then a Hann-windowed
    periodogram zero-padded to bins of ~0.002 Hz, parabolic interpolation of the log peak; the
    second line is the strongest one at least ``1.5 / window_s`` from the first. Returns shape
    (3, 2).
    """
    y = np.asarray(y, dtype=float)
    lo, hi = band_hz
    yd, dtd = _decimate(y, dt_s, hi)
    n = yd.shape[0]
    nfft = 1 << int(math.ceil(math.log2(max(4 * n, 1.0 / (0.002 * dtd)))))
    f, spec = _padded_spectrum(yd, dtd, nfft / n)
    inband = np.nonzero((f >= lo) & (f <= hi))[0]
    out = np.empty((y.shape[1], 2))
    sep = 1.5 / window_s
    for a in range(y.shape[1]):
        p = spec[inband, a].copy()
        for j in range(2):
            g = int(inband[int(np.argmax(p))])
            out[a, j] = _refine(f, spec[:, a], g)
            p[np.abs(f[inband] - out[a, j]) < sep] = -np.inf
            if not np.any(np.isfinite(p)):          # a band narrower than the separation
                p = spec[inband, a].copy()
    return out


@dataclass(frozen=True)
class LineSearch:
    """Result of :func:`significant_lines`.

    Attributes
    ----------
    frequencies_hz : ndarray (3, max_lines)
        The accepted lines per axis, strongest first; NaN where no (further) line passed.
    ratio : ndarray (3, max_lines)
        Each candidate's peak over its local background mean (the test statistic).
    threshold : float
        The ratio a line had to beat (:func:`line_threshold`).
    candidates_hz : ndarray (3, max_lines)
        The peaks tested, accepted or not (NaN where the search stopped), so that a caller
        may keep a line it already follows at a lower ratio (hysteresis).
    band_hz : (float, float)
        The band searched.
    """

    frequencies_hz: np.ndarray
    ratio: np.ndarray
    threshold: float
    band_hz: tuple
    candidates_hz: np.ndarray = None

    @property
    def counts(self) -> np.ndarray:
        """Accepted lines per axis (3,)."""
        return np.sum(np.isfinite(self.frequencies_hz), axis=1)

    @property
    def any(self) -> bool:
        return bool(np.any(np.isfinite(self.frequencies_hz)))


def _background(nat: np.ndarray) -> np.ndarray:
    """Local background mean of each natural bin: the larger of the medians of the
    :data:`BACKGROUND_HALF_WIDTH_BINS` bins on its left and on its right (one guard bin each
    side, where a line's Hann leakage falls), over ``ln 2``. The larger half keeps a sloping
    spectrum (a random-walk rate's) from passing for a line: on a slope one half lies above
    the bin's own level."""
    k = BACKGROUND_HALF_WIDTH_BINS
    m = nat.shape[0]
    out = np.full_like(nat, np.inf)
    if m >= k + 2:
        med = np.median(np.lib.stride_tricks.sliding_window_view(nat, k, axis=0), axis=-1)
        # med[j] = median of nat[j:j + k]; left of i: start i - 1 - k (>= 1), right: i + 2
        i = np.arange(m)
        right = np.where((i + 2 + k <= m)[:, None], med[np.minimum(i + 2, med.shape[0] - 1)],
                         -np.inf)
        left = np.where((i - 1 - k >= 1)[:, None], med[np.clip(i - 1 - k, 0, None)], -np.inf)
        out = np.maximum(left, right)
    for i in range(m):                 # the edges: whatever part of a half is there (>= 3 bins)
        if i - 1 - k >= 1 and i + 2 + k <= m:
            continue
        left = nat[max(1, i - 1 - k):max(1, i - 1)]
        right = nat[i + 2:i + 2 + k]
        parts = [np.median(x, axis=0) for x in (left, right) if x.shape[0] >= 3]
        out[i] = np.max(parts, axis=0) if parts else np.inf
    return out / math.log(2.0)


def significant_lines(y, dt_s: float, band_hz, *, max_lines: int = 2,
                      false_alarm: float = DEFAULT_FALSE_ALARM) -> LineSearch:
    """The lines of each column of ``y`` (M, 3) inside ``band_hz`` that pass the test of the
    module docstring (at most ``max_lines`` per axis, each at least two natural bins from the
    ones before).

    Parameters
    ----------
    y : (M, 3) rates (rad/s) on a uniform grid of interval ``dt_s`` (s).
    band_hz : (low, high) searched (Hz); the low edge is raised to two natural bins.
    false_alarm : probability that a record without lines yields one (per axis).
    """
    y = np.asarray(y, dtype=float)
    dt = finite_float('dt_s', dt_s, positive=True)
    if y.ndim != 2 or y.shape[0] < 16:
        raise LctFfError(f'need y of shape (M >= 16, k), got {y.shape}')
    lo, hi = (float(x) for x in band_hz)
    if not 0 <= lo < hi:
        raise LctFfError(f'band_hz must be (low, high) with 0 <= low < high, got {band_hz!r}')
    if not 0 < false_alarm < 1:
        raise LctFfError(f'false_alarm must be in (0, 1), got {false_alarm!r}')
    yd, dtd = _decimate(y, dt, hi)
    n = yd.shape[0]
    pad = 8
    f, spec = _padded_spectrum(yd, dtd, pad)
    df_nat = 1.0 / (n * dtd)
    nat = spec[::pad]                              # the natural (independent-ish) bins
    f_nat = f[::pad]
    background = _background(nat)
    # a bin needs BACKGROUND_HALF_WIDTH_BINS // 3 bins on its left (after the guard bin)
    lo = max(lo, (BACKGROUND_HALF_WIDTH_BINS // 3 + 2) * df_nat)
    inband = np.nonzero((f >= lo) & (f <= min(hi, f[-1])))[0]
    n_search = max(1, int(np.count_nonzero((f_nat >= lo) & (f_nat <= hi))))
    thr = line_threshold(n_search, false_alarm)
    freqs = np.full((y.shape[1], max_lines), np.nan)
    ratio = np.full((y.shape[1], max_lines), np.nan)
    cand = np.full((y.shape[1], max_lines), np.nan)
    if inband.size == 0:
        return LineSearch(freqs, ratio, thr, (lo, hi), cand)
    for a in range(y.shape[1]):
        bg = np.interp(f[inband], f_nat, background[:, a])
        r = spec[inband, a] / np.maximum(bg, 1e-300)
        for j in range(max_lines):
            g = int(np.argmax(r))
            if not np.isfinite(r[g]):
                break
            ratio[a, j] = r[g]
            cand[a, j] = _refine(f, spec[:, a], int(inband[g]))
            r[np.abs(f[inband] - cand[a, j]) < 2.0 * df_nat] = -np.inf
        # accepted: the leading candidates above the threshold
        for j in range(max_lines):
            if not ratio[a, j] > thr:
                break
            freqs[a, j] = cand[a, j]
    return LineSearch(freqs, ratio, thr, (lo, hi), cand)


@dataclass(frozen=True)
class MotionStatistics:
    """What a gyro record says about the motion (:func:`motion_statistics`); all per axis with
    the three axes pooled, the white gyro noise removed.

    Attributes
    ----------
    rate_rms_rad_s, accel_rms_rad_s2, jerk_rms_rad_s3 : float
        RMS of the rate (mean removed), its derivative and its second derivative.
    noise_psd_rad2_s : float
        One-sided PSD of the white gyro noise (rad²/s² per Hz), from the top of the record's
        spectrum.
    top_hz : float
        Highest frequency with motion content above the noise (the moments stop there).
    duration_s : float
    """

    rate_rms_rad_s: float
    accel_rms_rad_s2: float
    jerk_rms_rad_s3: float
    noise_psd_rad2_s: float
    top_hz: float
    duration_s: float


def motion_statistics(y, dt_s: float, *, segment_s: float = 8.0,
                      max_hz: float = 10.0) -> MotionStatistics:
    """Rate, acceleration and jerk RMS of the motion in a gyro record ``y`` (M, 3), rad/s.

    Welch PSD (Hann segments of ``segment_s``, half overlap); the white noise floor is the
    median PSD between ``max_hz`` and half the Nyquist frequency (the motions of a bench
    terminal have no content there); the motion's PSD is the excess over that floor where it
    exceeds the floor by 3 dB, up to ``max_hz``; the moments ``∫ (2πf)^{2k} S(f) df`` give the
    rate (k=0), acceleration (k=1) and jerk (k=2) variances.
    """
    # lazy: scipy is slow to import; only motion_statistics() needs it
    from scipy.signal import welch
    y = np.asarray(y, dtype=float)
    dt = finite_float('dt_s', dt_s, positive=True)
    if y.ndim != 2 or y.shape[0] < 64:
        raise LctFfError(f'need y of shape (M >= 64, k), got {y.shape}')
    fs = 1.0 / dt
    nper = int(min(y.shape[0], max(64, round(segment_s * fs))))
    f, p = welch(y - y.mean(axis=0), fs=fs, nperseg=nper, axis=0, detrend='constant')
    p = p.mean(axis=1)                                   # axes pooled
    hi_band = (f >= min(max_hz, 0.25 * fs)) & (f <= 0.25 * fs)
    floor = float(np.median(p[hi_band])) if np.any(hi_band) else float(p[-1])
    keep = (f > 0) & (f <= max_hz) & (p > 2.0 * floor)
    s = np.where(keep, p - floor, 0.0)
    df = f[1] - f[0]
    w2 = (2 * np.pi * f) ** 2
    var_w = float(np.sum(s) * df)
    var_a = float(np.sum(s * w2) * df)
    var_j = float(np.sum(s * w2 * w2) * df)
    top = float(f[keep][-1]) if np.any(keep) else 0.0
    return MotionStatistics(rate_rms_rad_s=math.sqrt(var_w), accel_rms_rad_s2=math.sqrt(var_a),
                            jerk_rms_rad_s3=math.sqrt(var_j), noise_psd_rad2_s=floor,
                            top_hz=top, duration_s=y.shape[0] * dt)
