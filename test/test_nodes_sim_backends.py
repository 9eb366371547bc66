"""The simulation backends without ROS: block-wise truth equals the batch truth, the ADCS
knowledge noise has the configured statistics, latency delays release but not stamps, and a
late poll returns every due sample."""
import numpy as np
import pytest

from lct_ff.core.quaternion import error_quaternion, quat_angle, quat_to_rotvec
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import motion_from_file, scenario_motion
from lct_ff.sim.streams import SimAdcsBackend, SimGyroBackend, TruthStream
from lct_ff.sim.truth import truth_from_motion

EPOCH = 1_700_000_000_000_000_000


def _adcs_params(**kw):
    p = {'reference_rate_hz': 200.0, 'adcs_rate_hz': 1.0, 'latency_s': 0.0,
         'knowledge_noise_rad': 0.0, 'seed': 3, 'scenario': 'paper', 'scenario_file': ''}
    p.update(kw)
    return p


@pytest.mark.parametrize('scenario', ['paper', 'case1', 'turntable', 'hold'])
def test_block_truth_equals_batch_truth(scenario):
    motion = scenario_motion(scenario)
    stream = TruthStream(motion, 5_000_000, block=37)
    q = np.concatenate([stream.at(np.arange(k, min(k + 11, 2000))) for k in range(0, 2000, 11)])
    ref = truth_from_motion(motion, 10.0, 1e-4)
    # the stream integrates on the 5 ms reference grid, the batch on 0.1 ms: with an analytic
    # rate derivative the scheme is 4th order (agreement ~1e-13 rad over 10 s); without one
    # (case1, turntable) it is 2nd order and a 5 ms step leaves ~2e-9 rad after 10 s: both
    # are five orders below the ~3e-4 rad the propagation error measures
    tol = 1e-11 if hasattr(motion, 'omega_dot_body_rad_s2') else 5e-9
    assert quat_angle(q, ref.q[::50][:2000]).max() < tol


def test_adcs_knowledge_noise_statistics():
    sigma = 1e-3
    b = SimAdcsBackend(_adcs_params(adcs_rate_hz=10.0, knowledge_noise_rad=sigma), EPOCH)
    truth, adcs = [], []
    for step in range(1, 201):                  # 100 s of source time in 0.5 s polls
        t, a = b.poll(EPOCH + step * 500_000_000)
        truth += t
        adcs += a
    t_truth = {t: q for t, q in truth}
    err = np.array([quat_to_rotvec(error_quaternion(q, t_truth[t])) for t, q in adcs])
    # samples at 0, 0.1, ..., 100 s inclusive
    assert [t for t, _ in adcs] == [EPOCH + k * 100_000_000 for k in range(1001)]
    # 1001 draws per axis: the sample std is within ~2.2 % (1 sigma) of sigma; 10 % is > 4 sigma
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.1)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma / np.sqrt(1000))


def test_adcs_latency_delays_release_not_stamps():
    b = SimAdcsBackend(_adcs_params(latency_s=0.25), EPOCH)
    _, a = b.poll(EPOCH + 200_000_000)
    assert a == []                               # the t = 0 sample is not out before 0.25 s
    _, a = b.poll(EPOCH + 250_000_000)
    assert [t for t, _ in a] == [EPOCH]


def test_gyro_late_poll_returns_every_due_sample_once():
    p = {'rate_hz': 1000.0, 'fine_step_s': 1e-4, 'temperature_c': 25.0, 'scenario': 'hold',
         'scenario_file': '', 'seed': 1, 'block_s': 0.02}
    b = SimGyroBackend(p, EPOCH)
    first = b.poll(EPOCH + 2_000_000)
    late = b.poll(EPOCH + 502_000_000)           # a 0.5 s stall
    stamps = [t for t, _, _ in first + late]
    assert stamps == [EPOCH + k * 1_000_000 for k in range(503)]
    assert b.poll(EPOCH + 502_000_000) == []


def test_resumed_backends_release_nothing_from_before_the_resume():
    # a re-activated source (lct_ff.ros.lifecycle.ManagedSource) calls start_at(now) on its
    # running backend: the block the gyro generated ahead before the pause, and ADCS updates
    # held back by the latency, are in the past then and must not come out
    p = {'rate_hz': 1000.0, 'fine_step_s': 1e-4, 'temperature_c': 25.0, 'scenario': 'hold',
         'scenario_file': '', 'seed': 1, 'block_s': 0.05}
    g = SimGyroBackend(p, EPOCH)
    assert len(g.poll(EPOCH + 10_000_000)) == 11
    g.prepare()                                  # 50 ms generated ahead
    resume = EPOCH + 2_000_500_000               # resumed 2 s later, mid-period
    g.start_at(resume)
    out = [t for t, _, _ in g.poll(EPOCH + 2_100_000_000)]
    assert out == [EPOCH + k * 1_000_000 for k in range(2001, 2101)]
    a = SimAdcsBackend(_adcs_params(latency_s=0.25), EPOCH)
    truth, adcs = a.poll(EPOCH + 1_100_000_000)  # the update of t = 1 s is held (latency)
    assert [t for t, _ in adcs] == [EPOCH] and len(truth) == 221
    a.start_at(EPOCH + 3_000_000_000)
    truth, adcs = a.poll(EPOCH + 3_300_000_000)
    assert [t for t, _ in truth][0] == EPOCH + 3_005_000_000
    assert [t for t, _ in adcs] == []            # the held 1 s update is gone; 3 s = resume
    truth, adcs = a.poll(EPOCH + 4_300_000_000)
    assert [t for t, _ in adcs] == [EPOCH + 4_000_000_000]


def _released(polled) -> list:
    """``(stamp, values)`` of every sample a backend released, in order (ADCS polls return
    ``(truth, adcs)``; gyro polls one list)."""
    out = []
    for p in polled:
        for stream in (p if isinstance(p, tuple) else (p,)):
            out += [(s[0], np.ravel(s[1])) for s in stream]
    return out


def test_adcs_source_catches_up_after_stalls_of_any_length():
    """A source process starved for longer than a truth block (a loaded host) polls late and
    gets every due truth and ADCS sample once, equal to an unstalled run; it used to raise
    'truth index ... is no longer kept' on every later tick and publish nothing again (found
    by scripts/soak.py)."""
    rng = np.random.default_rng(7)
    params = _adcs_params(latency_s=0.05)
    stalled, steady = SimAdcsBackend(params, EPOCH), SimAdcsBackend(params, EPOCH)
    stalled.prepare()
    got_t, got_a, now = [], [], EPOCH
    # 5 ms ticks with 5 % stalls of 0.3 s (60 samples > a block of 50) up to 7 s
    for _ in range(4000):
        now += int(rng.choice([3e8, 1.2e9, 7e9])) if rng.random() < 0.05 else 5_000_000
        truth, adcs = stalled.poll(now)
        got_t += truth
        got_a += adcs
        stalled.prepare()
    ref_t, ref_a = steady.poll(now)
    assert [t for t, _ in got_t] == [t for t, _ in ref_t]
    assert [t for t, _ in got_a] == [t for t, _ in ref_a] and len(ref_a) > 100
    np.testing.assert_allclose(np.array([q for _, q in got_t]), np.array([q for _, q in ref_t]),
                               atol=1e-12)


def test_prepare_ahead_changes_no_sample():
    """Both backends may compute their next block early (at start-up, after each publish):
    the stamps and values are bit for bit those of a backend that never prepared."""
    gp = {'rate_hz': 200.0, 'fine_step_s': 1e-4, 'temperature_c': 25.0, 'scenario': 'paper',
          'scenario_file': '', 'seed': 4, 'block_s': 0.05}
    polls = [EPOCH + k * 5_000_000 + 20_000 for k in range(400)]
    for make in (lambda: SimGyroBackend(gp, EPOCH),
                 lambda: SimAdcsBackend(_adcs_params(knowledge_noise_rad=1e-4), EPOCH)):
        plain, eager = make(), make()
        eager.prepare()                      # before the epoch, as at start-up
        got_plain, got_eager = [], []
        for t in polls:
            got_plain.append(plain.poll(t))
            got_eager.append(eager.poll(t))
            eager.prepare()
        a, b = _released(got_plain), _released(got_eager)
        assert len(a) >= 400 and [t for t, _ in a] == [t for t, _ in b]
        np.testing.assert_array_equal(np.stack([v for _, v in a]), np.stack([v for _, v in b]))


@pytest.mark.parametrize('text, match', [
    ('type: spiral\n', 'type must be one of'),
    ('type: constant_rate\nrate_rad_s: [1.0, 2.0]\n', 'rate_rad_s'),
    ('[1, 2]\n', 'mapping'),
    ('type: damped_sinusoid\nbogus: 1\n', 'bogus'),
])
def test_scenario_file_errors_name_the_problem(tmp_path, text, match):
    f = tmp_path / 's.yaml'
    f.write_text(text)
    with pytest.raises(LctFfError, match=match):
        motion_from_file(str(f))


def test_scenario_file_and_unknown_name():
    with pytest.raises(LctFfError, match='scenario_file'):
        scenario_motion('file', '/nonexistent.yaml')
    with pytest.raises(LctFfError, match='scenario must be one of'):
        scenario_motion('loop')
