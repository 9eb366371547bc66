"""The bench's per-sample comparison with its offline twin accounts for arrival order: a gyro
sample that reaches the propagator before its arc's ADCS update is published on the previous
arc, and the twin's estimate of that previous arc (``q_prev_arc``) is what the per-sample
propagator published for it, to rounding."""
from types import SimpleNamespace

import numpy as np
import pytest

from lct_ff.bench.stats import compare_with_offline
from lct_ff.core.propagation import QuaternionPropagator, quaternion_propagation_batch
from lct_ff.core.quaternion import quat_angle
from lct_ff.ros import convert
from lct_ff.sim.offline import _previous_arc

RATE_HZ = 200
#: ADCS updates at 1 Hz on the gyro grid; how many gyro samples of each arc reach the node
#: before its update (0: on time); the first update is on time, as the node needs it to start
LATE = [0, 1, 0, 87, 3, 0]


@pytest.fixture(scope='module')
def streams():
    rng = np.random.default_rng(7)
    n = RATE_HZ * len(LATE) + 40
    t = 0.3 + np.arange(n) / RATE_HZ
    w = np.radians(2.0) * np.sin(np.outer(t, [0.7, 1.1, 0.4])) + rng.normal(0, 0.003, (n, 3))
    t_k = 0.5 + np.arange(len(LATE), dtype=float)
    axes = rng.normal(size=(len(LATE), 3))
    q_k = np.hstack([np.sin(0.2) * axes / np.linalg.norm(axes, axis=1, keepdims=True),
                     np.full((len(LATE), 1), np.cos(0.2))])
    return t, w, t_k, q_k


def _as_node(t, w, t_k, q_k):
    """What the propagator node publishes: per sample, with each update applied ``LATE[k]``
    samples after its stamp (the late ones then re-propagate; published values stay)."""
    p = QuaternionPropagator(history_s=2.0)
    due = {int(np.searchsorted(t, tk - 1e-9)) + late: k for k, (tk, late) in
           enumerate(zip(t_k, LATE))}
    out = np.full((t.size, 4), np.nan)
    for i in range(t.size):
        if i in due:
            p.reset(t_k[due[i]], q_k[due[i]])
        q = p.propagate(t[i], w[i])
        if q is not None:
            out[i] = q
    return out


def test_previous_arc_is_what_the_per_sample_propagator_published(streams):
    t, w, t_k, q_k = streams
    node = _as_node(t, w, t_k, q_k)
    batch = quaternion_propagation_batch(t_k, q_k, t, w)
    prev = _previous_arc(t_k, q_k, t, w)
    arc = np.searchsorted(t_k, t, side='right') - 1
    pos = np.arange(t.size) - np.searchsorted(t, t_k - 1e-9)[np.maximum(arc, 0)]
    late = (arc >= 0) & (pos < np.asarray(LATE)[np.maximum(arc, 0)])
    ok = (arc >= 0) & ~np.isnan(node[:, 0])
    assert np.all(np.isnan(prev[arc == 0])) and not np.isnan(prev[arc >= 1]).any()
    assert quat_angle(node[ok & late], prev[ok & late]).max() < 1e-12
    assert quat_angle(node[ok & ~late], batch[ok & ~late]).max() < 1e-12
    # and the previous arc is not the twin's own estimate (else the test proves nothing)
    assert quat_angle(prev[late], batch[late]).min() > 1e-6


def _monitor(t_ns, q):
    return SimpleNamespace(msgs={'/lct/attitude': [
        convert.quaternion_stamped(int(a), b, 'lct_body') for a, b in zip(t_ns, q)]})


@pytest.mark.parametrize('corrupt', [False, True])
def test_comparison_counts_late_samples_and_nothing_else(streams, corrupt):
    t, w, t_k, q_k = streams
    node = _as_node(t, w, t_k, q_k)
    sel = t >= t_k[0]
    epoch = 1_000_000_000_000
    t_ns = np.rint(t[sel] * 1e9).astype(np.int64)
    off = {'t_ns': t_ns, 'q': quaternion_propagation_batch(t_k, q_k, t, w)[sel],
           'q_prev_arc': _previous_arc(t_k, q_k, t, w)[sel],
           't_adcs_ns': np.rint(t_k * 1e9).astype(np.int64)}
    pub = node[sel].copy()
    if corrupt:                      # one sample the arrival order does not explain
        pub[500] = -pub[499]   # arc 2, on time
    m = compare_with_offline(_monitor(epoch + t_ns, pub), epoch, off)
    assert m['samples'] == sel.sum()
    assert m['published_before_update'] == sum(LATE)
    assert m['late_arcs'] == sum(1 for n in LATE if n)
    assert m['longest_late_run_s'] == pytest.approx((max(LATE) - 1) / RATE_HZ)
    assert m['other_differences'] == (1 if corrupt else 0)
    n_diff = round((1 - m['fraction_equal_1e-9_rad']) * m['samples'])
    assert n_diff == sum(LATE) + m['other_differences']
