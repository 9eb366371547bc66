"""MCU clock → host time under drift, offset, one-sided jitter and outliers (seeded truth)."""
from __future__ import annotations

import numpy as np
import pytest

from lct_ff.drivers.clock_sync import (
    ClockSync,
    ClockSyncConfig,
    McuClockUnwrapper,
    fit_lower_envelope,
)
from lct_ff.errors import LctFfError

D_MIN_S = 0.5e-3          # UART + adapter latency of the simulated link


def _record(seed=1, duration_s=60.0, rate_hz=200.0, drift_ppm=50.0, jitter_mean_s=1e-3,
            outlier_frac=0.01):
    """True host sample times, MCU stamps (drifting clock) and receive times."""
    rng = np.random.default_rng(seed)
    t_host = 1000.0 + np.arange(0.0, duration_s, 1.0 / rate_hz)
    # MCU crystal runs slow by drift_ppm: t_mcu advances (1 - ppm) s per host second
    t_mcu = 12.345 + (t_host - 1000.0) * (1.0 - drift_ppm * 1e-6)
    jitter = rng.exponential(jitter_mean_s, t_host.size)
    jitter[rng.random(t_host.size) < outlier_frac] += 0.02        # 20 ms scheduling stalls
    t_rx = t_host + D_MIN_S + jitter
    return t_host, t_mcu, t_rx


@pytest.mark.parametrize('drift_ppm', [-50.0, 0.0, 50.0, 200.0])
def test_online_mapping_tracks_truth_under_drift_and_jitter(drift_ppm):
    t_host, t_mcu, t_rx = _record(drift_ppm=drift_ppm)
    cs = ClockSync(ClockSyncConfig(min_latency_s=D_MIN_S))
    err = np.empty(t_host.size)
    for i in range(t_host.size):
        cs.observe(t_mcu[i], t_rx[i])
        err[i] = cs.to_host(t_mcu[i]) - t_host[i]
    settled = t_host - t_host[0] > 5.0
    # the minimum of 200 exponential(1 ms) delays per bin sits ~5 us (1 ms / 200) above the
    # floor; the line through up to 30 such minima is ~as good. 15 us is 70x below the mean
    # jitter, and 200x below the 3 ms a drift-blind mapping would reach at 50 ppm after 60 s
    assert np.max(np.abs(err[settled])) < 15e-6
    # the slope of t_rx - t_mcu is 1/(1 - ppm) - 1 ~= ppm (+ ppm^2); 0.5 ppm resolves it
    expected = (1.0 / (1.0 - drift_ppm * 1e-6) - 1.0) * 1e6
    assert cs.drift_ppm == pytest.approx(expected, abs=0.5)
    # a mapping that ignored drift would be off by drift * 60 s (3 ms at 50 ppm)
    assert cs.refused_fits == 0


def test_a_bin_stalled_throughout_does_not_move_the_mapping():
    t_host, t_mcu, t_rx = _record(seed=4, duration_s=40.0)
    stalled = (t_host - t_host[0] >= 20.0) & (t_host - t_host[0] < 21.5)
    t_rx = np.where(stalled, t_rx + 0.05, t_rx)          # every sample of >= 1 bin 50 ms late
    cs = ClockSyncConfig(min_latency_s=D_MIN_S)
    sync = ClockSync(cs)
    err = np.empty(t_host.size)
    for i in range(t_host.size):
        sync.observe(t_mcu[i], t_rx[i])
        err[i] = sync.to_host(t_mcu[i]) - t_host[i]
    # without the outlier rejection the stalled minimum (50 ms up) would pull the line by
    # ~50 ms / 30 bins = 1.7 ms; with it the error stays at the unstalled level
    assert np.max(np.abs(err[t_host - t_host[0] > 5.0])) < 15e-6


def test_mapping_before_first_bin_is_bounded_by_the_jitter():
    t_host, t_mcu, t_rx = _record()
    cs = ClockSync(ClockSyncConfig(min_latency_s=D_MIN_S))
    for i in range(50):                       # 0.25 s: no closed bin yet
        cs.observe(t_mcu[i], t_rx[i])
    # offset only = lowest delay among 50 draws; its error is that draw (< mean jitter)
    assert 0.0 <= cs.to_host(t_mcu[49]) - t_host[49] < 1e-3
    assert cs.drift == 0.0


def test_online_and_batch_agree():
    t_host, t_mcu, t_rx = _record(seed=7, duration_s=40.0)
    cfg = ClockSyncConfig(window_bins=20)
    cs = ClockSync(cfg)
    for a, b in zip(t_mcu, t_rx):
        cs.observe(a, b)
    # the last sample opened a new bin in the online estimator only; the batch fit of the
    # record without that incomplete bin sees exactly the same closed bins
    last_bin_start = np.searchsorted(t_mcu, t_mcu[0] + np.floor(t_mcu[-1] - t_mcu[0]))
    offset, drift, x_ref = fit_lower_envelope(t_mcu[:last_bin_start], t_rx[:last_bin_start], cfg)
    # same bins and the same least-squares line; the two may pick a different sample as a
    # bin's minimum (the online form de-trends with its running drift, the batch with the
    # final one), which moves the line by a fraction of the ~5 us minimum spread
    assert drift * 1e6 == pytest.approx(cs.drift_ppm, abs=0.2)
    t = t_mcu[-1]
    assert offset + drift * (t - x_ref) == pytest.approx(
        cs.offset_s + cs.drift * (t - cs.x_ref_s), abs=2e-6)


def test_to_mcu_inverts_to_host():
    t_host, t_mcu, t_rx = _record(duration_s=10.0)
    cs = ClockSync(ClockSyncConfig(min_latency_s=D_MIN_S))
    for a, b in zip(t_mcu, t_rx):
        cs.observe(a, b)
    for t in (t_mcu[0], t_mcu[-1], t_mcu[-1] + 100.0):
        assert cs.to_mcu(cs.to_host(t)) == pytest.approx(t, abs=1e-9)


def test_absurd_drift_is_refused():
    cs = ClockSync(ClockSyncConfig(max_drift_ppm=100.0))
    _, t_mcu, t_rx = _record(drift_ppm=5000.0, duration_s=5.0)
    for a, b in zip(t_mcu, t_rx):
        cs.observe(a, b)
    assert cs.refused_fits > 0 and cs.drift == 0.0


@pytest.mark.parametrize('raw, expected, restarted', [
    ([10, 20, 30], [10, 20, 30], [False] * 3),
    ([2**32 - 10, 5, 100], [2**32 - 10, 2**32 + 5, 2**32 + 100], [False] * 3),   # wrap
    ([5_000_000, 4_999_000, 5_001_000], [5_000_000, 4_999_000, 5_001_000], [False] * 3),
    ([900_000_000, 1_000], [900_000_000, 1_000], [False, True]),                 # restart
])
def test_unwrapper(raw, expected, restarted):
    u = McuClockUnwrapper()
    got = [u.unwrap(r) for r in raw]
    assert [g[0] for g in got] == expected
    assert [g[1] for g in got] == restarted


@pytest.mark.parametrize('kwargs, match', [
    ({'bin_s': 0.0}, 'bin_s'), ({'window_bins': 1}, 'window_bins'),
    ({'min_latency_s': -1e-3}, 'min_latency_s'), ({'max_drift_ppm': float('nan')}, 'drift'),
    ({'min_fit_bins': 1}, 'min_fit_bins'), ({'window_bins': 3, 'min_fit_bins': 4}, 'min_fit'),
])
def test_config_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        ClockSyncConfig(**kwargs)


def test_unsynced_mapping_is_refused():
    with pytest.raises(LctFfError, match='observe'):
        ClockSync().to_host(1.0)
