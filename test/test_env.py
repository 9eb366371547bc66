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
