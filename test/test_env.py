"""The environment helper fills in safe defaults and never overrides an explicit setting."""
import sys

import pytest

from lct_ff import env as lenv
from lct_ff.errors import LctFfError


def test_defaults_on_empty_environment(tmp_path):
    e = lenv.apply_safe_defaults({}, domain_id=42)
    assert e['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert e['AMENT_PREFIX_PATH'] == sys.prefix
    assert e['ROS_DOMAIN_ID'] == '42'
    assert e['FASTRTPS_DEFAULT_PROFILES_FILE'].endswith('fastdds_profile.xml')
    assert lenv.fastdds_profile_path().is_file()
    assert e['ROS_LOG_DIR']


def test_each_role_gets_its_shipped_profile_and_an_operators_file_wins(tmp_path):
    chain, observer = str(lenv.fastdds_profile_path()), str(lenv.fastdds_profile_path(True))
    assert chain != observer and lenv.fastdds_profile_path(True).is_file()
    e = lenv.apply_safe_defaults({}, observer=True)
    assert e['FASTRTPS_DEFAULT_PROFILES_FILE'] == observer
    # a node started from an observer's environment (lct-ff bench, a test) gets the chain's,
    # and an observer started from a node's the observer's
    child = lenv.apply_safe_defaults({'FASTRTPS_DEFAULT_PROFILES_FILE': observer})
    assert child['FASTRTPS_DEFAULT_PROFILES_FILE'] == chain
    child = lenv.apply_safe_defaults({'FASTRTPS_DEFAULT_PROFILES_FILE': chain}, observer=True)
    assert child['FASTRTPS_DEFAULT_PROFILES_FILE'] == observer
    own = str(tmp_path / 'site.xml')
    for role in (False, True):
        e = lenv.apply_safe_defaults({'FASTRTPS_DEFAULT_PROFILES_FILE': own}, observer=role)
        assert e['FASTRTPS_DEFAULT_PROFILES_FILE'] == own


def test_only_the_recorder_and_the_bridge_observe():
    from lct_ff.ros.runner import OBSERVER_NODES
    assert OBSERVER_NODES == {'recorder', 'live_bridge'}


def test_explicit_settings_win():
    given = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF', 'ROS_LOG_DIR': '/x', 'ROS_DOMAIN_ID': '7',
             'AMENT_PREFIX_PATH': '/opt/y'}
    e = lenv.apply_safe_defaults(dict(given), domain_id=42)
    for k, v in given.items():
        assert e[k] == v


@pytest.mark.parametrize('bad', [-1, 102, 232])
def test_domain_id_range(bad):
    with pytest.raises(LctFfError, match=str(bad)):
        lenv.apply_safe_defaults({}, domain_id=bad)


def test_domain_id_for_run_in_range_and_distinct():
    ids = {lenv.domain_id_for_run(seed) for seed in range(90)}
    assert ids == set(range(10, 100))


def test_this_test_run_is_on_localhost_with_its_own_domain():
    import os
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert int(os.environ['ROS_DOMAIN_ID']) == lenv.domain_id_for_run()
