"""Two benches in one ROS domain at once, each in its own namespace (``lct-ff bench --namespace``):
both run at full rate, lose nothing and hear nothing of the other; ``lct-ff topic list`` sees
both graphs complete while they run.

Crosstalk would show in each run's own figures: a second stream on a node's input doubles its
counts or is rejected by the stamp gate (``rejected`` on /diagnostics), and the estimate would
no longer match the offline simulation of its own scenario and seed.

The graphs run at 50 Hz (``--rate-hz 50``): what is proven here is isolation, which does not
depend on the rate, and two 200 Hz graphs overload this 2-core host: one 200 Hz graph's nodes
take 0.65 core, the bench process watching it (a subscription per topic) about as much again
(15.6 s of CPU in a 15.8 s ``lct-ff bench --duration 10`` at load 8, set-up and offline twin
included), so two need more than the two cores. At 200 Hz the commanders fell ~0.2 s behind
their samples, withheld most commands as stale and once, at a high load, dropped 245 samples
from their bounded /lct/attitude queues, which this test cannot tell from crosstalk. At 50 Hz
the nodes of both graphs take 0.6 core together (0.27-0.30 each, measured here and by this
test's runs), their monitors a quarter of the 200 Hz traffic: a loaded host still carries
them without loss, and the zero-loss, exact-count and isolation assertions stay as they were.
The lossless 200 Hz chain is proven by test_bench.py, one graph at a time. No FF-off rerun
(``--no-ff-off-run``): it is not what this test is about.
"""
import json
import subprocess
import sys
import time

import pytest
from ros_helpers import CLI_CODE, ROOT, RosTestContext, run_cli

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STREAMS = ('/gyro/rate_raw', '/gyro/rate', '/lct/attitude', '/fsm/command', '/fsm/dac')
RATE_HZ = 50


@pytest.mark.timeout(400)
def test_two_namespaced_benches_in_one_domain(tmp_path):
    procs = {}
    for ns in ('sat_a', 'sat_b'):
        procs[ns] = subprocess.Popen(
            # 14 node processes start at once: more than the default 90 s on a loaded host
            [sys.executable, '-c', CLI_CODE, 'bench', '--namespace', ns, '--duration', '20',
             '--rate-hz', str(RATE_HZ), '--no-ff-off-run',
             '--startup-timeout', '240',
             '--json', str(tmp_path / f'{ns}.json'), '--no-record', '--quiet',
             '--output-dir', str(tmp_path / ns)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ros = RosTestContext('two_benches_probe')
    try:
        # both graphs are up: each namespace's commander publishes
        ros.wait(lambda: all(ros.node.count_publishers(f'/{ns}/fsm/command') == 1
                             for ns in procs) or any(p.poll() is not None
                                                     for p in procs.values()),
                 240.0, 'both benches running')
        assert all(p.poll() is None for p in procs.values()), 'a bench ended early'
        expected = [f'/{ns}{topic}' for ns in procs
                    for topic in STREAMS + ('/adcs/attitude', '/truth/attitude', '/gyro/bias')]
        # the graphs are complete to a participant that has been listening (this probe) ...
        ros.wait(lambda: all(ros.node.count_publishers(t) == 1 for t in expected),
                 60.0, 'every topic of both graphs discovered by the probe')

        def missing(listing):
            lines = listing.stdout.splitlines()
            return [t for t in expected
                    if not any(ln.startswith(f'{t} [') and ' 1 publisher(s)' in ln
                               for ln in lines)]
        # ... and to the CLI, a new participant: Fast DDS announces the two graphs'
        # endpoints one after another, and on a loaded host a gap between two announcements
        # can outlast a 1 s quiet period (CI once listed 9 of the 16 /diagnostics publishers).
        # 3 s of quiet, and one more listing while both benches still run if that was not enough
        listing = run_cli('topic', 'list', '-v', '--settle', '3', timeout=120)
        assert listing.returncode == 0, listing.stderr
        if missing(listing) and all(p.poll() is None for p in procs.values()):
            listing = run_cli('topic', 'list', '-v', '--settle', '3', timeout=120)
        assert not missing(listing), (missing(listing), listing.stdout)
        # (the root names may be busy: another test run on this host can share the domain,
        # which is what namespaces are for)
    finally:
        ros.close()
        outs = {}
        deadline = time.monotonic() + 300
        for ns, p in procs.items():
            try:
                outs[ns] = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                outs[ns] = p.communicate()
    for ns, p in procs.items():
        out, err = outs[ns]
        assert p.returncode == 0, (ns, out[-3000:] + err[-3000:])
        # the run directory is the one asked for, and said at the end
        assert out.rstrip().endswith(f'run written to {tmp_path / ns}'), out[-500:]
        s = json.loads((tmp_path / f'{ns}.json').read_text())
        assert s['namespace'] == f'/{ns}'
        for topic in STREAMS[:-1]:
            e = s['topics'][topic]
            # every sample of its own grid, once: nothing lost, nothing of the other graph
            assert e['lost'] == 0 and e['count'] == e['expected'] >= 19.7 * RATE_HZ, (ns, topic, e)
            assert e['duplicates'] == 0, (ns, topic, e)
        # /fsm/dac is the copy of what reached the actuator: fsm_commander withholds a command
        # older than its stale limit (20 ms), which a loaded host can make them, so it may
        # have fewer; never one twice or off the grid
        dac = s['topics']['/fsm/dac']
        assert dac['duplicates'] == 0 and dac['count'] + dac['lost'] == dac['expected']
        chain = {k: v for k, v in s['chain_lost'].items() if not k.endswith('/fsm/dac')}
        assert chain == {k: 0 for k in chain}
        assert s['rejected'] == {k: 0 for k in s['rejected']}, (ns, s['rejected'])
        # against the twin as published: samples that reached the propagator before their
        # (late) update are on their previous arc, exactly (test_bench.py)
        match = s['offline_match']
        assert match['published_before_update'] + match['other_differences'] == round(
            (1 - match['fraction_equal_1e-9_rad']) * match['samples']), match
        assert s['rmse_alpha_deg'] == pytest.approx(
            match['rmse_alpha_offline_as_published_deg'], rel=0.01), match
        print(ns, 'CPU % of one core:', s['cpu_percent_total'], s['cpu_percent_of_one_core'])


@pytest.mark.timeout(200)
def test_a_stray_publisher_on_the_graphs_topics_is_named(tmp_path):
    """A node outside the graph that publishes one of its topics (a second bench in the same
    namespace, a node left running) is found when the graph forms, named in the summary
    (``foreign_publishers``) and warned about: its samples would mix with the run's."""
    from geometry_msgs.msg import QuaternionStamped

    from lct_ff.bench import BenchGraph, BenchOptions
    ros = RosTestContext('stray_adcs')
    try:
        ros.publisher(QuaternionStamped, '/stray_check/adcs/attitude')
        opts = BenchOptions(duration_s=5.0, namespace='stray_check', run_dir=tmp_path,
                            quiet=True)
        with BenchGraph(opts) as g:
            pass                                   # formed: checked once already
        assert g.foreign == {'/adcs/attitude': {'/stray_adcs'}}
        assert set(g.exit_codes.values()) == {0}
    finally:
        ros.close()
