"""The bench split over two hosts: two network namespaces joined by a veth pair (as root).

The bench PC (adcs_source, gyro_driver, recorder) and the terminal PC (gyro_calibrator,
attitude_propagator, fsm_commander) discover each other through ROS_STATIC_PEERS only, with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Checked: every stream at its rate with nothing lost
on the terminal PC and in the recorder's bag on the bench PC (read back by rosbags); the data
really crossed the veth (captured on both ends: at least one unicast packet per sample that
crosses); nothing multicast, broadcast, IPv6 or ARP anywhere; nothing but RTPS (and the ICMP
answers to discovery probes, and IP fragments) on the wire; nothing with the veth's addresses
on the machine's own interfaces; and the namespaces are gone afterwards, also when a run
fails. Skipped, saying why, only where namespaces cannot be created (not root, no iproute2 or
tcpdump). The cross-host latency is a figure for docs/bench.md (scripts/two_hosts.py), not a
timed assertion.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from lct_ff.bench.netns import HostPair, unavailable_reason

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REASON = unavailable_reason()
needs_netns = pytest.mark.skipif(REASON is not None, reason=f'two hosts: {REASON}')

RATE_HZ = 200.0
DURATION_S = 10.0
#: streams at the gyro rate
STREAMS = ('/truth/attitude', '/gyro/rate_raw', '/gyro/rate', '/lct/attitude', '/fsm/command',
           '/fsm/dac')
#: topics whose every sample crosses the veth at least once (bench -> terminal for the first
#: two; terminal -> bench, to the recorder, for the others)
CROSSING = ('/truth/attitude', '/gyro/rate_raw', '/gyro/rate', '/lct/attitude',
            '/fsm/command', '/fsm/dac')


def _namespaces() -> str:
    return subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout


@pytest.fixture(scope='module')
def split(tmp_path_factory):
    from lct_ff.bench.two_hosts import format_result, run_two_hosts
    r = run_two_hosts(DURATION_S, RATE_HZ, tmp_path_factory.mktemp('two_hosts'),
                      baseline=False)
    print(format_result(r))
    return r


@needs_netns
@pytest.mark.timeout(300)
def test_every_stream_at_rate_without_loss_across_the_split(split):
    s = split['split']
    grid = int(round((DURATION_S - 0.2) * RATE_HZ)) + 1   # the run less its last 0.2 s
    for topic in STREAMS:
        e = s['topics'][topic]
        assert e['lost'] == 0, (topic, e, s['nodes'])
        assert e['duplicates'] == 0, (topic, e)
        if topic == '/fsm/dac':
            # a command older than the commander's stale limit is withheld (never sent); on
            # a busy host that can be many: sent + withheld is every sample
            assert e['count'] + e.get('withheld', 0) == grid, (topic, e)
            continue
        assert e['rate_hz'] == pytest.approx(RATE_HZ, rel=1e-3), (topic, e)
        # every grid sample is there
        assert e['count'] == e['expected'] == grid, (topic, e)
    assert s['topics']['/adcs/attitude']['lost'] == 0
    assert s['topics']['/adcs/attitude']['count'] >= int(DURATION_S) - 1
    assert all(v == 0 for v in s['chain_lost'].values()), (s['chain_lost'], s['nodes'])
    assert set(s['exit_codes'].values()) == {0}, s['exit_codes']
    assert s['host_of']['gyro_driver'] == 'bench' and s['host_of']['fsm_commander'] == \
        'terminal'
    # the commander measured the latency of every command it sent (to /fsm/dac)
    assert s['latency_ms']['n'] >= s['topics']['/fsm/dac']['count'] > 0


@needs_netns
@pytest.mark.timeout(300)
def test_recorder_on_the_bench_pc_holds_every_sample(split):
    """The terminal's outputs come back over the veth to the recorder, losslessly: every
    sample the terminal's monitor received is in the bench PC's bag."""
    rec = split['split']['recorder']
    for topic, e in rec.items():
        assert e['lost'] == 0 and e['count'] >= e['expected'] > 0, (topic, e)
        if topic != '/fsm/dac':
            assert e['expected'] == split['split']['topics'][topic]['count'], (topic, e)


@needs_netns
@pytest.mark.timeout(300)
def test_the_data_crossed_the_veth_as_unicast_rtps_only(split):
    s, caps = split['split'], split['captures']
    crossing = sum(s['topics'][t]['count'] for t in CROSSING)
    assert split['split']['host_of']['optical_head'] == 'bench'
    for role in ('bench', 'terminal'):
        c = caps[role]
        for key in ('multicast', 'broadcast', 'not_ipv4', 'foreign', 'other_interface',
                    'unparsed', 'other'):
            assert c[key] == 0, (role, key, c['examples'])
        assert c['ethertypes'] == {'IPv4': c['packets']}
        # not shared memory: at least one unicast packet on the wire per crossing sample
        assert c['veth_unicast'] >= crossing, (role, c['veth_unicast'], crossing)
        assert c['rtps'] > 0
    # each host has its loopback and its veth end, nothing else
    for role, names in split['interfaces'].items():
        assert len(names) == 2 and 'lo' in names, (role, names)


@needs_netns
@pytest.mark.timeout(300)
def test_nothing_on_the_machines_own_interfaces_and_namespaces_removed(split):
    assert split['captures']['machine']['packets'] == 0, split['captures']['machine']
    assert split['namespaces_left'] == []
    for ns in split['namespaces'].values():
        assert ns not in _namespaces()
    assert split['discovery']['bench']['ROS_STATIC_PEERS'] == split['addresses']['terminal']
    assert split['discovery']['terminal']['ROS_STATIC_PEERS'] == split['addresses']['bench']
    assert {d['ROS_AUTOMATIC_DISCOVERY_RANGE'] for d in split['discovery'].values()} == \
        {'LOCALHOST'}


@needs_netns
@pytest.mark.timeout(60)
def test_namespaces_and_processes_cleaned_up_when_a_run_fails():
    pair = HostPair(('bench', 'terminal'), '10.77.9.0/24')
    with pytest.raises(RuntimeError, match='boom'):
        with pair:
            assert pair.exists() == {'bench': True, 'terminal': True}
            assert pair.interfaces('bench') == sorted(['lo', pair.ifname['bench']])
            sleeper = pair.popen('terminal', [sys.executable, '-c',
                                              'import time; time.sleep(600)'],
                                 stderr=subprocess.DEVNULL)
            # the two ends reach each other, and only each other
            route = pair.run('bench', [sys.executable, '-c', (
                'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); '
                f's.connect(("{pair.addr["terminal"]}", 9)); print(s.getsockname()[0])')])
            assert route.stdout.strip() == pair.addr['bench']
            raise RuntimeError('boom')
    assert sleeper.poll() is not None
    assert pair.exists() == {'bench': False, 'terminal': False}
    assert pair.ns['bench'] not in _namespaces()


@needs_netns
@pytest.mark.timeout(120)
def test_discovery_crosses_only_through_the_static_peers():
    """LOCALHOST discovery alone never reaches the other host; with ROS_STATIC_PEERS (the
    other host's address) a plain publisher reaches a subscriber there."""
    from lct_ff.bench.two_hosts import probe_discovery
    with HostPair(('bench', 'terminal'), '10.77.8.0/24') as pair:
        assert probe_discovery(pair, static_peers=False, seconds=5.0) == 0
        assert probe_discovery(pair, static_peers=True, seconds=5.0) > 0


def test_bad_subnet_and_names_are_refused_naming_them():
    from lct_ff.errors import LctFfError
    with pytest.raises(LctFfError, match=r"subnet '8\.8\.8\.0/24' is not a private range"):
        HostPair(subnet='8.8.8.0/24')
    with pytest.raises(LctFfError, match='expected an IPv4 network'):
        HostPair(subnet='10.77.0.0/31')
    with pytest.raises(LctFfError, match="names \\('a', 'a'\\)"):
        HostPair(names=('a', 'a'))
