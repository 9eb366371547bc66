"""The diagnostics helpers: rate by stamps, whole-run latency quantiles, level decoding."""
import numpy as np
import pytest

from lct_ff.ros.diagnostics import LatencyHistogram, RateMeter, level_int


@pytest.mark.parametrize('period_ns, n', [(5_000_000, 1000), (1_000_000, 5000),
                                          (1_000_000_000, 5), (5_000_000, 3)])
def test_rate_meter_gives_the_stamp_rate(period_ns, n):
    r = RateMeter(window_s=2.0)
    for k in range(n):
        r.add(k * period_ns)
    # evenly spaced integer stamps: the rate is exact to rounding
    assert r.rate_hz() == pytest.approx(1e9 / period_ns, rel=1e-12)
    assert r.count == n


def test_rate_meter_follows_a_rate_change_after_one_window():
    r = RateMeter(window_s=1.0)
    t = 0
    for _ in range(400):
        t += 5_000_000
        r.add(t)
    for _ in range(3000):
        t += 1_000_000
        r.add(t)
    assert r.rate_hz() == pytest.approx(1000.0, rel=1e-12)
    assert RateMeter().rate_hz() == 0.0


def test_latency_histogram_quantiles_match_numpy_to_one_bin():
    rng = np.random.default_rng(11)
    x = rng.lognormal(mean=0.5, sigma=0.6, size=20000)   # ms
    h = LatencyHistogram()
    for v in x:
        h.add(float(v))
    s = h.summary()
    # the histogram reports the upper edge of a 10 µs bin
    for q, key in ((0.5, 'latency_ms/median'), (0.99, 'latency_ms/p99')):
        assert 0.0 <= s[key] - np.quantile(x, q) <= h.BIN_MS + 1e-12
    assert s['latency_ms/max'] == x.max() and s['latency_ms/n'] == x.size


def test_latency_histogram_overflow_and_negative_values_are_counted():
    h = LatencyHistogram(max_ms=10.0)
    for v in (-1.0, 5.0, 50.0):
        h.add(v)
    assert h.n == 3 and h.counts[0] == 1 and h.counts[-1] == 1 and h.max_ms == 50.0


def test_level_decoding():
    assert [level_int(b'\x00'), level_int(b'\x02'), level_int(1)] == [0, 2, 1]
