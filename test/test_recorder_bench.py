"""End to end: ``lct-ff bench`` records its run (recorder in the graph), then ``lct-ff
analyze`` and ``lct-ff regress`` work on that bag as a user runs them."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from ros_helpers import run_cli

from lct_ff.bag import bag_info

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_bench_records_then_regress_and_analyze(tmp_path):
    bag = tmp_path / 'run'
    out = run_cli('bench', '--duration', '2', '--no-offline', '--no-ff-off-run', '--quiet',
                  '--record', str(bag),
                  '--run-dir', str(tmp_path / 'rundir'), timeout=200)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert f'bag: {bag}' in out.stdout
    info = bag_info(bag)
    for t in ('/gyro/rate_raw', '/adcs/attitude', '/truth/attitude', '/gyro/rate',
              '/lct/attitude', '/fsm/command', '/fsm/dac', '/gyro/bias'):
        assert info.topics[t].message_count > 0, t
    reg = run_cli('regress', str(bag), '--json', str(tmp_path / 'r.json'), timeout=120)
    assert reg.returncode == 0, reg.stdout
    result = json.loads((tmp_path / 'r.json').read_text())
    assert result['parameters_source'] == 'parameters embedded in the bag'
    # the recorder's arrival order stands in for each node's: (nearly) every sample agrees
    assert all(c['agree_fraction'] >= 0.99 for c in result['topics'].values())
    an = run_cli('analyze', str(bag), '--quiet', '--json', str(tmp_path / 'a.json'), timeout=120)
    assert an.returncode == 0, an.stderr
    report = json.loads((tmp_path / 'a.json').read_text())
    t2 = report['attitude']['windows']['full']['table2']
    # the analysis and the regression see the same recorded estimate
    assert t2['rmse_alpha_deg'] == pytest.approx(result['reference']['recorded']['rmse_alpha_deg'],
                                                 rel=1e-12)
