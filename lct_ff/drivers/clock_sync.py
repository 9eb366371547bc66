"""Mapping the terminal microcontroller's clock to host time (offset and drift, online).

Model
-----
The MCU stamps each gyro sample with its own counter ``t_mcu`` (s). The host clock reading at
the same instant is ``t_host = t_mcu + a + b (t_mcu - x_ref)``: an offset ``a`` and a drift
``b`` (a crystal of ±50 ppm gives ``|b| <= 5e-5``). The host sees the frame only at

    t_rx = t_host + d_min + j,   j >= 0,

with ``d_min`` the smallest transport delay (UART transmission of the frame, USB/driver
latency) and ``j`` a one-sided jitter (USB polling, scheduling, bytes that waited in a buffer).
Because the jitter is one-sided, the *lower envelope* of ``t_rx - t_mcu`` is the line
``a + d_min + b (t_mcu - x_ref)``. The estimator:

1. splits the MCU time axis into bins of ``bin_s`` (1 s) and keeps the minimum of
   ``t_rx - t_mcu`` per bin (with hundreds of samples per bin the minimum lands within a few
   microseconds of the envelope; outliers only ever push values up and are ignored);
2. fits a straight line by least squares through the minima of the last ``window_bins`` bins
   (drift = slope), refitted whenever a bin closes, in one pass that drops bins lying far above
   the line (every sample of the bin delayed: a stalled host); before ``min_fit_bins`` (4)
   bins exist, the lowest offset seen is the offset and the drift is zero;
3. maps ``t_host = t_mcu + a' + b (t_mcu - x_ref) - d_min`` where ``a' = a + d_min`` is the
   fitted intercept and ``d_min`` is the configured ``min_latency_s``: a one-way delay cannot be
   observed from one-way timing, so it is the known transmission time (frame bytes × 10 bits /
   baud rate) plus any measured fixed latency of the adapter.

:func:`fit_lower_envelope` is the batch form of the same estimate (whole record at once); the
tests prove that the online :class:`ClockSync` and the batch fit agree, and check both against a
simulated clock with drift, offset, jitter and outliers.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from lct_ff.errors import LctFfError

U32_RANGE = 1 << 32


class McuClockUnwrapper:
    """Extends the 32-bit microsecond counter of the MCU (wraps every 71.6 min) to 64 bits.

    A step forward of less than half the range is time passing (a wrap when the raw value
    decreases); a step back of more than ``reset_threshold_us`` is an MCU restart (counted in
    ``resets``; the caller should reset its clock estimate). Smaller steps back (reordered
    frames) are returned as they are, unwrapped.
    """

    def __init__(self, reset_threshold_us: int = 1_000_000):
        self._last_raw: int | None = None
        self._ext = 0
        self.resets = 0
        self.wraps = 0
        self._reset_threshold = int(reset_threshold_us)

    def unwrap(self, t_raw_us: int) -> tuple[int, bool]:
        """Return ``(t_extended_us, restarted)`` for a raw 32-bit counter value."""
        t_raw_us = int(t_raw_us) & (U32_RANGE - 1)
        if self._last_raw is None:
            self._last_raw, self._ext = t_raw_us, t_raw_us
            return self._ext, False
        fwd = (t_raw_us - self._last_raw) % U32_RANGE
        if fwd < U32_RANGE // 2:
            if t_raw_us < self._last_raw:
                self.wraps += 1
            self._ext += fwd
            self._last_raw = t_raw_us
            return self._ext, False
        back = U32_RANGE - fwd
        if back > self._reset_threshold:
            self.resets += 1
            self._last_raw, self._ext = t_raw_us, t_raw_us
            return self._ext, True
        return self._ext - back, False       # a late frame: do not move the reference


@dataclass(frozen=True)
class ClockSyncConfig:
    """Settings of :class:`ClockSync`.

    Parameters
    ----------
    bin_s : float
        MCU-time length of one minimum bin, s (> 0). Needs several samples per bin.
    window_bins : int
        Number of recent bins the line is fitted through (>= 2); 30 bins of 1 s follow a
        drift that changes with temperature over minutes.
    min_latency_s : float
        Known smallest transport delay subtracted from the envelope, s (>= 0).
    max_drift_ppm : float
        A fitted drift beyond this is refused (kept at the previous estimate) and counted.
    min_fit_bins : int
        Complete bins needed before the drift is fitted (>= 2); until then the mapping is
        offset-only. A slope through two or three minima, each a few tens of microseconds
        uncertain, can be hundreds of ppm off and would extrapolate to milliseconds.
    """
    bin_s: float = 1.0
    window_bins: int = 30
    min_latency_s: float = 0.0
    max_drift_ppm: float = 1000.0
    min_fit_bins: int = 4

    def __post_init__(self):
        if not (math.isfinite(self.bin_s) and self.bin_s > 0):
            raise LctFfError(f'bin_s must be a finite number > 0 s, got {self.bin_s!r}')
        if int(self.window_bins) != self.window_bins or self.window_bins < 2:
            raise LctFfError(f'window_bins must be an integer >= 2, got {self.window_bins!r}')
        if not (math.isfinite(self.min_latency_s) and self.min_latency_s >= 0):
            raise LctFfError(f'min_latency_s must be finite and >= 0 s, '
                             f'got {self.min_latency_s!r}')
        if not (math.isfinite(self.max_drift_ppm) and self.max_drift_ppm > 0):
            raise LctFfError(f'max_drift_ppm must be > 0, got {self.max_drift_ppm!r}')
        if (int(self.min_fit_bins) != self.min_fit_bins
                or not 2 <= self.min_fit_bins <= self.window_bins):
            raise LctFfError(f'min_fit_bins must be an integer in [2, window_bins], '
                             f'got {self.min_fit_bins!r}')


def _line_through(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``y = a + b (x - x_ref)`` with ``x_ref = mean(x)``; returns (a, b, x_ref)."""
    x_ref = float(np.mean(x))
    dx = x - x_ref
    sxx = float(np.dot(dx, dx))
    b = float(np.dot(dx, y - np.mean(y)) / sxx) if sxx > 0 else 0.0
    return float(np.mean(y)), b, x_ref


#: a bin minimum more than this far above the line (and 3 robust sigmas) is an outlier, s
OUTLIER_FLOOR_S = 20e-6


def _robust_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """:func:`_line_through` refitted without bins whose minimum lies far above the line.

    A bin in which *every* sample was delayed (the host stalled for longer than a bin, a USB
    hiccup) has a minimum above the envelope; delays only ever add, so such bins sit above the
    line, never below. One rejection pass: residuals above ``median + max(3 sigma_MAD,
    20 us)`` are dropped.
    """
    a, b, x_ref = _line_through(x, y)
    r = y - (a + b * (x - x_ref))
    med = float(np.median(r))
    sigma = 1.4826 * float(np.median(np.abs(r - med)))
    keep = r <= med + max(3.0 * sigma, OUTLIER_FLOOR_S)
    if 2 <= keep.sum() < keep.size:
        return _line_through(x[keep], y[keep])
    return a, b, x_ref


def bin_minima(t_mcu_s, t_rx_s, bin_s: float, t0_s: float | None = None, drift: float = 0.0):
    """Per-bin minima of ``t_rx - t_mcu`` (vectorised): ``(x_at_min, offset_at_min)`` arrays.

    Bins are ``[t0 + k bin_s, t0 + (k+1) bin_s)`` in MCU time, ``t0`` the first sample. The
    minimum is chosen on the offset de-trended by ``drift`` (the returned offsets are not
    de-trended), so that a steep drift does not favour the first samples of every bin.
    """
    t_mcu = np.asarray(t_mcu_s, dtype=float)
    off = np.asarray(t_rx_s, dtype=float) - t_mcu
    if t_mcu.shape != off.shape or t_mcu.ndim != 1 or t_mcu.size == 0:
        raise LctFfError(f't_mcu_s and t_rx_s must be equal-length 1-D arrays, got '
                         f'{np.shape(t_mcu_s)} and {np.shape(t_rx_s)}')
    t0 = t_mcu[0] if t0_s is None else t0_s
    k = np.floor((t_mcu - t0) / bin_s).astype(np.int64)
    order = np.lexsort((off - drift * t_mcu, k))   # by bin, then de-trended offset
    ks = k[order]
    first = np.concatenate([[True], ks[1:] != ks[:-1]])
    idx = order[first]
    return t_mcu[idx], off[idx]


def fit_lower_envelope(t_mcu_s, t_rx_s, config: ClockSyncConfig = ClockSyncConfig()):
    """Batch estimate over a whole record: ``(offset_s, drift, x_ref_s)``.

    ``t_host(t_mcu) = t_mcu + offset + drift (t_mcu - x_ref) - min_latency_s``. Uses the last
    ``window_bins`` bins, like the online estimator at the end of the record; two passes (the
    second picks the bin minima de-trended by the first pass's drift, as the online form does
    with its running estimate).
    """
    drift = 0.0
    for _ in range(2):
        x, y = bin_minima(t_mcu_s, t_rx_s, config.bin_s, drift=drift)
        x, y = x[-config.window_bins:], y[-config.window_bins:]
        if x.size < config.min_fit_bins:
            return float(np.min(y)), 0.0, float(x[-1])
        a, drift, x_ref = _robust_line(x, y)
    return a, drift, x_ref


class ClockSync:
    """Online MCU → host time mapping (see the module docstring for the model).

    Feed every received sample with :meth:`observe`, map sample times with :meth:`to_host`.
    """

    def __init__(self, config: ClockSyncConfig = ClockSyncConfig()):
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget everything (after an MCU restart or a reconnect to a different device)."""
        self._t0: float | None = None
        self._bin_k: int | None = None
        self._bin_min = (math.inf, math.nan, math.inf)   # (offset, t_mcu, de-trended)
        self._bins: deque = deque(maxlen=int(self.config.window_bins))
        self._offset_ref = 0.0      # large constant removed from offsets for float precision
        self.offset_s = math.nan
        self.drift = 0.0
        self.x_ref_s = 0.0
        self.samples = 0
        self.refits = 0
        self.refused_fits = 0

    @property
    def synced(self) -> bool:
        return self.samples > 0

    @property
    def settled(self) -> bool:
        """At least one bin is complete: the offset rests on a full bin's lowest delay."""
        return len(self._bins) > 0

    @property
    def drift_ppm(self) -> float:
        return self.drift * 1e6

    def observe(self, t_mcu_s: float, t_rx_s: float) -> None:
        """Register one sample: MCU timestamp and host receive time, both in seconds."""
        t_mcu_s, t_rx_s = float(t_mcu_s), float(t_rx_s)
        if not (math.isfinite(t_mcu_s) and math.isfinite(t_rx_s)):
            raise LctFfError(f'clock sample must be finite, got ({t_mcu_s!r}, {t_rx_s!r})')
        if self._t0 is None:
            self._t0 = t_mcu_s
            self._offset_ref = t_rx_s - t_mcu_s
        off = (t_rx_s - t_mcu_s) - self._offset_ref
        k = math.floor((t_mcu_s - self._t0) / self.config.bin_s)
        if self._bin_k is not None and k != self._bin_k:
            self._bins.append(self._bin_min)
            self._bin_min = (math.inf, math.nan, math.inf)
            self._refit()
        self._bin_k = k
        # choose the bin's minimum on the offset de-trended by the current drift estimate, so
        # that a steep drift does not favour the start of every bin over its lowest delay
        if off - self.drift * t_mcu_s < self._bin_min[2]:
            self._bin_min = (off, t_mcu_s, off - self.drift * t_mcu_s)
        self.samples += 1
        if len(self._bins) < self.config.min_fit_bins:
            # no line yet: offset only, the lowest delay seen so far
            lows = [b[0] for b in self._bins] + [self._bin_min[0]]
            self.offset_s, self.drift, self.x_ref_s = min(lows) + self._offset_ref, 0.0, t_mcu_s

    def _refit(self) -> None:
        if len(self._bins) < self.config.min_fit_bins:
            return
        y = np.array([b[0] for b in self._bins])
        x = np.array([b[1] for b in self._bins])
        a, b, x_ref = _robust_line(x, y)
        self.refits += 1
        if abs(b) * 1e6 > self.config.max_drift_ppm:
            self.refused_fits += 1
            return
        self.offset_s, self.drift, self.x_ref_s = a + self._offset_ref, b, x_ref

    def to_host(self, t_mcu_s):
        """Host time (s) of MCU time(s) ``t_mcu_s`` (scalar or array)."""
        if not self.synced:
            raise LctFfError('ClockSync has no sample yet; call observe() first')
        t = np.asarray(t_mcu_s, dtype=float)
        out = (t + self.offset_s + self.drift * (t - self.x_ref_s)
               - self.config.min_latency_s)
        return float(out) if out.ndim == 0 else out

    def to_mcu(self, t_host_s: float) -> float:
        """Inverse mapping: MCU time (s) of host time ``t_host_s`` (for host → MCU frames)."""
        if not self.synced:
            raise LctFfError('ClockSync has no sample yet; call observe() first')
        # t_host = t (1 + b) + offset - b x_ref - d_min, solved for t
        return ((float(t_host_s) - self.offset_s + self.drift * self.x_ref_s
                 + self.config.min_latency_s) / (1.0 + self.drift))
