"""The simulated bench as separate processes (real rclpy over Fast DDS): rates, no loss,
agreement with the offline simulation, clean stop; and a propagator killed mid-run recovers
at the next ADCS update."""
import os
from pathlib import Path
import signal
import time

import numpy as np
import pytest
from ros_helpers import holds_wakeup_request, other_wakeup_request_held, wakeup_limit_in_force_us

from lct_ff.bench import BenchGraph, BenchOptions, format_summary, run_bench
from lct_ff.core.propagation import quaternion_propagation_batch
from lct_ff.core.quaternion import pointing_error_angle, quat_angle
from lct_ff.ros import convert

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]

STREAMS_200HZ = ['/truth/attitude', '/gyro/rate_raw', '/gyro/rate', '/lct/attitude',
                 '/fsm/command', '/fsm/dac']


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp('bench')
    mask = os.sched_getaffinity(0)
    # the estimator experiment on the paper's Section IV.A motion (the default bench is the HIL
    # experiment: test_bench_pointing.py)
    s = run_bench(BenchOptions(config=ROOT / 'config' / 'bench_paper.yaml', duration_s=20.0,
                               run_dir=run_dir, quiet=True))
    s['_mask_before_after'] = (mask, os.sched_getaffinity(0))
    return s


def test_chain_placement_and_the_callers_cpu_mask_restored(summary):
    """Default placement ('auto'): the chain on the last CPU, the rest elsewhere; the bench
    process watched from the other CPUs during the run and has its own mask back after it."""
    before, after = summary['_mask_before_after']
    assert after == before
    place = summary['placement']
    if len(before) >= 2:
        assert place['chain_cpus'] == [max(before)]
        assert place['other_cpus'] == sorted(before - {max(before)})
    else:
        assert place['chain_cpus'] == [] and place['other_cpus'] == []


def test_cpu_wakeup_latency_held_for_the_run_or_refusal_reported(summary):
    """The bench's default PM QoS request (0 us) is held during the run (or its refusal is in
    the summary) and released afterwards."""
    place = summary['placement']
    if place['cpu_wakeup_latency_us'] is None:
        assert 'refused' in place['cpu_wakeup_latency'], place
    else:
        assert place['cpu_wakeup_latency_us'] == 0
        assert place['cpu_wakeup_latency'].endswith('held (/dev/cpu_dma_latency; idle CPUs poll)')
    # released with the bench: this process no longer holds the request (the limit in force
    # may still be another process's, e.g. a concurrent test run's bench: compared only when
    # no other request is held, 2e9 us being the kernel's 'no limit')
    assert not holds_wakeup_request()
    limit = wakeup_limit_in_force_us()
    assert limit in (None, 2_000_000_000) or other_wakeup_request_held(), limit


def test_every_topic_at_nominal_rate_without_loss(summary):
    print(format_summary(summary))
    for topic in STREAMS_200HZ:
        e = summary['topics'][topic]
        # stamps lie on the exact sample grid, so a lossless stream has the nominal rate to
        # rounding; a single lost sample would show in 'lost'
        assert e['lost'] == 0, (topic, e)
        assert e['duplicates'] == 0, (topic, e)
        # (commands withheld as stale are not published on /fsm/dac by design, and not
        # expected there: a host stall shows as 'withheld', never as 'lost')
        assert e['count'] == e['expected'], (topic, e)
        assert e['count'] + e.get('withheld', 0) >= 19.7 * 200, (topic, e)
        # (with withheld commands the published stamps have holes by design; count ==
        # expected above already says every other stamp of the grid is there)
        if not e.get('withheld'):
            assert e['rate_hz'] == pytest.approx(200.0, rel=1e-6), (topic, e)
    for topic in ('/adcs/attitude', '/gyro/bias'):
        e = summary['topics'][topic]
        assert e['lost'] == 0 and e['count'] == e['expected'] == 20, (topic, e)


def test_no_message_lost_between_nodes(summary):
    assert summary['chain_lost'] == {k: 0 for k in summary['chain_lost']}


def test_nodes_stop_cleanly_and_report_health(summary):
    assert summary['exit_codes'] == {name: 0 for name in summary['exit_codes']}
    assert set(summary['nodes']) >= {'adcs_source', 'gyro_driver', 'gyro_calibrator',
                                     'attitude_propagator', 'fsm_commander'}
    for name, status in summary['nodes'].items():
        assert status['values']['rejected'] == '0', (name, status)
    assert summary['nodes']['attitude_propagator']['level'] == 'OK'


def test_error_matches_offline_simulation_of_same_scenario_and_seed(summary):
    """The graph runs the same arithmetic on the same samples as the batch code, so every
    estimate is the offline twin's but for arrival order: the streams have no order between
    them, and a gyro sample that reaches the propagator before the ADCS update stamped at or
    before it is published on the previous arc (then re-propagated; what was published
    stays). At 1 Hz updates on an idle host that is the sample at an update's own stamp now and
    then; on a loaded host an update can come tenths of a second late (87 samples in one arc
    at load 12). Each such sample must be the offline twin's estimate of that *previous* arc
    (propagated across the update without a reset) to 1e-9 rad, in the leading run of its arc;
    every other sample the twin's own estimate to 1e-9 rad, whatever the load.
    """
    match = summary['offline_match']
    assert match['samples'] == summary['rmse_alpha_samples'] >= 19.7 * 200
    # the calibrator's online bias never changed in this run (offline: no interval accepted on
    # the paper's swing), so an update late at the calibrator changes no rate the propagator
    # gets: arrival order acts on the propagator alone
    assert summary['offline']['bias_updates_accepted'] == 0, summary['offline']
    assert match['other_differences'] == 0, match
    n_diff = round((1 - match['fraction_equal_1e-9_rad']) * match['samples'])
    assert n_diff == match['published_before_update'], match
    assert match['late_arcs'] <= summary['topics']['/adcs/attitude']['count'], match
    # such a sample is off by the gyro-only drift of its previous arc, a second and the
    # update's delay (~0.05 deg here)
    assert match['max_difference_deg'] < 0.1
    # and the RMSE α is the twin's as published (late samples on their previous arc), to
    # 1e-6: the truth the ADCS source publishes and the twin's agree to ~1e-9 of the RMSE.
    # Equal to the twin's own when no update was late. (It was compared with the twin's own
    # within 1 %, which late samples on a loaded host exceed: 38 of 2361 samples in two arcs
    # of a source held back 0.2-0.4 s raised it by 5.5 %, every one of them accounted for.)
    assert summary['rmse_alpha_deg'] == pytest.approx(
        match['rmse_alpha_offline_as_published_deg'], rel=1e-6)
    if not match['published_before_update']:
        assert match['rmse_alpha_offline_as_published_deg'] == summary['rmse_alpha_offline_deg']


def test_fsm_commands_counted(summary):
    # the paper's motion swings the body by degrees against a fixed target: the mechanical
    # range limit must act, and every command is counted by the commander
    assert summary['fsm_commands'] >= 19 * 200
    assert 0 < summary['fsm_saturated'] <= summary['fsm_commands']


def test_killed_propagator_resumes_from_the_histories(tmp_path):
    """SIGKILL and restart of the propagator: it resumes from the latest update and the gyro
    samples since, taken from the publishers' transient-local histories, or from a live update
    if that comes first (it used to wait for the next update in every case); either way its
    estimates are the batch propagation of the inputs it got."""
    opts = BenchOptions(duration_s=60.0, run_dir=tmp_path, quiet=True)
    with BenchGraph(opts) as g:
        mon = g.monitor
        lct, adcs = mon.msgs['/lct/attitude'], mon.msgs['/adcs/attitude']
        assert g.spin_until(lambda: len(adcs) >= 2 and len(lct) > 300, 30.0)
        g.kill('attitude_propagator', signal.SIGKILL)
        t_kill = time.time_ns()
        n_before = len(lct)
        g.start('attitude_propagator')
        # it must come back: estimates resume (4 s of them, so that at least two whole arcs
        # between 1 Hz updates fall inside what the monitor receives)
        assert g.spin_until(lambda: len(lct) > n_before + 800, 30.0), g.log_text(
            'attitude_propagator')
        new = [m for m in lct[n_before:] if convert.stamp_to_ns(m.header.stamp) > t_kill]
        t_adcs, q_adcs = convert.quaternion_batch(adcs)
        assert new, f'no estimate stamped after the kill among {len(lct) - n_before} new ones'
        # it logged how it started: from the histories, or on a live update that came first
        # (discovery decides which; test_nodes_restart.py proves the resume exact)
        log = g.log_text_full('attitude_propagator').split('[attitude_propagator]: spinning')
        assert ('start-up: resumed from the history' in log[-1]
                or 'start-up: the node publishes on live data' in log[-1]), log[-1]
        # After the restart its estimates are the batch propagation (Eq 6-7, reset at every
        # ADCS update) of the very inputs the graph carried, /adcs/attitude and /gyro/rate as
        # the monitor received them, from its first one on: the arc it was restarted in is
        # either complete from the histories (the update, a gyro sample before it and every
        # one since) or not published at all (skipped_partial_arc). (Not the offline twin's:
        # a calibrator that gets an update after gyro samples past its stamp corrects those
        # with the previous bias, a difference of the calibrator's, not of the restart: 4e-5
        # deg in an arc whose update the monitor had on time, in a run beside another suite.)
        # One exception the live graph cannot avoid: the samples the gyro stream delivered
        # before their arc's update reached the propagator (the streams have no order
        # between them) are published on the previous arc, then re-propagated; within 0.1 s
        # of the update on this host unless the update came late (a stalled source: the
        # monitor received one 0.82 s after its stamp in a loaded run).
        # Every estimate is also checked against the truth below.
        t_new, q_new = convert.quaternion_batch(new)
        t_rate, w_rate = convert.vector3_batch(mon.msgs['/gyro/rate'])
        q_in = quaternion_propagation_batch((t_adcs - g.epoch_ns) * 1e-9, q_adcs,
                                            (t_rate - g.epoch_ns) * 1e-9, w_rate)
        common, i_new, i_in = np.intersect1d(t_new, t_rate, return_indices=True)
        assert common.size >= 0.95 * t_new.size, (common.size, t_new.size)
        ang_deg = np.degrees(quat_angle(q_new[i_new], q_in[i_in]))
        arc = np.searchsorted(t_adcs, common, side='right') - 1
        assert arc.min() >= 0
        delay_ns = np.asarray(mon.recv_ns['/adcs/attitude']) - t_adcs
        on_time = (delay_ns - np.median(delay_ns) < 50_000_000)[arc]
        settled = common - t_adcs[arc] >= 100_000_000
        exact = on_time & settled
        assert np.unique(arc[exact]).size >= 2, ('fewer than two whole arcs on time after the '
                                                 'restart', (delay_ns * 1e-9).round(3))
        assert ang_deg[exact].max() < np.degrees(1e-9), (
            ang_deg[exact].max(), 'in arcs', np.unique(arc[exact & (ang_deg > 1e-7)]),
            'of', np.unique(arc[exact]), 'first estimate', (common[0] - g.epoch_ns) * 1e-9)
        # and its estimates after the restart are as accurate as before (vs the reference)
        t_ref, q_ref = convert.quaternion_batch(mon.msgs['/truth/attitude'])
        common, i_new, i_ref = np.intersect1d(t_new, t_ref, return_indices=True)
        assert common.size >= 150, f'{common.size} estimates with a reference sample'
        alpha = pointing_error_angle(q_new[i_new], q_ref[i_ref])
        # gyro-only drift over < 1 s with the paper's noise is ~0.02 deg RMS
        assert np.degrees(alpha.max()) < 0.2
    assert g.exit_codes['attitude_propagator'] == 0
