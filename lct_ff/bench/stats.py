"""Statistics of one bench run, from what the monitor received.

Per topic: count, rate by stamps, samples lost against the nominal grid ``epoch + k/rate``,
duplicates and the age at the monitor; samples lost between nodes per hop; the pointing error
RMSE α (Eq 21-22) of ``/lct/attitude`` against ``/truth/attitude``; FSM saturation and latency
from the commander's diagnostics; node health; and the comparison with the offline twin
(:func:`lct_ff.sim.offline.offline_pipeline`). The summary's keys are the bench's interface
(``--json``, tests, ``lct-ff regress``).
"""
from __future__ import annotations

import math

import numpy as np

from lct_ff.bench.config import CHAIN, STREAMS
from lct_ff.core.quaternion import pointing_error_angle, quat_angle
from lct_ff.sim.offline import offline_pipeline

__all__ = ['compare_with_offline', 'grid_losses', 'offline_reference', 'summarise']


def compare_with_offline(monitor, epoch_ns: int, off: dict) -> dict:
    """Per-sample agreement of /lct/attitude with the offline estimate at the same stamps.

    Returns the number of common samples, the fraction equal within 1e-9 rad (the graph runs
    the same arithmetic on the same samples) and the largest angle between the two (deg).

    The streams have no order between them, so a gyro sample can reach the propagator before
    the ADCS update stamped at or before it (at 1 Hz updates that is the sample at the update's
    own stamp now and then; on a loaded host, when the update is late, several): the node
    publishes it on the previous arc and re-propagates it once the update arrives, and what it
    published stays. With the offline estimate of that previous arc (``off['q_prev_arc']``,
    quaternion method) every differing sample is accounted for:
    ``published_before_update`` counts those equal (1e-9 rad) to the previous arc's estimate
    in the leading run of their arc (``late_arcs`` arcs, the longest run
    ``longest_late_run_s`` from the update's stamp to its last sample), and
    ``other_differences`` every other differing sample (0 when the graph is the offline twin
    up to arrival order); ``rmse_alpha_offline_as_published_deg`` is the twin's RMSE α over
    the same samples with those late ones on their previous arc (the graph's RMSE α, to
    rounding, when ``other_differences`` is 0).
    """
    # lazy: lct_ff.ros loads rclpy at import; only compare_with_offline() needs it
    from lct_ff.ros import convert
    t_l, q_l = convert.quaternion_batch(monitor.msgs.get('/lct/attitude', []))
    t_o = epoch_ns + np.asarray(off['t_ns'], np.int64)
    common, il, io = np.intersect1d(t_l, t_o, return_indices=True)
    if common.size == 0:
        return {'samples': 0}
    q_pub = q_l[il] / np.linalg.norm(q_l[il], axis=1, keepdims=True)
    ang = quat_angle(q_pub, off['q'][io])
    out = {'samples': int(common.size),
           'fraction_equal_1e-9_rad': round(float(np.mean(ang <= 1e-9)), 6),
           'max_difference_deg': float(np.degrees(ang.max()))}
    differs = ang > 1e-9
    if off.get('q_prev_arc') is None or 't_adcs_ns' not in off:
        return out
    t_k = epoch_ns + np.asarray(off['t_adcs_ns'], np.int64)
    arc = np.searchsorted(t_k, common, side='right') - 1
    prev = off['q_prev_arc'][io]
    as_prev = np.full(common.size, np.inf)              # the first arc has no previous one
    has = ~np.isnan(prev[:, 0])
    as_prev[has] = quat_angle(q_pub[has], prev[has])
    late = np.zeros(common.size, dtype=bool)
    runs = []
    for k in np.unique(arc[differs]):
        idx = np.nonzero(arc == k)[0]              # this arc's samples, in stamp order
        n = 0
        while n < idx.size and differs[idx[n]] and as_prev[idx[n]] <= 1e-9:
            n += 1
        if n:
            late[idx[:n]] = True
            runs.append((common[idx[n - 1]] - t_k[k]) * 1e-9)
    if off.get('alpha_prev_arc_rad') is not None:
        # the offline twin as the graph published it: its RMSE α over the same samples
        alpha = np.where(late, off['alpha_prev_arc_rad'][io], off['alpha_rad'][io])
        out['rmse_alpha_offline_as_published_deg'] = float(
            np.degrees(np.sqrt(np.mean(alpha ** 2))))
    out.update({'published_before_update': int(late.sum()), 'late_arcs': len(runs),
                'longest_late_run_s': round(max(runs), 4) if runs else 0.0,
                'other_differences': int(np.sum(differs & ~late))})
    return out


def grid_losses(t_ns: np.ndarray, epoch_ns: int, period_ns: float, t0_ns: int,
                t1_ns: int) -> tuple[int, int]:
    """``(expected, missing)`` samples of the grid ``epoch + k period`` within [t0, t1]."""
    k0 = math.ceil((t0_ns - epoch_ns) / period_ns - 1e-9)
    k1 = math.floor((t1_ns - epoch_ns) / period_ns + 1e-9)
    expected = max(0, k1 - k0 + 1)
    ks = np.rint((np.asarray(t_ns, np.int64) - epoch_ns) / period_ns).astype(np.int64)
    have = np.unique(ks[(ks >= k0) & (ks <= k1)]).size
    return expected, expected - have


def summarise(monitor, params: dict, epoch_ns: int, duration_s: float) -> dict:
    """Per-topic rates/losses, chain losses, RMSE α, latency and node health of one run.

    The analysis window starts at the epoch and ends 0.2 s before the run ends (samples still
    in flight when the nodes are stopped are not losses).
    """
    # lazy: lct_ff.ros loads rclpy at import; only summarise() needs it
    from lct_ff.ros import convert

    # lazy: lct_ff.ros.diagnostics loads rclpy at import; only summarise() needs it
    from lct_ff.ros.diagnostics import status_to_dict

    t0 = epoch_ns
    t1 = epoch_ns + int((duration_s - 0.2) * 1e9)
    topics = {}
    stamps = {}
    # commands fsm_commander withheld as stale (z = 1 on /fsm/command): never sent, so not
    # expected on /fsm/dac (lct_ff.core.staleness)
    withheld = np.array([convert.stamp_to_ns(m.header.stamp)
                         for m in monitor.msgs.get('/fsm/command', []) if m.vector.z == 1.0],
                        dtype=np.int64)
    withheld = withheld[(withheld >= t0) & (withheld <= t1)]
    for topic, msgs in monitor.msgs.items():
        t_ns = np.array([convert.stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)
        recv = np.asarray(monitor.recv_ns[topic], dtype=np.int64)
        sel = (t_ns >= t0) & (t_ns <= t1)
        stamps[topic] = t_ns[sel]
        node, rate_param = STREAMS[topic]
        nominal = float(params.get(node, {}).get(rate_param, 0.0)) or None
        entry = {'count': int(sel.sum()), 'nominal_hz': nominal}
        ts = t_ns[sel]
        entry['rate_hz'] = (round((ts.size - 1) * 1e9 / float(ts[-1] - ts[0]), 3)
                            if ts.size > 1 and ts[-1] > ts[0] else 0.0)
        if nominal:
            expected, missing = grid_losses(ts, epoch_ns, 1e9 / nominal, t0, t1)
            if topic == '/fsm/dac' and withheld.size:
                expected -= int(withheld.size)
                missing -= int(withheld.size)
                entry['withheld'] = int(withheld.size)
            entry['expected'] = expected
            entry['lost'] = missing
        entry['duplicates'] = int(ts.size - np.unique(ts).size)
        if ts.size:
            # stamp (sample time) -> receipt by the monitor, host clock
            entry['latency_ms'] = _percentiles((recv[sel] - ts) * 1e-6)
        topics[topic] = entry
    chain = {}
    for up, down in CHAIN:
        if up not in stamps or down not in stamps:
            continue
        sent = np.setdiff1d(stamps[up], withheld) if down == '/fsm/dac' else stamps[up]
        missing = np.setdiff1d(sent, stamps[down]).size
        chain[f'{up} -> {down}'] = int(missing)
    # RMSE of the pointing error α (Eq 21-22) of /lct/attitude against /truth/attitude
    t_l, q_l = convert.quaternion_batch(monitor.msgs.get('/lct/attitude', []))
    t_r, q_r = convert.quaternion_batch(monitor.msgs.get('/truth/attitude', []))
    common, il, ir = np.intersect1d(t_l, t_r, return_indices=True)
    keep = (common >= t0) & (common <= t1)
    il, ir = il[keep], ir[keep]
    rmse = None
    if il.size:
        alpha = pointing_error_angle(q_l[il] / np.linalg.norm(q_l[il], axis=1, keepdims=True),
                                     q_r[ir] / np.linalg.norm(q_r[ir], axis=1, keepdims=True))
        rmse = float(np.degrees(np.sqrt(np.mean(alpha ** 2))))
    nodes = {name: status_to_dict(st) for name, st in monitor.diagnostics.items()}
    fsm = nodes.get('fsm_commander', {}).get('values', {})
    return {
        'topics': topics,
        'chain_lost': chain,
        'rmse_alpha_deg': rmse,
        'rmse_alpha_samples': int(il.size),
        'fsm_saturated': _int(fsm.get('saturated')),
        'fsm_commands': _int(fsm.get('commands')),
        'stale_commands_withheld': _int(fsm.get('stale_commands_withheld')),
        # measured by the commander as each command is sent (gyro stamp -> /fsm/command)
        'latency_ms': {k.split('/')[1]: _num(v) for k, v in fsm.items()
                       if k.startswith('latency_ms/')} or None,
        'nodes': nodes,
        # inputs each node refused (malformed, duplicate or backwards stamps, ...): a second
        # graph's stream on an input would show here
        'rejected': {name: _int(d.get('values', {}).get('rejected'))
                     for name, d in nodes.items() if 'rejected' in d.get('values', {})},
        'epoch_ns': epoch_ns,
        'duration_s': duration_s,
        'window_s': [0.0, (t1 - t0) * 1e-9],
        'parameters': params,
    }


def _num(v):
    try:
        return round(float(v), 3)
    except (TypeError, ValueError):
        return None


def _int(v):
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def _percentiles(x_ms: np.ndarray) -> dict:
    if x_ms.size == 0:
        return {}
    return {'median': round(float(np.median(x_ms)), 3),
            'p99': round(float(np.percentile(x_ms, 99)), 3),
            'max': round(float(np.max(x_ms)), 3), 'n': int(x_ms.size)}


def offline_reference(params: dict, window_s) -> dict:
    """RMSE α of the offline simulation of the same scenario, seed and rates (batch code)."""
    return offline_pipeline(params, window_s)
