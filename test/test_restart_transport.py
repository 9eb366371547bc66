"""The Fast DDS profile that makes a restart after a crash quick (docs/nodes.md, "Where a
restart's time goes"): user data on UDPv4, participant announcements every 0.2 s.

A process restarted after SIGKILL takes the killed one's port numbers. With Fast DDS's
shared-memory transport for user data, a running writer kept pushing into the killed reader's
orphaned shared-memory port until its port watchdog (1 s period) noticed: the restarted reader
had matched but received nothing for 1-2 s (measured by ``scripts/benchmark.py discovery``; a
time, so not asserted here). These tests check that the shipped profile carries the settings
and that rmw applies them: a participant on it listens on no shared-memory port, while the same
profile without its locator list does (the control that shows the check can fail).
"""
from __future__ import annotations

import ast
from pathlib import Path
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from ros_helpers import ROOT, SCRIPT_HEAD, child_env

from lct_ff import env as lenv

pytestmark = pytest.mark.ros

NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
TOPIC = '/restart_transport/samples'


def _duration_s(elem) -> float:
    sec = elem.find('f:sec', NS)
    nsec = elem.find('f:nanosec', NS)
    return (int(sec.text) if sec is not None else 0) + (
        int(nsec.text) * 1e-9 if nsec is not None else 0.0)


def test_shipped_profile_user_data_on_udp_and_announcements_every_0_2_s():
    root = ET.parse(lenv.fastdds_profile_path()).getroot()
    rtps = root.find("f:participant[@is_default_profile='true']/f:rtps", NS)
    locators = rtps.findall('f:defaultUnicastLocatorList/f:locator', NS)
    # one UDPv4 locator on every interface: no shared-memory locator is advertised
    assert len(locators) == 1
    assert [child.tag.split('}')[1] for child in locators[0]] == ['udpv4']
    assert locators[0].find('f:udpv4/f:address', NS).text == '0.0.0.0'
    disc = rtps.find('f:builtin/f:discovery_config', NS)
    announce_s = _duration_s(disc.find('f:leaseAnnouncement', NS))
    lease_s = _duration_s(disc.find('f:leaseDuration', NS))
    assert announce_s == pytest.approx(0.2)
    # a live participant is taken for dead only after 25 announcements in a row are missed
    assert lease_s == 5.0 and lease_s / announce_s >= 25


def test_observer_profile_is_the_shipped_one_without_its_locator_list():
    """The observers' profile (the recorder, the bridge, lct-ff, test probes) receives user
    data over Fast DDS's default transports, shared memory first, whose deep queue a stalled
    reader needs (nothing recorded lost); every other setting is the chain's."""
    def canonical(path, drop_locators):
        root = ET.parse(path).getroot()
        rtps = root.find("f:participant[@is_default_profile='true']/f:rtps", NS)
        found = rtps.findall('f:defaultUnicastLocatorList', NS)
        if drop_locators:
            assert len(found) == 1
            rtps.remove(found[0])
        else:
            assert found == []
        return ET.canonicalize(ET.tostring(root), strip_text=True)
    assert (canonical(lenv.fastdds_profile_path(True), False)
            == canonical(lenv.fastdds_profile_path(), True))


_MAPS_SCRIPT = SCRIPT_HEAD + r'''
from std_msgs.msg import Int64
rclpy.init()
node = rclpy.create_node('restart_transport_maps')
pub = node.create_publisher(Int64, {topic!r}, 10)
sub = node.create_subscription(Int64, {topic!r}, lambda m: None, 10)
rclpy.spin_once(node, timeout_sec=0.2)
maps = open('/proc/self/maps').read()
print(sorted({{ln.split()[-1] for ln in maps.splitlines() if '/dev/shm/fastrtps_port' in ln}}))
'''


def _own_shm_ports(profile: Path) -> list[str]:
    """The shared-memory ports a participant on ``profile`` maps, discovering no one (so
    only its own listening ports can be among them)."""
    env = {**child_env(), 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'}
    out = subprocess.run([sys.executable, '-c', _MAPS_SCRIPT.format(root=str(ROOT),
                                                                    topic=TOPIC)],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])   # a printed list of paths


@pytest.mark.skipif(not Path('/proc/self/maps').is_file(), reason='needs /proc (Linux)')
def test_rmw_applies_the_profile_no_shared_memory_port(tmp_path):
    shipped = lenv.fastdds_profile_path()
    assert _own_shm_ports(shipped) == []
    # control, and the observers' profile: without the locator list a participant listens on a
    # shared-memory port of its own (Fast DDS's default), so the check above can fail
    shm = tmp_path / 'shm_profile.xml'
    shm.write_text(re.sub(r'<defaultUnicastLocatorList>.*?</defaultUnicastLocatorList>', '',
                          shipped.read_text(), flags=re.S))
    assert any(re.search(r'fastrtps_port\d+$', p) for p in _own_shm_ports(shm))
    observer = tmp_path / 'observer.xml'     # a copy: the child's apply_safe_defaults would
    observer.write_text(lenv.fastdds_profile_path(observer=True).read_text())  # swap the path
    assert any(re.search(r'fastrtps_port\d+$', p) for p in _own_shm_ports(observer))
