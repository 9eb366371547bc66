"""The Section IV.A simulation experiment (Table 2): linear extrapolation vs gyro propagation.

Modelling choices (why: ``docs/reproduction-notes.md#table-2-modelling-choices``; the figures:
``docs/paper-reproduction.md``):

- truth: Eq 19 (``G = 0.2 rad/s``, ``f = 0.1 rad/s``, ``Φ = (0, 5, −5) rad``, ``d = 0.01 /s``)
  integrated exactly on the 1e-4 s grid from ``q0 = [0, 0, 0, 1]``
  (:class:`lct_ff.sim.truth.DampedSinusoidTruth`);
- ADCS update = the true quaternion at ``t = 0, 1, 2, … s``;
- gyro: the IAM-20380 model (:mod:`lct_ff.sim.gyro_model`) on the truth rates, 200 Hz;
- LCT outputs at ``t_k + nΔt``, ``Δt = 5 ms``, ``n = 0 … 199`` (``n = 0`` is the reset value);
  linear extrapolation with ``q_{−1} = q_0``; quaternion propagation by forward Euler
  (:mod:`lct_ff.core.propagation`);
- evaluation: estimates held onto the 1e-4 s truth grid, Eq 20-22, RMSE per window
  (:mod:`lct_ff.core.metrics`); Dynamic = [0, 400) s, Tracking = [400, 800) s, Full = [0, 800)
  s, plus the 1000 s reading of the paper's Full column (``full_1000s`` = [0, 1000) s).

Speed: every estimate is constant over one 5 ms block of 50 truth points, and the truth inside
a block is ``exp(Ω(τ)) ⊗ q_n`` from the block start. Every quantity the metrics need (the truth
itself, ``δq = q̂ ⊗ q*`` for both estimators, and the two components of ``q* ⊗ q̂`` that give
``α``) is *linear* in ``exp(Ω)``; so for a chunk of blocks a single batched 4-column matrix
product produces them all, and only the squares and sums remain elementwise. Nothing of size
8 M is ever stored (peak memory is tens of MB).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
import glob
import math
import os
import sys
import time

import numpy as np

from lct_ff.core.metrics import WindowErrors, check_windows, error_vectors
from lct_ff.core.propagation import linear_extrapolation_batch, quaternion_propagation_batch
from lct_ff.core.quaternion import IDENTITY
from lct_ff.core.validation import coerce_positive_fields
from lct_ff.env import progress_bar
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import GyroModelConfig, GyroSensor
from lct_ff.sim.scenario import DampedSinusoid
from lct_ff.sim.truth import DampedSinusoidTruth

__all__ = ['PAPER_TABLE2', 'PaperScenario', 'format_table2', 'run_paper']

#: Table 2 of the paper (deg). The printed "Full Sim" column matches a 1000 s run.
PAPER_TABLE2 = {
    'linear': {'rmse_eps_deg': {'full': 0.3234, 'dynamic': 0.5114, 'tracking': 0.0046},
               'rmse_alpha_deg': {'full': 0.2349, 'dynamic': 0.3714, 'tracking': 0.0035}},
    'quaternion': {'rmse_eps_deg': {'full': 0.0262, 'dynamic': 0.0282, 'tracking': 0.0248},
                   'rmse_alpha_deg': {'full': 0.0211, 'dynamic': 0.0226, 'tracking': 0.0203}},
}
METHODS = ('linear', 'quaternion', 'mekf', 'mekf_rate', 'mekf_harmonic')
#: the MEKF of this run: the ADCS is the truth, so its noise is set just above zero; the gyro
#: has no bias, so the bias walk is small (the bias states still absorb the ARW)
PAPER_MEKF_ADCS_NOISE_DEG = 1e-5
PAPER_MEKF_BIAS_RW_DEG_S_SQRT_S = 1e-5
DEFAULT_WINDOWS = {'full': (0.0, 800.0), 'dynamic': (0.0, 400.0), 'tracking': (400.0, 800.0)}

#: keys accepted under ``scenario:`` in a scenario file
SCENARIO_KEYS = ('amplitude_rad_s', 'frequency_rad_s', 'phase_rad', 'damping_per_s',
                 'duration_s', 'seed', 'windows_s', 'dt_truth_s', 'adcs_period_s', 'gyro')
#: the IAM-20380 settings the paper names; the rest of GyroModelConfig is settable too
_GYRO_KEYS = tuple(f for f in GyroModelConfig.__dataclass_fields__ if not f.startswith('_'))

#: blocks per chunk of the fused truth + metrics loop (12 800 points: fits the CPU cache)
_CHUNK_BLOCKS = 256
#: blocks whose per-block matrices are built together (a multiple of _CHUNK_BLOCKS)
_SUPER_BLOCKS = 16 * _CHUNK_BLOCKS


@dataclass(frozen=True)
class PaperScenario:
    """The experiment's settings (defaults: the paper's); validated on construction."""

    motion: DampedSinusoid = field(default_factory=DampedSinusoid)
    duration_s: float = 800.0
    dt_truth_s: float = 1e-4
    adcs_period_s: float = 1.0
    seed: int = 1
    windows_s: Mapping = field(default_factory=lambda: dict(DEFAULT_WINDOWS))
    gyro: GyroModelConfig = field(default_factory=GyroModelConfig)

    def __post_init__(self):
        if not isinstance(self.motion, DampedSinusoid):
            raise LctFfError('motion must be a DampedSinusoid (Eq 19)')
        if not isinstance(self.gyro, GyroModelConfig):
            raise LctFfError('gyro must be a GyroModelConfig')
        coerce_positive_fields(self, 'duration_s', 'dt_truth_s', 'adcs_period_s')
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise LctFfError(f'seed must be a non-negative integer, got {self.seed!r}')
        object.__setattr__(self, 'seed', int(self.seed))
        windows = check_windows(self.windows_s)
        for k, (a, b) in windows.items():
            if a < 0 or b > self.duration_s + 1e-9:
                raise LctFfError(f'window {k!r} [{a}, {b}] s must lie inside the run '
                                 f'[0, {self.duration_s}] s')
        object.__setattr__(self, 'windows_s', windows)
        fs = self.gyro.sample_rate_hz
        steps = 1.0 / (fs * self.dt_truth_s)
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise LctFfError(f'dt_truth_s ({self.dt_truth_s}) must divide the gyro sample '
                             f'period 1/{fs:g} s')
        per = self.adcs_period_s * fs
        if abs(per - round(per)) > 1e-9 or round(per) < 1:
            raise LctFfError(f'adcs_period_s ({self.adcs_period_s}) must be a whole number of '
                             f'gyro sample periods (1/{fs:g} s)')
        nb = self.duration_s * fs
        if abs(nb - round(nb)) > 1e-6:
            raise LctFfError(f'duration_s ({self.duration_s}) must be a whole number of gyro '
                             f'sample periods (1/{fs:g} s)')

    @property
    def block_steps(self) -> int:
        return int(round(1.0 / (self.gyro.sample_rate_hz * self.dt_truth_s)))

    @property
    def n_blocks(self) -> int:
        return int(round(self.duration_s * self.gyro.sample_rate_hz))

    @classmethod
    def from_mapping(cls, values: Mapping, base: PaperScenario | None = None) -> PaperScenario:
        """The scenario with the keys of ``values`` (a ``scenario:`` mapping) overriding
        ``base`` (the paper's). Unknown keys and bad values raise LctFfError naming them."""
        base = cls() if base is None else base
        if not isinstance(values, Mapping):
            raise LctFfError(f'scenario must be a mapping of keys, got {type(values).__name__}')
        unknown = sorted(set(values) - set(SCENARIO_KEYS))
        if unknown:
            raise LctFfError(f'unknown scenario key(s) {unknown}; expected some of '
                             f'{list(SCENARIO_KEYS)}')
        motion = base.motion
        mkeys = {k: values[k] for k in ('amplitude_rad_s', 'frequency_rad_s', 'phase_rad',
                                        'damping_per_s') if k in values}
        if 'phase_rad' in mkeys:
            ph = mkeys['phase_rad']
            if not isinstance(ph, (list, tuple)) or len(ph) != 3:
                raise LctFfError(f'phase_rad must be a list of 3 values (rad), got {ph!r}')
        if mkeys:
            motion = replace(motion, **mkeys)
        gyro = base.gyro
        if 'gyro' in values:
            g = values['gyro']
            if not isinstance(g, Mapping):
                raise LctFfError(f'gyro must be a mapping, got {g!r}')
            bad = sorted(set(g) - set(_GYRO_KEYS))
            if bad:
                raise LctFfError(f'unknown gyro key(s) {bad}; expected some of '
                                 f'{list(_GYRO_KEYS)}')
            gyro = replace(gyro, **g)
        kw = {k: values[k] for k in ('duration_s', 'seed', 'dt_truth_s', 'adcs_period_s')
              if k in values}
        windows = base.windows_s
        if 'windows_s' in values:
            w = values['windows_s']
            if not isinstance(w, Mapping):
                raise LctFfError(f'windows_s must map names to [start, end], got {w!r}')
            for name, pair in w.items():
                if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                    raise LctFfError(f'windows_s.{name} must be [start_s, end_s], got {pair!r}')
            windows = dict(w)
        elif 'duration_s' in values:
            try:
                d = float(values['duration_s'])
            except (TypeError, ValueError):
                raise LctFfError(f'duration_s must be a number, got '
                                 f'{values["duration_s"]!r}') from None
            windows = {k: (a, min(b, d)) for k, (a, b) in windows.items() if a < d}
        return cls(motion=motion, gyro=gyro, windows_s=windows, **kw)

    def to_dict(self) -> dict:
        gyro = {k: getattr(self.gyro, k) for k in _GYRO_KEYS}
        gyro['gain_matrix'] = [list(r) for r in gyro['gain_matrix']]
        for k in ('offset_rad_s', 'offset_temp_coeff_rad_s_per_k'):
            gyro[k] = list(gyro[k])
        return {**self.motion.to_dict(), 'duration_s': self.duration_s,
                'dt_truth_s': self.dt_truth_s, 'adcs_period_s': self.adcs_period_s,
                'seed': self.seed,
                'windows_s': {k: list(v) for k, v in self.windows_s.items()},
                'gyro': gyro}


# --------------------------------------------------------------------------------------------
#: asin²(x) = Σ_k c_k x^(2k+2), c_k = 2^(2k+1) (k!)² / (2k+2)!  (1, 1/3, 8/45, 4/35, ...)
_ASIN2 = [2.0 ** (2 * k + 1) * math.factorial(k) ** 2 / math.factorial(2 * k + 2)
          for k in range(16)]


def _asin_squared(s2: np.ndarray) -> np.ndarray:
    """``asin²(√s2)`` elementwise, by its series cut where the next term is below 1e-17
    relative at the chunk's largest ``s2`` (two or three terms for gyro-propagation errors);
    ``arcsin`` beyond ``s2 = 0.04`` (α > 23°)."""
    top = float(s2.max()) if s2.size else 0.0
    if top > 0.04:
        return np.arcsin(np.sqrt(np.minimum(s2, 1.0))) ** 2
    n = 1
    while n < len(_ASIN2) and _ASIN2[n] * top ** n > 1e-17:
        n += 1
    p = np.full_like(s2, _ASIN2[n - 1])
    for c in reversed(_ASIN2[:n - 1]):
        p *= s2
        p += c
    p *= s2
    return p


def _otimes_rows(p):
    """``[p⊗]`` of Eq 28 as rows of component arrays: ``(p ⊗ x)_i = Σ_k M[i][k] x_k``."""
    p1, p2, p3, p4 = p
    return [[p4, p3, -p2, p1], [-p3, p4, p1, p2], [p2, -p1, p4, p3], [-p1, -p2, -p3, p4]]


def _odot_rows(p):
    """``[p⊙]`` of Eq 29 as rows of component arrays: ``(x ⊗ p)_i = Σ_k M[i][k] x_k``."""
    p1, p2, p3, p4 = p
    return [[p4, -p3, p2, p1], [p3, p4, -p1, p2], [-p2, p1, p4, p3], [-p1, -p2, -p3, p4]]


def _apply(rows, x):
    return [sum(r[k] * x[k] for k in range(1, 4)) + r[0] * x[0] for r in rows]


def _block_maps(q_n: np.ndarray, q_hats, rot: np.ndarray | None) -> np.ndarray:
    """Per block (n, 4 + 6 k, 4): the linear maps from ``E = exp(Ω)`` to the quantities of
    the truth and of each of the ``k`` estimates ``q̂`` held over the block.

    Rows 0-3: the truth ``q = E ⊗ q_n = [q_n⊙] E``. Then per estimate:
    ``δq = q̂ ⊗ q* = (q̂ ⊗ q_n*) ⊗ E* = [D⊗] E*`` (4 rows, Eq 20) and two components of
    ``e = q* ⊗ q̂ = q_n* ⊗ E* ⊗ q̂ = [q_n*⊗][q̂⊙] E*``, whose vector part ``v`` gives
    ``α = 2 asin |v × r|`` (Eq 21-22): with ``r = z`` the pair ``(v1, v2)``; for another ``r``
    the vector part is first rotated by ``rot`` (``rot r = z``). ``E* = diag(−1, −1, −1, 1) E``.
    Built from component arrays (Eq 28-29 matrices), no per-block 4x4 products.
    """
    n = q_n.shape[0]
    out = np.empty((n, 4 + 6 * len(q_hats), 4))
    qn = list(np.ascontiguousarray(q_n.T))
    qn_c = [-qn[0], -qn[1], -qn[2], qn[3]]
    conj = (-1.0, -1.0, -1.0, 1.0)
    for i, row in enumerate(_odot_rows(qn)):
        for m in range(4):
            out[:, i, m] = row[m]
    a_rows = _otimes_rows(qn_c)
    for k, q_hat in enumerate(q_hats):
        r0 = 4 + 6 * k
        qh = list(np.ascontiguousarray(q_hat.T))
        d = _apply(_otimes_rows(qh), qn_c)                           # D = q̂ ⊗ q_n*
        for i, row in enumerate(_otimes_rows(d)):
            for m in range(4):
                out[:, r0 + i, m] = conj[m] * row[m]
        b_rows = _odot_rows(qh)
        n_rows = 2 if rot is None else 3
        e_rows = [[sum(a_rows[i][j] * b_rows[j][m] for j in range(4)) for m in range(4)]
                  for i in range(n_rows)]                              # [q_n*⊗][q̂⊙]
        if rot is not None:
            e_rows = [[sum(rot[i, j] * e_rows[j][m] for j in range(3)) for m in range(4)]
                      for i in range(2)]
        for i in range(2):
            for m in range(4):
                out[:, r0 + 4 + i, m] = conj[m] * e_rows[i][m]
    return out


def _rotation_to_z(r: np.ndarray) -> np.ndarray | None:
    """A rotation matrix taking unit ``r`` to ``z`` (None when r is z)."""
    r = r / np.linalg.norm(r)
    if np.allclose(r, [0.0, 0.0, 1.0], atol=0, rtol=0):
        return None
    # lazy: scipy is slow to import; only _rotation_to_z() needs it
    from scipy.spatial.transform import Rotation
    rot, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [r])
    return rot.as_matrix()


class _BlasThreads:
    """Limit the bundled OpenBLAS to ``n`` threads inside the block (restored after).

    The fused loop does tens of thousands of tiny batched matrix products; with more than one
    BLAS thread each product pays thread hand-off, which on a busy 2-core machine made the loop
    5x slower. numpy's wheel bundles ``scipy_openblas``; when it is not found this is a no-op.
    """

    def __init__(self, n: int = 1):
        self.n = n
        self._lib = None
        self._old = None

    def __enter__(self):
        # lazy: ctypes takes ~5 ms to import; only __enter__() needs it
        import ctypes
        libdir = os.path.join(os.path.dirname(os.path.dirname(np.__file__)), 'numpy.libs')
        for path in glob.glob(os.path.join(libdir, '*openblas*.so*')):
            try:
                lib = ctypes.CDLL(path)
                self._old = int(lib.scipy_openblas_get_num_threads64_())
                lib.scipy_openblas_set_num_threads64_(ctypes.c_int(self.n))
                self._lib = lib
                break
            except (OSError, AttributeError):
                continue
        return self

    def __exit__(self, *exc):
        if self._lib is not None:
            # lazy: ctypes takes ~5 ms to import; only __exit__() needs it
            import ctypes
            self._lib.scipy_openblas_set_num_threads64_(ctypes.c_int(self._old))
        return False


def run_paper(scenario: PaperScenario | None = None, *, progress: bool = False,
              r=(0.0, 0.0, 1.0), series: bool = False, workers: int = 1,
              methods=METHODS) -> dict:
    """Run the Section IV.A experiment; return methods' RMSEs per window, timings, scenario.

    Returns
    -------
    dict
        ``{"methods": {"linear": {"rmse_eps_deg": {window: ..}, "rmse_alpha_deg": {..},
        "windows": {window: WindowErrors.to_dict()}}, "quaternion": {...}},
        "scenario": {...}, "timing_s": {stage: s}}`` and, with ``series``, the RMS of |ε| and
        α over each ADCS interval for plotting (``series``: t_s, and per method
        eps_norm_deg, alpha_deg). ``cpu_s`` holds the CPU time per stage.

    Parameters
    ----------
    scenario : PaperScenario, optional
        The paper's settings by default.
    progress : bool
        Show a tqdm progress bar (when stderr is a terminal).
    r : 3 floats
        Inertial reference direction of Eq 21 (the paper's [0, 0, 1]).
    series : bool
        Also return per-interval RMS errors for the figure.
    workers : int
        Threads for the fused truth + metrics stage (each takes a contiguous part of the
        run; the sums are merged, so the result does not depend on it beyond rounding).
        On the shared 2-core machine 2 threads gave no gain (the cores were already busy),
        so the default is 1.
    methods : tuple of str
        Estimators to run, some of :data:`METHODS` (``mekf``: :mod:`lct_ff.core.mekf`, which
        runs per sample and costs more than the other two together).
    """
    sc = PaperScenario() if scenario is None else scenario
    methods = tuple(methods)
    bad = sorted(set(methods) - set(METHODS))
    if bad or not methods:
        raise LctFfError(f'methods must be some of {METHODS}, got {list(methods)}')
    with _BlasThreads(1):
        return _run(sc, progress, r, series, workers, methods)


def paper_mekf_config(sc: PaperScenario):
    """The MEKF settings of the Table 2 run (gyro ARW from the model, exact ADCS)."""
    # lazy: the MEKF family is opt-in (--methods); its modules cost ~45 ms to import
    from lct_ff.core.mekf_config import MekfConfig
    return MekfConfig(arw_rad_per_sqrt_s=sc.gyro.arw_rad_per_sqrt_s,
                      bias_rw_rad_per_s_sqrt_s=PAPER_MEKF_BIAS_RW_DEG_S_SQRT_S * math.pi / 180,
                      adcs_noise_rad=PAPER_MEKF_ADCS_NOISE_DEG * math.pi / 180,
                      initial_bias_sigma_rad_s=0.01 * math.pi / 180)


def paper_mekf_rate_config(sc: PaperScenario, t_gyro_s, omega_rad_s):
    """:func:`paper_mekf_config` with the rate states, ``q_α`` identified from the gyro record
    of the run (:func:`lct_ff.core.tuning.identify_estimator`; nothing from Eq 19's
    parameters)."""
    # lazy: the MEKF family is opt-in (--methods); its modules cost ~45 ms to import
    from lct_ff.core.tuning import identify_estimator
    ident = identify_estimator(t_gyro_s, omega_rad_s, strict=False)
    return replace(paper_mekf_config(sc), rate_states=True, identify_online=False,
                   angular_accel_psd_rad2_s3=ident.angular_accel_psd_rad2_s3,
                   initial_rate_sigma_rad_s=0.01)


def paper_mekf_harmonic_config(sc: PaperScenario, t_gyro_s, omega_rad_s):
    """:func:`paper_mekf_rate_config` with the harmonic rate model on the motion-neutral search
    band (:data:`lct_ff.core.tuning.SEARCH_BAND_HZ`); its lines are identified online, and
    Eq 19's 0.016 Hz lies below what its window resolves, so it runs the rate-state model."""
    # lazy: the MEKF family is opt-in (--methods); its modules cost ~45 ms to import
    from lct_ff.core.tuning import SEARCH_BAND_HZ, harmonic_settings, identify_estimator
    ident = identify_estimator(t_gyro_s, omega_rad_s, strict=False)
    return replace(paper_mekf_rate_config(sc, t_gyro_s, omega_rad_s),
                   **harmonic_settings(SEARCH_BAND_HZ, ident.rate_sigma_rad_s))


class _Clock:
    """Wall (perf_counter) and CPU (process_time) seconds since the last mark."""

    def __init__(self):
        self.w, self.c = time.perf_counter(), time.process_time()

    def lap(self):
        w, c = time.perf_counter(), time.process_time()
        dw, dc = w - self.w, c - self.c
        self.w, self.c = w, c
        return dw, dc


def _run(sc: PaperScenario, progress: bool, r, series: bool, workers: int,
         methods: tuple) -> dict:
    timing, cpu = {}, {}
    bar = _progress(progress, sc)

    clock = _Clock()
    L, nb = sc.block_steps, sc.n_blocks
    truth = DampedSinusoidTruth(sc.motion, sc.dt_truth_s, L, nb, IDENTITY)
    timing['truth_block_starts'], cpu['truth_block_starts'] = clock.lap()

    # --- gyro on the fine-grid truth rates, streamed chunk by chunk --------------------------
    sensor = GyroSensor(sc.gyro, np.random.default_rng(sc.seed))
    t_g, w_g = [], []
    for n0 in range(0, nb, 4 * _CHUNK_BLOCKS):
        n1 = min(nb, n0 + 4 * _CHUNK_BLOCKS)
        w = truth.rates(n0, n1).transpose(1, 0, 2).reshape(3, -1)
        ts, wm = sensor.step_components(truth.time_s(n0, n1).ravel(), w)
        t_g.append(ts)
        w_g.append(wm)
        bar.update(0.25 * (n1 - n0))
    t_g = np.concatenate(t_g)
    w_g = np.concatenate(w_g)
    if t_g.size != nb:
        raise LctFfError(f'expected {nb} gyro samples, got {t_g.size}')
    timing['gyro'], cpu['gyro'] = clock.lap()

    # --- the two estimators at the LCT times ------------------------------------------------
    per = int(round(sc.adcs_period_s * sc.gyro.sample_rate_hz))
    k_adcs = np.arange(0, nb, per)
    t_adcs = k_adcs / sc.gyro.sample_rate_hz
    q_adcs = truth.q_blocks[k_adcs]
    est = {}
    if {'mekf', 'mekf_rate', 'mekf_harmonic'} & set(methods):
        # lazy: the MEKF family is opt-in (--methods); its modules cost ~45 ms to import
        from lct_ff.core.mekf_batch import mekf_batch
    if 'linear' in methods:
        est['linear'] = linear_extrapolation_batch(t_adcs, q_adcs, t_g)
    if 'quaternion' in methods:
        est['quaternion'] = quaternion_propagation_batch(t_adcs, q_adcs, t_g, w_g)
    timing['estimators'], cpu['estimators'] = clock.lap()
    if 'mekf' in methods:
        est['mekf'] = mekf_batch(t_g, w_g, t_adcs, q_adcs, paper_mekf_config(sc)).q
        timing['mekf'], cpu['mekf'] = clock.lap()
    if 'mekf_rate' in methods:
        est['mekf_rate'] = mekf_batch(t_g, w_g, t_adcs, q_adcs,
                                      paper_mekf_rate_config(sc, t_g, w_g)).q
        timing['mekf_rate'], cpu['mekf_rate'] = clock.lap()
    if 'mekf_harmonic' in methods:
        est['mekf_harmonic'] = mekf_batch(t_g, w_g, t_adcs, q_adcs,
                                          paper_mekf_harmonic_config(sc, t_g, w_g)).q
        timing['mekf_harmonic'], cpu['mekf_harmonic'] = clock.lap()
    est = {m: est[m] for m in methods}

    # --- fine-grid truth and the metrics, fused; optionally in threads over parts of the
    # run (numpy releases the GIL inside each operation) ---------------------------------
    windows = sc.windows_s
    rot = _rotation_to_z(np.asarray(r, dtype=float))
    parts = _split_blocks(nb, workers)
    if len(parts) == 1:
        partial = [_score_blocks(truth, est, windows, rot, *parts[0], bar)]
    else:
        # lazy: concurrent takes ~17 ms to import; only _run() needs it
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=len(parts)) as pool:
            partial = list(pool.map(lambda p: _score_blocks(truth, est, windows, rot, *p, bar),
                                    parts))
    bar.close()
    sums = {m: {k: sum(p['sums'][m][k] for p in partial) for k in windows} for m in methods}
    counts = {k: sum(p['counts'][k] for p in partial) for k in windows}
    max_norm_err = max(p['max_norm_err'] for p in partial)
    dw, dc = clock.lap()
    # the fused stage's wall time is split in proportion to the CPU time of its two parts
    c_incr = sum(p['cpu_truth'] for p in partial)
    frac = c_incr / dc if dc > 0 else 0.5
    timing['truth_fine_grid'], cpu['truth_fine_grid'] = dw * frac, c_incr
    timing['metrics'], cpu['metrics'] = dw * (1 - frac), dc - c_incr
    timing['total'] = sum(timing.values())
    cpu['total'] = sum(cpu.values())

    results = {}
    for m in methods:
        wres = {}
        for k, (a, b) in windows.items():
            n = counts[k]
            rmse = np.sqrt(sums[m][k][:3] / n)
            wres[k] = WindowErrors(start_s=a, end_s=b, n=n,
                                   rmse_eps_rad=tuple(float(x) for x in rmse),
                                   rmse_eps_norm_rad=float(np.linalg.norm(rmse)),
                                   rmse_alpha_rad=float(np.sqrt(sums[m][k][3] / n)))
        results[m] = {
            'rmse_eps_deg': {k: math.degrees(v.rmse_eps_norm_rad) for k, v in wres.items()},
            'rmse_alpha_deg': {k: math.degrees(v.rmse_alpha_rad) for k, v in wres.items()},
            'windows': {k: v.to_dict() for k, v in wres.items()},
        }
    out = {'methods': results, 'scenario': sc.to_dict(), 'timing_s': timing, 'cpu_s': cpu,
           'truth_max_norm_error': max_norm_err}
    if series:
        # each held estimate against the truth at the end of its 5 ms hold, RMS per ADCS
        # interval (a readable envelope of the 200 Hz errors)
        n_int = nb // per
        ser = {'t_s': t_adcs[:n_int] + 0.5 * sc.adcs_period_s}
        for m in methods:
            eps, alpha = error_vectors(est[m], truth.q_blocks[1:nb + 1], r)
            e2 = np.einsum('ij,ij->i', eps, eps)[:n_int * per].reshape(n_int, per)
            a2 = (alpha ** 2)[:n_int * per].reshape(n_int, per)
            ser[m] = {'eps_norm_deg': np.degrees(np.sqrt(e2.mean(axis=1))),
                      'alpha_deg': np.degrees(np.sqrt(a2.mean(axis=1)))}
        out['series'] = ser
    return out


def _split_blocks(nb: int, workers: int) -> list[tuple[int, int]]:
    """Contiguous block ranges, one per worker, cut at multiples of _SUPER_BLOCKS."""
    workers = max(1, int(workers))
    supers = -(-nb // _SUPER_BLOCKS)
    cuts = sorted({min(nb, round(supers * i / workers) * _SUPER_BLOCKS)
                   for i in range(workers + 1)})
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def _score_blocks(truth: DampedSinusoidTruth, est: dict, windows: dict, rot, b0: int, b1: int,
                  bar) -> dict:
    """Truth on the fine grid and the error sums of blocks ``b0 … b1-1`` (one worker)."""
    L = truth.L
    h = truth.dt_s
    names = tuple(est)
    sums = {m: {k: np.zeros(4) for k in windows} for m in names}     # Σε1², Σε2², Σε3², Σα²
    counts = dict.fromkeys(windows, 0)
    cpu_truth = 0.0
    max_norm_err = 0.0
    mats = None
    buf = np.empty((4 + 6 * len(names), _CHUNK_BLOCKS, L))          # row-major results
    ebuf = np.empty((4, _CHUNK_BLOCKS, L))
    tmp = np.empty((2, _CHUNK_BLOCKS * L))
    for n0 in range(b0, b1, _CHUNK_BLOCKS):
        n1 = min(b1, n0 + _CHUNK_BLOCKS)
        c = n1 - n0
        ca = time.thread_time()
        if (n0 - b0) % _SUPER_BLOCKS == 0:
            # the per-block maps, built for many chunks at once (small-array overhead)
            s1 = min(b1, n0 + _SUPER_BLOCKS)
            mats = _block_maps(truth.q_blocks[n0:s1], [est[m][n0:s1] for m in names], rot)
        e = truth.increments_by_component(n0, n1, out=ebuf[:, :c] if c == _CHUNK_BLOCKS
                                          else None)                 # (4, c, L)
        off = (n0 - b0) % _SUPER_BLOCKS
        res = buf[:, :c]
        # one batched 4-column product gives the truth and everything the metrics need;
        # operands and result are transposed views so that every row stays contiguous
        np.matmul(mats[off:off + c], e.transpose(1, 0, 2), out=res.transpose(1, 0, 2))
        cpu_truth += time.thread_time() - ca
        if (n0 - b0) % _SUPER_BLOCKS == 0:
            # the truth rows: norm error checked on one chunk in 16 (it costs as much as the
            # truth itself and only guards against a regression)
            norm2 = np.einsum('ink,ink->nk', res[0:4], res[0:4])
            max_norm_err = max(max_norm_err, float(np.abs(norm2 - 1.0).max()) / 2)
        # window index ranges on this chunk's grid points k = n0 L … n1 L − 1
        k_lo = n0 * L
        ranges = {}
        for k, (a, b) in windows.items():
            i0 = max(0, min(c * L, math.ceil((a - 1e-9 * h) / h) - k_lo))
            i1 = max(0, min(c * L, math.ceil((b - 1e-9 * h) / h) - k_lo))
            if i1 > i0:
                ranges[k] = (i0, i1)
                counts[k] += i1 - i0
        flat = res.reshape(res.shape[0], -1)
        x, y = tmp[0, :c * L], tmp[1, :c * L]
        for mi, m in enumerate(names):
            d1, d2, d3, d4, v1, v2 = flat[4 + 6 * mi:10 + 6 * mi]
            acc = sums[m]
            # ε/2 components of Eq 20: (d2 d3 + d1 d4, d3 d1 + d2 d4, d1 d2 + d3 d4)
            for ci, (p1, p2, p3, p4) in enumerate(((d2, d3, d1, d4), (d3, d1, d2, d4),
                                                   (d1, d2, d3, d4))):
                np.multiply(p1, p2, out=x)
                np.multiply(p3, p4, out=y)
                x += y
                for k, (i0, i1) in ranges.items():
                    xs = x[i0:i1]
                    acc[k][ci] += 4.0 * float(xs @ xs)
            np.multiply(v1, v1, out=x)
            np.multiply(v2, v2, out=y)
            x += y                                                      # sin²(α/2)
            a2 = _asin_squared(x)                                       # (α/2)²
            for k, (i0, i1) in ranges.items():
                acc[k][3] += 4.0 * float(a2[i0:i1].sum())
        bar.update(0.75 * (n1 - n0))
    return {'sums': sums, 'counts': counts, 'max_norm_err': max_norm_err,
            'cpu_truth': cpu_truth}


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(enabled: bool, sc: PaperScenario):
    # a bar only on a terminal: piped or logged runs get none and skip tqdm's import (0.1 s)
    if not enabled or not sys.stderr.isatty():
        return _NoBar()
    return progress_bar(total=sc.n_blocks, unit='block', unit_scale=True,
                desc=f'paper sim {sc.duration_s:g} s', leave=False)


# --------------------------------------------------------------------------------------------
def format_table2(result: dict, paper: Mapping = PAPER_TABLE2) -> str:
    """Table 2 side by side with the paper's values and ratio = measured / paper."""
    windows = list(next(iter(result['methods'].values()))['rmse_eps_deg'])
    label = {'full': 'Full', 'full_1000s': 'Full (1000 s)', 'dynamic': 'Dynamic',
             'tracking': 'Tracking'}
    sc = result['scenario']
    lines = [
        'Table 2: RMSE of the attitude error (||RMSE_eps||) and pointing error (RMSE_alpha), '
        'deg; ratio = measured / paper',
        'windows: ' + ', '.join(f'{label.get(k, k)} = [{a:g}, {b:g}) s'
                                for k, (a, b) in sc['windows_s'].items())
        + f'; seed {sc["seed"]}',
    ]
    if 'full' in windows and 'full_1000s' in windows:
        lines.append("the paper's printed 'Full Sim' column is compared with both readings: "
                     "'Full' (0-800 s of the 800 s run) and 'Full (1000 s)' (0-1000 s of a "
                     '1000 s run, the only reading consistent with it)')
    head = (f'{"algorithm":<24}{"window":<15}'
            f'{"eps meas.":>11}{"paper":>9}{"ratio":>8}   '
            f'{"alpha meas.":>11}{"paper":>9}{"ratio":>8}')
    lines += [head, '-' * len(head)]
    names = {'linear': 'Linear extrapolation', 'quaternion': 'Quaternion propagation',
             'mekf': 'MEKF (beyond paper)', 'mekf_rate': 'MEKF + rate states',
             'mekf_harmonic': 'MEKF + harmonic rate'}
    for m, res in result['methods'].items():
        for k in windows:
            pk = 'full' if k == 'full_1000s' else k
            cells = []
            for metric in ('rmse_eps_deg', 'rmse_alpha_deg'):
                v = res[metric][k]
                p = paper.get(m, {}).get(metric, {}).get(pk)
                cells.append(f'{v:>11.4f}' + (f'{p:>9.4f}{v / p:>8.3f}' if p else
                                              f'{"-":>9}{"-":>8}'))
            lines.append(f'{names.get(m, m):<24}{label.get(k, k):<15}{cells[0]}   {cells[1]}')
    return '\n'.join(lines)
