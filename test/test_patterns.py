"""Search patterns (Section II.A, Fig 1): geometry, coverage, timing, superposition."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lct_ff.core import patterns
from lct_ff.core.patterns import GridPattern, SpiralPattern
from lct_ff.errors import LctFfError

R = math.radians(0.1)
P = math.radians(0.03)


def _max_gap(pattern, pts_fn, rate_hz=20000.0, n_points=20000, seed=0):
    """Largest distance from a random point of the covered region to the sampled path."""
    _, path = pattern.sample(rate_hz)
    pts = pts_fn(np.random.default_rng(seed), n_points)
    d, _ = cKDTree(path).query(pts)
    return d.max(), pattern.speed_rad_s / rate_hz


def test_spiral_geometry_and_timing():
    sp = SpiralPattern(R, P, 3.2)
    t = np.linspace(0.0, 3.2 - 1e-9, 3001)
    off = sp.offset_rad(t)
    r = np.hypot(off[:, 0], off[:, 1])
    assert off[0] == pytest.approx([0.0, 0.0], abs=1e-18)
    assert r[-1] == pytest.approx(R + P / 2, rel=1e-9)
    # constant area rate: r = r_max sqrt(t / T) exactly
    assert np.abs(r - (R + P / 2) * np.sqrt(t / 3.2)).max() < 1e-16
    # Archimedean: successive crossings of the +x axis are one pitch apart
    phi = np.unwrap(np.arctan2(off[:, 1], off[:, 0]))
    assert np.abs(r - P * phi / (2 * math.pi)).max() < 1e-15
    assert sp.n_turns == pytest.approx((R + P / 2) / P)
    # periodic
    assert np.allclose(sp.offset_rad(t + 3.2), off, atol=1e-15)


def test_spiral_speed_is_constant_away_from_the_centre():
    sp = SpiralPattern(R, P, 3.2)
    t, off = sp.sample(20000.0)
    v = np.linalg.norm(np.diff(off, axis=0), axis=1) * 20000.0
    r = np.hypot(*off[1:].T)
    # exact speed is v_t sqrt(1 + (p / 2πr)²): within 1.3 % once r > p (finite differences add
    # ~1e-4 relative)
    assert np.abs(v[r > P] / sp.speed_rad_s - 1.0).max() < 0.013


def test_spiral_covers_the_disk_within_half_a_pitch():
    sp = SpiralPattern(R, P, 3.2)

    def disk(rng, n):
        rr = R * np.sqrt(rng.uniform(0, 1, n))
        a = rng.uniform(0, 2 * math.pi, n)
        return np.stack([rr * np.cos(a), rr * np.sin(a)], -1)
    gap, step = _max_gap(sp, disk)
    assert gap <= P / 2 + step
    assert gap > 0.4 * P  # and not trivially: the gaps between arms are really ~p/2


def test_grid_geometry_coverage_and_constant_speed():
    g = GridPattern(R, P, 30.2)
    assert g.n_lines == math.ceil(2 * R / P) + 1
    off0 = g.offset_rad(0.0)[0]
    assert off0 == pytest.approx([-R, -R], abs=1e-18)
    t, off = g.sample(2000.0)
    assert np.all(np.abs(off) <= R + 1e-15)
    v = np.linalg.norm(np.diff(off, axis=0), axis=1) * 2000.0
    # straight segments at constant speed; corners cut a chord (shorter) in at most 2 samples
    assert np.median(v) == pytest.approx(g.speed_rad_s, rel=1e-9)
    assert np.sum(np.abs(v / g.speed_rad_s - 1) > 1e-9) <= 2 * (2 * g.n_lines)
    spacing = 2 * R / (g.n_lines - 1)
    gap, step = _max_gap(g, lambda rng, n: rng.uniform(-R, R, (n, 2)))
    assert gap <= spacing / 2 + step
    assert np.allclose(g.offset_rad(t + 30.2), off, atol=1e-15)


def test_make_pattern_scales_period_with_area_and_uses_footprint():
    sp = patterns.make_pattern('spiral', 2 * R, footprint_rad=P, overlap=0.25)
    assert sp.period_s == pytest.approx(4 * 3.2)
    assert sp.pitch_rad == pytest.approx(0.75 * P)
    gr = patterns.make_pattern('grid', R, P, 0.0)
    assert gr.period_s == pytest.approx(30.2)
    assert patterns.make_pattern('spiral', R, P, 0.0, period_s=1.0).period_s == 1.0


@pytest.mark.parametrize('fn, msg', [
    (lambda: SpiralPattern(R, 2 * R, 3.2), 'pitch_rad'),
    (lambda: SpiralPattern(R, P, 0.0), 'period_s'),
    (lambda: SpiralPattern(float('nan'), P, 3.2), 'fou_half_angle_rad'),
    (lambda: GridPattern(R, 3 * R, 3.2), 'pitch_rad'),
    (lambda: patterns.make_pattern('zigzag', R, P), 'spiral'),
    (lambda: patterns.pitch_from_footprint(P, 1.0), 'overlap'),
    (lambda: SpiralPattern(R, P, 3.2).offset_rad([np.nan]), 'finite'),
    (lambda: SpiralPattern(R, P, 3.2).sample(0.0), 'rate_hz'),
])
def test_bad_parameters_raise(fn, msg):
    with pytest.raises(LctFfError, match=msg):
        fn()


def test_superpose_adds_the_compensation():
    pat = np.array([[1e-3, -2e-3]])
    err = np.array([[4e-4, 1e-4]])
    assert patterns.superpose(pat, err).ravel() == pytest.approx([6e-4, -2.1e-3])
    assert patterns.superpose(pat, err, compensate=False).ravel() == pytest.approx(pat.ravel())


def test_pattern_from_params():
    assert patterns.pattern_from_params({'pattern': 'none'}) is None
    sp = patterns.pattern_from_params({'pattern': 'spiral', 'fou_half_angle_deg': 0.2,
                                       'pattern_footprint_deg': 0.04, 'pattern_overlap': 0.0,
                                       'pattern_period_s': 0.0})
    assert sp.period_s == pytest.approx(12.8)
    assert sp.pitch_rad == pytest.approx(math.radians(0.04))
