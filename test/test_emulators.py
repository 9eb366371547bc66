"""Terminal emulator on a real pty + serial gyro backend, end to end (drift, wrap, faults)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from ros_helpers import poll_until

from lct_ff.drivers import frames as fr
from lct_ff.drivers import iam20380 as iam
from lct_ff.drivers.backends import SerialGyroBackend
from lct_ff.drivers.clock_sync import ClockSyncConfig
from lct_ff.drivers.emulators import MotionTruth, TerminalEmulator, TerminalEmulatorConfig
from lct_ff.drivers.terminal_link import Backoff, LinkConfig
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import ConstantRate, DampedSinusoid

FAST = Backoff(initial_s=0.02, max_s=0.1)


def _wait(pred, timeout_s=8.0):
    return poll_until(pred, timeout_s)


def _rig(tmp_path, **cfg):
    t0 = time.time()
    truth = MotionTruth(DampedSinusoid(amplitude_rad_s=0.02), t_epoch_s=t0, duration_s=60.0,
                        dt_s=1e-3)
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth, TerminalEmulatorConfig(**cfg))
    emu.start()
    # a pty has no transmission time: nothing to subtract from the receive-delay envelope
    be = SerialGyroBackend(LinkConfig(str(emu.port.link_path), backoff=FAST),
                           ClockSyncConfig(min_latency_s=0.0))
    return emu, be


def _collect(be, pred, timeout_s=8.0):
    got = []
    _wait(lambda: got.extend(be.poll()) or pred(got), timeout_s)
    return got


def test_gyro_stream_end_to_end_with_drift_wrap_and_corruption(tmp_path):
    emu, be = _rig(tmp_path, mcu_drift_ppm=80.0, mcu_start_us=2**32 - 1_000_000,
                   corrupt_fraction=0.03, temperature_c=31.5, fs_sel=1, seed=5)
    try:
        got = _collect(be, lambda g: len(g) >= 500)            # 2.5 s at 200 Hz
        diag = be.diagnostics()
    finally:
        be.close()
        emu.stop()
    snap = emu.snapshot()
    by_seq = {i & 0xFFFF: s for i, s in enumerate(snap['samples_sent'])}
    assert len(got) >= 500
    # the first 1 s of the record lies before the counter wrap: time stays continuous
    t = np.array([r.t_s for r in got])
    assert diag['mcu_wraps'] == 1
    assert np.all(np.diff(t) > 0.004) and np.all(np.diff(t)[np.diff([r.seq for r in got]) == 1]
                                                  < 0.006)
    err = []
    for r in got:
        t_true, _, w_true = by_seq[r.seq]
        # the sensor model's output is already quantised to counts: the rate is exact
        np.testing.assert_allclose(r.omega_sensor_rad_s, w_true, rtol=0, atol=1e-15)
        err.append(r.t_s - t_true)
        assert r.fs_sel == 1
        assert abs(r.temperature_c - 31.5) <= 0.5 / iam.TEMP_SENSITIVITY_LSB_PER_C
    err = np.array(err)
    # once a line is fitted (> 1 s), the mapped stamp is within a millisecond of the true
    # sample time: the lower envelope sits at the smallest pty + thread wake-up delay
    settled = t - t[0] > 1.2
    assert np.percentile(np.abs(err[settled]), 95) < 1e-3
    # every corrupted frame is dropped, counted, and costs exactly its own sample
    assert diag['rx_bad'] >= 1
    n_checked = got[-1].seq - got[0].seq + 1
    assert len(got) + diag['seq_missing'] == n_checked
    assert diag['seq_missing'] <= snap['corrupted']


def test_unplug_replug_while_streaming(tmp_path):
    emu, be = _rig(tmp_path, mcu_drift_ppm=-30.0)
    try:
        assert len(_collect(be, lambda g: len(g) >= 100)) >= 100
        emu.unplug()
        assert _wait(lambda: be.diagnostics()['state'] == 'disconnected')
        be.poll()                                 # polling a dead port must not raise
        time.sleep(0.3)
        emu.replug()
        got = _collect(be, lambda g: len(g) >= 100)
        d = be.diagnostics()
        assert d['opens'] == 2 and d['disconnects'] == 1
        t = np.array([r.t_s for r in got])
        # the stream resumes on a fresh clock mapping, still monotonic and at 200 Hz
        assert np.all(np.diff(t) > 0) and np.median(np.diff(t)) == pytest.approx(5e-3, abs=2e-4)
    finally:
        be.close()
        emu.stop()


def test_host_frames_are_accepted_and_acknowledged(tmp_path):
    emu, be = _rig(tmp_path)
    try:
        assert _wait(lambda: be.link.connected)
        q = (0.0, 0.6, 0.0, 0.8)
        assert be.link.send(fr.AdcsAttitude(q), t_mcu_us=42)
        assert be.link.send(fr.FsmDac(100.0, 200.0))
        assert _wait(lambda: len(emu.snapshot()['fsm_commands']) == 1)
        snap = emu.snapshot()
        assert snap['attitudes'][0][1].message.q == pytest.approx(q, abs=1e-7)
        assert snap['attitudes'][0][1].t_mcu_us == 42
        # the 1 Hz status frame reports what the MCU accepted
        assert _wait(lambda: be.poll() is not None and be.status is not None
                     and be.status.rx_ok >= 2, timeout_s=3.0)
    finally:
        be.close()
        emu.stop()


@pytest.mark.parametrize('kwargs, match', [
    ({'rate_hz': 0.5}, 'rate_hz'), ({'fs_sel': 4}, 'fs_sel'),
    ({'corrupt_fraction': 1.5}, 'corrupt'), ({'rate_hz': 300.0}, 'sensor_dt_s'),
])
def test_emulator_config_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        TerminalEmulatorConfig(**kwargs)


@pytest.mark.parametrize('fs_sel, lsb_per_dps', [(0, 131.0), (1, 65.5), (2, 32.8), (3, 16.4)])
def test_count_scaling_per_full_scale(fs_sel, lsb_per_dps):
    counts = np.array([lsb_per_dps * 10, -lsb_per_dps, 0.0]).round()
    w = iam.rate_rad_s_from_counts(counts, fs_sel)
    np.testing.assert_allclose(np.degrees(w), counts / lsb_per_dps, rtol=1e-15)
    np.testing.assert_array_equal(iam.counts_from_rate_rad_s(w, fs_sel), counts)


@pytest.mark.parametrize('counts, celsius', [(0, 25.0), (3268, 35.0), (-3268, 15.0),
                                             (8170, 50.0)])
def test_temperature_scaling(counts, celsius):
    assert iam.temperature_c_from_counts(counts) == pytest.approx(celsius, abs=1e-12)
    assert int(iam.temp_counts_from_c(celsius)) == counts


def test_motion_starts_at_an_epoch_set_later_on_its_sample_grid(tmp_path):
    rate = (0.05, 0.0, 0.0)
    truth = MotionTruth(ConstantRate(rate), None, 30.0)        # epoch not known yet
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth, TerminalEmulatorConfig(seed=2))
    emu.start()
    try:
        assert _wait(lambda: emu.sent >= 40)
        epoch = math.ceil((time.time() + 1.0) * 1000.0) / 1000.0 + 0.0007   # off the old grid
        truth.set_epoch(epoch)
        assert _wait(lambda: emu.snapshot()['samples_sent'][-1][0] > epoch + 0.5)
    finally:
        emu.stop()
    sent = emu.snapshot()['samples_sent']
    t = np.array([s[0] for s in sent])
    w = np.array([s[2] for s in sent])
    assert np.all(np.diff(t) > 0)
    # no gap while waiting for the epoch: at most one period (re-phasing) between samples
    assert np.max(np.diff(t)) <= 0.005 + 1e-6
    after = t >= epoch
    k = (t[after] - epoch) * 200.0
    # from the epoch on, samples lie on the epoch's 200 Hz grid (float host seconds: 1e-6)
    np.testing.assert_allclose(k, np.round(k), atol=1e-3)
    # at rest before the epoch, turning at `rate` after it (noise sigma 0.005 rad/s; means
    # of >= 40 samples are within 0.003)
    assert abs(w[~after][:, 0].mean()) < 0.003
    assert abs(w[t > epoch + 0.05][:, 0].mean() - rate[0]) < 0.003


def test_frames_queued_before_start_and_after_a_stall_are_discarded(tmp_path):
    """The backlog the issue found (3.8 s of frames queued before the graph formed, processed
    as a burst): samples taken before the consumer started, and samples older than
    max_sample_age_s when released (after a stall), are dropped and counted, never returned."""
    t0 = time.time()
    truth = MotionTruth(DampedSinusoid(amplitude_rad_s=0.02), t_epoch_s=t0, duration_s=60.0,
                        dt_s=1e-3)
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth, TerminalEmulatorConfig(seed=2))
    emu.start()
    be = SerialGyroBackend(LinkConfig(str(emu.port.link_path), backoff=FAST),
                           ClockSyncConfig(min_latency_s=0.0), max_sample_age_s=0.1)
    # the link reads from the moment it opens; nobody polls for 1.5 s (the graph forming)
    n0 = len(emu.snapshot()['samples_sent'])
    _wait(lambda: len(emu.snapshot()['samples_sent']) >= n0 + 300, 10.0)
    started = time.time()
    be.start(started)
    got, ages = [], []

    def take():
        now = time.time()
        new = be.poll(now)
        ages.extend(now - r.t_s for r in new)
        got.extend(new)
    try:
        _wait(lambda: take() or len(got) >= 200, 15.0)
        assert be.discarded_before_start >= 250            # the queued 1.5 s, not returned
        assert all(r.t_s >= started for r in got)
        # a stall of the consumer (0.5 s without a poll) while the MCU keeps sending
        n_before = be.discarded_stale
        stall_end = time.time() + 0.5
        _wait(lambda: time.time() >= stall_end, 5.0)
        n_got = len(got)
        _wait(lambda: take() or len(got) >= n_got + 40, 10.0)
        diag = be.diagnostics()
    finally:
        be.close()
        emu.stop()
    # the burst: ~0.5 s x 200 Hz = 100 samples, less the last 0.1 s that are still fresh
    assert be.discarded_stale - n_before >= 50
    assert max(ages) <= 0.1                                # nothing older was ever returned
    assert diag['discarded_before_start'] == be.discarded_before_start
    assert diag['discarded_stale'] == be.discarded_stale
    with pytest.raises(LctFfError, match='max_sample_age_s'):
        SerialGyroBackend(LinkConfig(str(tmp_path / 'none')), max_sample_age_s=0.0)
