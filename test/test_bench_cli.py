"""``lct-ff bench --composed`` end to end through the CLI: all nodes in one process, the JSON
summary has the documented shape, the run loses nothing and stops cleanly."""
import json
import subprocess
import sys

import pytest
from ros_helpers import CLI_CODE, ROOT

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_composed_bench_through_the_cli(tmp_path):
    out = tmp_path / 'summary.json'
    res = subprocess.run([sys.executable, '-c', CLI_CODE, 'bench', '--composed', '--duration',
                          '8', '--json', str(out), '--no-record', '--quiet',
                          '--run-dir', str(tmp_path / 'run')],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert 'pointing error RMSE' in res.stdout and '/fsm/command' in res.stdout
    s = json.loads(out.read_text())
    assert s['mode'] == 'composed' and s['exit_codes'] == {'composed': 0}
    assert set(s['cpu_percent_of_one_core']) == {'composed'}
    for topic in ('/gyro/rate_raw', '/gyro/rate', '/lct/attitude', '/fsm/command'):
        e = s['topics'][topic]
        assert {'rate_hz', 'count'} <= set(e)
        assert e['lost'] == 0 and e['count'] == e['expected'] >= 7.7 * 200, (topic, e)
    assert s['chain_lost'] == {k: 0 for k in s['chain_lost']}
    # same scenario and seed offline: the estimates are the same samples (see test_bench.py)
    assert s['rmse_alpha_deg'] == pytest.approx(s['rmse_alpha_offline_deg'], rel=0.01)
    assert s['fsm_saturated'] is not None and s['latency_ms']['n'] > 0
