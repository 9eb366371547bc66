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
    changes = len(np.unique(values, axis=0))
    # every update's bias, exactly: a function of the stamps alone
    assert bias['coverage'] == 1.0 and bias['agree_fraction'] == 1.0, bias
    for topic, c in result['topics'].items():
        assert c['agree_fraction'] >= 0.99, (topic, c)
    # (on a host so loaded that the live calibrator loses gyro samples every window is
    # rejected and the bias never changes; test_bias_is_independent_of_arrival_order below
    # covers the race itself)
    print(f'{changes} distinct /gyro/bias values; '
          f'load average during the recording {load:.2f}; ' + ', '.join(
        f'{t} {c["agree_fraction"] * 100:.2f} %' for t, c in result['topics'].items()))


@pytest.mark.ros
def test_bias_is_independent_of_arrival_order():
    """The race itself, in-process: the same stamped inputs through the calibrator node
    class, each ADCS update handed over before the gyro reaches its stamp in one run and
    after it in the other: the same /gyro/bias, every update (it used to differ wherever a
    window changed the estimate)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from lct_ff.bench.regress import _captured_publishes
    from lct_ff.core.quaternion import quat_from_rotvec
    from lct_ff.env import domain_id_for_run
    from lct_ff.nodes.gyro_calibrator import GyroCalibratorNode
    from lct_ff.ros import convert
    t0 = 1_700_000_000 * 10 ** 9
    dt = 5_000_000
    rng = np.random.default_rng(3)
    true_bias = np.array([1e-3, -2e-3, 5e-4])
    raw = [(t0 + k * dt, convert.vector3_stamped(t0 + k * dt, -true_bias
                                                 + rng.normal(0, 1e-4, 3), 'gyro'))
           for k in range(1, 1601)]
    adcs = [(t0 + k * 10 ** 9, convert.quaternion_stamped(t0 + k * 10 ** 9,
                                                          quat_from_rotvec([0, 0, 0]),
                                                          'hexapod')) for k in range(9)]

    def run(adcs_first: bool) -> list:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id_for_run(os.getpid() + 31))
        node = GyroCalibratorNode(context=ctx, parameter_overrides=[
            Parameter('mode', value='online'), Parameter('window_updates', value=3)])
        try:
            # arrival keys: an update just before (or just after) the raw sample of its stamp
            ev = [(t, 1, m) for t, m in raw] + [(t, 0 if adcs_first else 2, m)
                                                for t, m in adcs]
            with _captured_publishes() as cap:
                for _, kind, m in sorted(ev, key=lambda e: (e[0], e[1])):
                    (node.on_raw if kind == 1 else node.on_adcs)(m)
            return [(convert.stamp_to_ns(m.header.stamp), m.vector.x, m.vector.y, m.vector.z)
                    for m in cap['/gyro/bias']]
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    first, after = run(True), run(False)
    assert len(first) == len(adcs) and first == after
    assert len({b[1:] for b in first}) >= 4          # the estimate changed along the way
    np.testing.assert_allclose(first[-1][1:], true_bias, atol=2e-5)
