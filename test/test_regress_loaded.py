"""``lct-ff regress`` on a bag recorded on a loaded host: the bench runs while CPU hogs this
test starts (and stops, bounded) compete with it, then the deterministic re-run reproduces
every output, ``/gyro/bias`` included (its value depends on the stamped inputs only, not on
which of the ADCS and gyro processes won the race to the calibrator)."""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import time

import numpy as np
import pytest
from ros_helpers import ROOT, run_cli
import yaml

#: hog processes: one per core, so the graph's processes share the CPU with them
HOGS = max(2, os.cpu_count() or 2)
#: no hog outlives this, whatever happens to the test
HOG_MAX_S = 120.0


def _hog(until: float) -> None:
    x = 0
    while time.monotonic() < until:
        x += 1


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_regress_passes_on_a_bag_recorded_under_cpu_load(tmp_path):
    bag = tmp_path / 'loaded'
    # the default bench, with every Eq-3 window accepted (mode online): the bias changes at
    # every ADCS update, so an order-dependent /gyro/bias would show at every one of them
    cfg = yaml.safe_load((ROOT / 'config' / 'bench.yaml').read_text())
    # (and gaps tolerated: samples a host at load 30+ loses must not reject every window)
    cfg['gyro_calibrator']['ros__parameters'].update(mode='online', max_gap_s=1.0)
    config = tmp_path / 'bench.yaml'
    config.write_text(yaml.safe_dump(cfg))
    ctx = mp.get_context('fork')
    hogs = [ctx.Process(target=_hog, args=(time.monotonic() + HOG_MAX_S,), daemon=True)
            for _ in range(HOGS)]
    for h in hogs:
        h.start()
    try:
        out = run_cli('bench', '--config', str(config), '--duration', '12', '--no-offline',
                      '--no-ff-off-run', '--quiet', '--record', str(bag),
                      '--run-dir', str(tmp_path / 'run'), timeout=200)
        load = os.getloadavg()[0]
    finally:
        for h in hogs:
            h.terminate()
        for h in hogs:
            h.join(10)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert load > 1.0, f'the host was not loaded (load average {load:.2f})'
    reg = run_cli('regress', str(bag), '--json', str(tmp_path / 'r.json'), timeout=120)
    result = json.loads((tmp_path / 'r.json').read_text())
    assert reg.returncode == 0, reg.stdout
    bias = result['topics']['/gyro/bias']
    from lct_ff.bag import iter_decoded
    values = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in
                       (obj for _raw, obj in iter_decoded(bag, ['/gyro/bias']))])
    assert len(np.unique(values, axis=0)) >= 5, 'the bias hardly changed: the test is blind'
    # every update's bias, exactly: a function of the stamps alone
    assert bias['coverage'] == 1.0 and bias['agree_fraction'] == 1.0, bias
    for topic, c in result['topics'].items():
        assert c['agree_fraction'] >= 0.99, (topic, c)
    print(f'load average during the recording {load:.2f}; ' + ', '.join(
        f'{t} {c["agree_fraction"] * 100:.2f} %' for t, c in result['topics'].items()))
