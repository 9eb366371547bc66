"""IAM-20380 MEMS gyro model (Section IV.A) with the error terms of Eq 1.

Signal path, per axis, for the true body rate ``ω`` (rad/s) on a fine uniform time grid::

    u = A ω                                                   (Eq 1 gain: A = A_no A_s A_m)
    y = H(s) u + H(s) ν                                       (sensor dynamics)
    ω̃(t_n) = sat/quantise( y(t_n) + o(T(t_n)) )               (Eq 1 offset, 16-bit output)

- ``H(s) = ωn² / (s² + 2ζ ωn s + ωn²) · ωc / (s + ωc)``: the second-order sense-mode response
  (natural frequency 1000 Hz, damping 0.707) in series with the first-order 177 Hz low-pass
  (the IAM-20380 DLPF is 176 Hz). DC gain 1.
- The rate path ``H(s) A ω`` is discretised on the fine grid with the first-order hold
  (``scipy.signal.cont2discrete(method='foh')``): exact for the piecewise-linear interpolation
  of the rate samples, so the 1e-4 s truth grid resolves the filter to ~1e-6 relative.
- Noise ``ν``: band-limited white noise in the Simulink sense: independent normal samples of
  variance ``PSD / Ts`` (``PSD = 0.02² dps²/Hz``, ``Ts = 5 ms``) held for ``Ts``; the angle
  random walk is ``√PSD = 0.02 deg/√s``. The held noise is filtered by ``H(s)`` discretised with
  the zero-order hold at the sample period (``method='zoh'``), which is exact because the noise
  is piecewise constant on that grid (``noise_ts_s`` must be a whole number of sample periods).
- Sampling at ``sample_rate_hz`` (200 Hz) at the absolute instants ``n / sample_rate_hz``, which
  must lie on the fine grid; offset ``o + k_T (T - T_ref)`` at the sample instants (its
  variation is far slower than the filter); saturation at the 16-bit full-scale range and
  quantisation to ``1 / sensitivity`` (131, 65.5, 32.8, 16.4 LSB/dps at ±250/500/1000/2000 dps).

Filter state starts in steady state for the first input sample (the sensor has been running
before the record starts); the noise path starts at rest.

:func:`simulate_gyro` (batch) and :class:`GyroSensor` (streaming, chunk by chunk, for a node)
run the same code: for the same seed, chunked output equals the batch output exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import functools
import importlib.machinery
import importlib.util
import math
from pathlib import Path
import sys

import numpy as np

from lct_ff.core.quaternion import attitude_matrix, quat_from_rotvec
from lct_ff.core.validation import as_times, coerce_positive_fields
from lct_ff.errors import LctFfError

__all__ = ['SENSITIVITY_LSB_PER_DPS', 'GyroModelConfig', 'GyroSensor', 'counts_from_rate',
           'gain_matrix', 'rate_from_counts', 'simulate_gyro']

DEG = math.pi / 180.0
#: IAM-20380 sensitivity scale factor per full-scale range (datasheet), LSB/(deg/s): the
#: emulated device's constants (the driver, lct_ff.drivers.iam20380, carries its own)
SENSITIVITY_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
#: the emulated device's FS_SEL register values -> full-scale range (deg/s)
FS_SEL_DPS = (250, 500, 1000, 2000)
COUNT_MIN, COUNT_MAX = -32768, 32767


def _signal():
    """:mod:`scipy.signal`, imported on first use.

    Importing it pulls in scipy.stats, interpolate, optimize and more (about 1 s on this
    machine, more than the whole paper run's start-up budget); a node or a CLI command that
    never filters (the hardware gyro driver, ``--help``) should not pay that at start-up, and
    the default model does not need it at all (:data:`_STORED_FILTERS`, :func:`_lfilter`).
    See ``scripts/benchmark.py startup``.
    """
    # lazy: scipy is slow to import; only _signal() needs it
    from scipy import signal
    return signal


@functools.cache
def _linear_filter_core():
    """The compiled routine behind :func:`scipy.signal.lfilter`, loaded on its own, or None.

    ``scipy.signal.lfilter(b, a, x, axis, zi)`` with ``len(a) > 1`` is a thin wrapper around
    ``scipy.signal._sigtools._linear_filter(b, a, x, axis, zi)``. That extension module depends
    on numpy only, but importing it the normal way first runs ``scipy/signal/__init__.py``
    (about 1 s of imports). It is loaded here from its file and registered under its own name,
    so a later ``import scipy.signal`` reuses the same module. The results are the ones
    lfilter returns, bit for bit (``test_gyro_model.py::test_lfilter_core_equals_scipy_lfilter``
    pins it). It is private scipy API: if the module is missing or different (another scipy
    than the pinned one), this returns None and :func:`_lfilter` uses the public lfilter.
    """
    name = 'scipy.signal._sigtools'
    try:
        if name in sys.modules:
            return sys.modules[name]._linear_filter
        spec = importlib.util.find_spec('scipy')
        folder = Path(next(iter(spec.submodule_search_locations))) / 'signal'
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f'_sigtools{suffix}'
            if path.is_file():
                break
        else:
            return None
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        module = importlib.util.module_from_spec(
            importlib.util.spec_from_file_location(name, path, loader=loader))
        loader.exec_module(module)
        sys.modules.setdefault(name, module)
        core = module._linear_filter
        # a tiny known case, so a changed signature falls back instead of failing later
        y, zf = core(np.array([1.0, 0.5]), np.array([1.0, -0.5]), np.ones(3), -1, np.zeros(1))
        if not (np.array_equal(y, [1.0, 2.0, 2.5]) and np.array_equal(zf, [1.75])):
            return None
        return core
    except Exception:       # any failure here means: use the public lfilter
        return None


def _lfilter(b, a, x, axis, zi):
    """``scipy.signal.lfilter(b, a, x, axis=axis, zi=zi)`` for an IIR ``a`` (``len(a) > 1``)."""
    core = _linear_filter_core()
    if core is None or len(a) < 2:
        return _signal().lfilter(b, a, x, axis=axis, zi=zi)
    return core(np.atleast_1d(b), np.atleast_1d(a), np.asarray(x), axis, np.asarray(zi))


def _lfilter_zi(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``scipy.signal.lfilter_zi(b, a)`` (the state for a unit step input), stored if known."""
    for b_hex, a_hex, zi_hex in _STORED_FILTERS.values():
        if zi_hex is not None and _hex(b) == b_hex and _hex(a) == a_hex:
            return _unhex(zi_hex)
    return _signal().lfilter_zi(b, a)


#: a fine-grid step this close (relative) to a stored one is that one (:func:`_stored_step`)
STORED_STEP_RTOL = 1e-9


def _stored_step(dt_s: float) -> float:
    """``dt_s``, or the step of a stored discretisation within :data:`STORED_STEP_RTOL` of it.

    A sensor measures its step from the grid times, ``t[1] - t[0]``: on a grid far from
    t = 0 (a driver restarted 10 minutes into a run starts at k = 6e6 fine steps) that carries
    the rounding of the times, ~1e-11 relative, so the default model would miss its stored
    filters and import scipy.signal (1-2.6 s of a restarted driver's start-up here) for a
    discretisation that differs by as little. The stored one is the one an uninterrupted run
    uses.
    """
    dt_s = float(dt_s)
    for key in _STORED_FILTERS:
        step = float.fromhex(key[2])
        if abs(dt_s - step) <= STORED_STEP_RTOL * step:
            return step
    return dt_s


def _hex(values) -> tuple[str, ...]:
    return tuple(float(v).hex() for v in np.ravel(values))


def _unhex(values) -> np.ndarray:
    return np.array([float.fromhex(v) for v in values])


#: ``H(s)`` of the default model discretised exactly as :meth:`GyroModelConfig.discrete_filter`
#: computes it with scipy.signal (``cont2discrete``, then ``lfilter_zi`` for the rate path), as
#: float.hex: the default model then runs without importing scipy.signal. Key: (numerator,
#: denominator, dt_s, method); value: (b, a, zi or None). Other models compute theirs.
#: ``test_gyro_model.py::test_stored_discretisations_equal_scipy_bit_for_bit`` recomputes them.
_STORED_FILTERS = {
    (('0x1.471ded7c69bedp+35',),
     ('0x1.0000000000000p+0', '0x1.386461f167688p+13', '0x1.78944a80b58f9p+25',
      '0x1.471ded7c69bedp+35'), '0x1.47ae147ae147bp-8', 'zoh'): (
        ('0x0.0p+0', '0x1.fd7a8482a9d5dp-1', '0x1.1aa7d37e390aap-10', '0x1.1407634a577e1p-42'),
        ('0x1.0000000000000p+0', '-0x1.f8279392cb4b2p-9', '-0x1.dc93fc25f84ebp-40',
         '-0x1.da7663f5e1044p-73'),
        None),
    (('0x1.471ded7c69bedp+35',),
     ('0x1.0000000000000p+0', '0x1.386461f167688p+13', '0x1.78944a80b58f9p+25',
      '0x1.471ded7c69bedp+35'), '0x1.a36e2eb1c432dp-14', 'foh'): (
        ('0x1.879911f73f800p-10', '0x1.b6c24835edf00p-7', '0x1.66bb73d6b7b80p-7',
         '0x1.ad89b99d32800p-11'),
        ('0x1.0000000000000p+0', '-0x1.06c34ec03089ep+1', '0x1.728edc594d0b1p+0',
         '-0x1.78d6af9484d77p-2'),
        ('0x1.ff3c33770464bp-1', '-0x1.115608554ac1ep+0', '0x1.79ad747153740p-2')),
    # the 1 ms fine grid of the acquisition Monte-Carlo (5 x its 200 Hz command rate,
    # lct_ff.sim.acquisition.gyro_propagated_estimate): a campaign worker's first cell would
    # otherwise import scipy.signal (about 1 s, paid once per worker and not shared)
    (('0x1.471ded7c69bedp+35',),
     ('0x1.0000000000000p+0', '0x1.386461f167688p+13', '0x1.78944a80b58f9p+25',
      '0x1.471ded7c69bedp+35'), '0x1.0624dd2f1a9fcp-10', 'foh'): (
        ('0x1.042506821d326p-2', '0x1.a414304c405bap-2', '0x1.65f146998e3eap-7',
         '0x1.d81494b020e09p-13'),
        ('0x1.0000000000000p+0', '-0x1.4a5999d1b3354p-2', '-0x1.f6b152776f889p-10',
         '-0x1.7e28c2ab6cc3dp-15'),
        ('0x1.7ded7cbef16a0p-1', '0x1.ada5ebfde8207p-7', '0x1.1bcf62ad7e090p-12')),
}


def _sensitivity(full_scale_dps) -> float:
    try:
        return SENSITIVITY_LSB_PER_DPS[int(full_scale_dps)]
    except (KeyError, TypeError, ValueError):
        raise LctFfError(f'full_scale_dps must be one of {sorted(SENSITIVITY_LSB_PER_DPS)}, '
                         f'got {full_scale_dps!r}') from None


def counts_from_rate(omega_rad_s, full_scale_dps: int = 250) -> np.ndarray:
    """Rates (rad/s) to signed 16-bit sensor counts (rounded, clipped to int16), dtype int16."""
    sens = _sensitivity(full_scale_dps)
    counts = np.rint(np.asarray(omega_rad_s, dtype=float) / DEG * sens)
    return np.clip(counts, COUNT_MIN, COUNT_MAX).astype(np.int16)


def rate_from_counts(counts, full_scale_dps: int = 250) -> np.ndarray:
    """Signed 16-bit sensor counts to rates (rad/s): ``counts / sensitivity`` in deg/s."""
    return np.asarray(counts, dtype=float) / _sensitivity(full_scale_dps) * DEG


def gain_matrix(scale=(0.0, 0.0, 0.0), non_orthogonality_rad=(0.0, 0.0, 0.0),
                mounting_rotvec_rad=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Eq 1 gain matrix ``A = A_no A_s A_m``.

    Parameters
    ----------
    scale : 3 floats
        Scale-factor errors ``s``: ``A_s = diag(1 + s)``.
    non_orthogonality_rad : 3 floats
        Small axis misalignments ``(yx, zx, zy)`` (rad) of the sensor's y and z axes towards
        the axes before them: ``A_no = [[1, 0, 0], [yx, 1, 0], [zx, zy, 1]]``.
    mounting_rotvec_rad : 3 floats
        Rotation vector (rad) of the sensor frame relative to the body frame:
        ``A_m = Λ(exp(m))`` maps body vectors into the sensor frame (Eq 8).
    """
    s = np.asarray(scale, dtype=float)
    no = np.asarray(non_orthogonality_rad, dtype=float)
    m = np.asarray(mounting_rotvec_rad, dtype=float)
    for name, v in (('scale', s), ('non_orthogonality_rad', no), ('mounting_rotvec_rad', m)):
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise LctFfError(f'{name} must be 3 finite values, got {v.tolist()}')
    a_no = np.array([[1.0, 0.0, 0.0], [no[0], 1.0, 0.0], [no[1], no[2], 1.0]])
    a_s = np.diag(1.0 + s)
    a_m = attitude_matrix(quat_from_rotvec(m))
    return a_no @ a_s @ a_m


def _vec3(value, name: str) -> tuple:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise LctFfError(f'{name} must be 3 finite values, got {value!r}')
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class GyroModelConfig:
    """Settings of the IAM-20380 model (see module docstring); validated on construction.

    Parameters
    ----------
    natural_frequency_hz, damping : float
        Second-order sense-mode response.
    lowpass_hz : float
        First-order low-pass corner (Hz).
    noise_psd_dps2_per_hz : float
        White-noise PSD (deg²/s²/Hz); 0 disables noise.
    noise_ts_s : float
        Hold time of the band-limited noise samples (s), a whole number of sample periods.
    sample_rate_hz : float
        Output data rate (Hz).
    gain_matrix : 3x3
        Eq 1 ``A`` (see :func:`gain_matrix`); identity by default.
    offset_rad_s : 3 floats
        Eq 1 offset ``o`` (rad/s) at the reference temperature.
    offset_temp_coeff_rad_s_per_k : 3 floats
        Offset change per kelvin (rad/s/K).
    reference_temperature_c : float
        Temperature (°C) at which the offset is ``offset_rad_s``.
    full_scale_dps : int
        ±250/500/1000/2000 deg/s.
    quantise, saturate : bool
        16-bit quantisation / clipping to the full-scale range.
    dynamics : bool
        Apply ``H(s)``; false gives an ideal (instantaneous) sensor, useful in tests.
    bias_instability_dps : float
        Bias instability ``B`` (deg/s) in the IEEE 952 sense: a flicker (1/f) bias whose Allan
        deviation floor is ``B √(2 ln 2 / π) ≈ 0.664 B`` between ``flicker_tau_s`` bounds. It
        is a sum of first-order Gauss-Markov processes with log-spaced time constants (equal
        variances ``h ln 3``, ``h = B²/π``, which gives ``S(f) = h / f`` in between). 0: off.
    flicker_tau_s : (float, float)
        Shortest and longest Gauss-Markov time constant (s) of that sum.
    rate_random_walk_dps_per_sqrt_s : float
        Rate random walk ``K`` (deg/s/√s) of the bias: Allan deviation ``K √(τ/3)``. 0: off.
    """

    natural_frequency_hz: float = 1000.0
    damping: float = 0.707
    lowpass_hz: float = 177.0
    noise_psd_dps2_per_hz: float = 0.02 ** 2
    noise_ts_s: float = 0.005
    sample_rate_hz: float = 200.0
    gain_matrix: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    offset_rad_s: tuple = (0.0, 0.0, 0.0)
    offset_temp_coeff_rad_s_per_k: tuple = (0.0, 0.0, 0.0)
    reference_temperature_c: float = 25.0
    full_scale_dps: int = 250
    quantise: bool = True
    saturate: bool = True
    dynamics: bool = True
    bias_instability_dps: float = 0.0
    flicker_tau_s: tuple = (0.1, 1.0e4)
    rate_random_walk_dps_per_sqrt_s: float = 0.0
    _noise_hold: int = field(init=False, repr=False, compare=False, default=1)

    def __post_init__(self):
        coerce_positive_fields(self, 'natural_frequency_hz', 'damping', 'lowpass_hz',
                               'noise_ts_s', 'sample_rate_hz')
        psd = float(self.noise_psd_dps2_per_hz)
        if not (math.isfinite(psd) and psd >= 0):
            raise LctFfError(f'noise_psd_dps2_per_hz must be >= 0, got {psd!r}')
        object.__setattr__(self, 'noise_psd_dps2_per_hz', psd)
        hold = self.noise_ts_s * self.sample_rate_hz
        if abs(hold - round(hold)) > 1e-9 or round(hold) < 1:
            raise LctFfError(f'noise_ts_s ({self.noise_ts_s} s) must be a whole number of '
                             f'sample periods (1/{self.sample_rate_hz} s)')
        object.__setattr__(self, '_noise_hold', int(round(hold)))
        a = np.asarray(self.gain_matrix, dtype=float)
        if a.shape != (3, 3) or not np.all(np.isfinite(a)) or abs(np.linalg.det(a)) < 1e-9:
            raise LctFfError(f'gain_matrix must be a finite, invertible 3x3 matrix, '
                             f'got {np.asarray(self.gain_matrix).tolist()}')
        object.__setattr__(self, 'gain_matrix', tuple(tuple(float(x) for x in r) for r in a))
        object.__setattr__(self, 'offset_rad_s', _vec3(self.offset_rad_s, 'offset_rad_s'))
        object.__setattr__(self, 'offset_temp_coeff_rad_s_per_k',
                           _vec3(self.offset_temp_coeff_rad_s_per_k,
                                 'offset_temp_coeff_rad_s_per_k'))
        t_ref = float(self.reference_temperature_c)
        if not math.isfinite(t_ref):
            raise LctFfError(f'reference_temperature_c must be finite, got {t_ref!r}')
        object.__setattr__(self, 'reference_temperature_c', t_ref)
        _sensitivity(self.full_scale_dps)
        object.__setattr__(self, 'full_scale_dps', int(self.full_scale_dps))
        for name in ('bias_instability_dps', 'rate_random_walk_dps_per_sqrt_s'):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise LctFfError(f'{name} must be >= 0, got {getattr(self, name)!r}')
            object.__setattr__(self, name, v)
        lo, hi = (float(x) for x in self.flicker_tau_s)
        if not (math.isfinite(hi) and 0 < lo < hi):
            raise LctFfError(f'flicker_tau_s must be (lo, hi) with 0 < lo < hi, got '
                             f'{self.flicker_tau_s!r}')
        object.__setattr__(self, 'flicker_tau_s', (lo, hi))

    @property
    def arw_rad_per_sqrt_s(self) -> float:
        """Angle random walk ``N = √PSD`` (rad/√s) of the white rate noise."""
        return math.sqrt(self.noise_psd_dps2_per_hz) * DEG

    def flicker_components(self) -> tuple[np.ndarray, float]:
        """Time constants (s) and the common 1-σ (deg/s) of the Gauss-Markov sum."""
        lo, hi = self.flicker_tau_s
        n = int(math.ceil(math.log(hi / lo) / math.log(3.0))) + 1
        taus = lo * 3.0 ** np.arange(n)
        h = self.bias_instability_dps ** 2 / math.pi
        return taus, math.sqrt(h * math.log(3.0))   # one-sided PSD 4σ²τ/(1+(2πfτ)²) each

    # ---------------------------------------------------------------------------------------
    @property
    def sensitivity_lsb_per_dps(self) -> float:
        return _sensitivity(self.full_scale_dps)

    @property
    def noise_sigma_rad_s(self) -> float:
        """Standard deviation of one held noise sample: ``√(PSD / Ts)`` (rad/s)."""
        return math.sqrt(self.noise_psd_dps2_per_hz / self.noise_ts_s) * DEG

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``H(s)`` as (numerator, denominator) polynomial coefficients."""
        wn = 2 * math.pi * self.natural_frequency_hz
        wc = 2 * math.pi * self.lowpass_hz
        num = np.array([wn * wn * wc])
        den = np.polymul([1.0, 2 * self.damping * wn, wn * wn], [1.0, wc])
        return num, den

    def frequency_response(self, f_hz) -> np.ndarray:
        """Analytic complex ``H(j 2π f)`` of the sensor dynamics."""
        num, den = self.transfer_function()
        s = 2j * math.pi * np.asarray(f_hz, dtype=float)
        return np.polyval(num, s) / np.polyval(den, s)

    def discrete_filter(self, dt_s: float, method: str) -> tuple[np.ndarray, np.ndarray]:
        """``H(s)`` discretised at ``dt_s`` (``'foh'`` or ``'zoh'``) as lfilter (b, a).

        ``scipy.signal.cont2discrete``; the default model's discretisations at the steps the
        project runs it at are stored (:data:`_STORED_FILTERS`, the same bits) so that it runs
        without scipy.signal.
        """
        num, den = self.transfer_function()
        stored = _STORED_FILTERS.get((_hex(num), _hex(den), _stored_step(dt_s).hex(), method))
        if stored is not None:
            return _unhex(stored[0]), _unhex(stored[1])
        b, a, _ = _signal().cont2discrete((num, den), float(dt_s), method=method)
        b = np.ravel(b)
        return b / a[0], np.asarray(a, dtype=float) / a[0]



class GyroSensor:
    """Streaming IAM-20380 model: feed the true rate on a fine grid chunk by chunk.

    Parameters
    ----------
    config : GyroModelConfig
    rng : numpy.random.Generator
        Source of the noise; the same seed gives the same samples however the input is cut.
    """

    def __init__(self, config: GyroModelConfig, rng: np.random.Generator):
        if not isinstance(config, GyroModelConfig):
            raise LctFfError(f'config must be a GyroModelConfig, got {type(config).__name__}')
        if not isinstance(rng, np.random.Generator):
            raise LctFfError('rng must be a numpy.random.Generator (np.random.default_rng(seed))')
        self.config = config
        self.rng = rng
        self._a = np.asarray(config.gain_matrix)
        self._a_is_identity = bool(np.array_equal(self._a, np.eye(3)))
        self._dt = None
        self._t_next = None          # expected time of the next fine-grid point
        self._zi_rate = None
        self._b_rate = self._a_rate = None
        fs = config.sample_rate_hz
        self._b_noise, self._a_noise = config.discrete_filter(1.0 / fs, 'zoh')
        self._zi_noise = np.zeros((max(len(self._a_noise), len(self._b_noise)) - 1, 3))
        self._noise_value = np.zeros(3)
        self._noise_epoch = None
        self._last_sample = None     # absolute index of the last emitted sample
        self._flicker = None         # Gauss-Markov states (components, 3), deg/s
        self._rrw = np.zeros(3)      # rate random walk state, deg/s

    def _init_grid(self, t: np.ndarray, u0: np.ndarray) -> None:
        if t.size < 2:
            raise LctFfError('the first chunk must hold at least 2 fine-grid times')
        self._dt = float(t[1] - t[0])
        if not self._dt > 0:
            raise LctFfError('fine-grid times must increase')
        self._b_rate, self._a_rate = self.config.discrete_filter(self._dt, 'foh')
        zi = _lfilter_zi(self._b_rate, self._a_rate)
        self._zi_rate = u0[:, None] * zi[None, :]    # steady state for the first input

    def step(self, t_s_chunk, omega_true_chunk, temperature_c=None):
        """Advance over a chunk of the fine grid; return the samples that fall in it.

        Parameters
        ----------
        t_s_chunk : array_like, shape (M,)
            Fine-grid times (s), uniform and continuing the previous chunk.
        omega_true_chunk : array_like, shape (M, 3)
            True body rates (rad/s) at those times.
        temperature_c : float or array_like (M,), optional
            Sensor temperature (°C); the reference temperature when omitted.

        Returns
        -------
        t_samples_s : ndarray (K,)
        omega_meas_rad_s : ndarray (K, 3)
        """
        t = as_times(t_s_chunk, 't_s_chunk')
        w = np.asarray(omega_true_chunk, dtype=float)
        if w.shape != (t.size, 3):
            raise LctFfError(f'omega_true_chunk must have shape ({t.size}, 3), got {w.shape}')
        return self._step(t, w.T, temperature_c)

    def step_components(self, t_s_chunk, omega_true_by_axis, temperature_c=None):
        """:meth:`step` with the rates component-first, shape (3, M) (saves two copies)."""
        t = as_times(t_s_chunk, 't_s_chunk')
        w = np.asarray(omega_true_by_axis, dtype=float)
        if w.shape != (3, t.size):
            raise LctFfError(f'omega_true_by_axis must have shape (3, {t.size}), '
                             f'got {w.shape}')
        return self._step(t, w, temperature_c)

    def _step(self, t: np.ndarray, w: np.ndarray, temperature_c):
        if not np.all(np.isfinite(w)):
            raise LctFfError('omega_true_chunk must be finite')
        cfg = self.config
        u = w if self._a_is_identity else self._a @ w                # Eq 1 gain, (3, M)
        if self._dt is None:
            self._init_grid(t, u[:, 0])
        dt = self._dt
        if self._t_next is not None and abs(t[0] - self._t_next) > 1e-6 * dt:
            raise LctFfError(f'chunk starts at {t[0]!r} s but the grid continues at '
                             f'{self._t_next!r} s')
        if t.size > 1 and abs((t[-1] - t[0]) / (t.size - 1) - dt) > 1e-6 * dt:
            raise LctFfError(f'fine-grid step must stay {dt:g} s')
        self._t_next = float(t[-1]) + dt
        if cfg.dynamics:
            y, self._zi_rate = _lfilter(self._b_rate, self._a_rate, np.ascontiguousarray(u),
                                        -1, self._zi_rate)
        else:
            y = u
        # sample instants n / fs lying in this chunk
        fs = cfg.sample_rate_hz
        n_first = math.ceil(t[0] * fs - 1e-6)
        n_last = math.floor(t[-1] * fs + 1e-6)
        if self._last_sample is not None:
            n_first = max(n_first, self._last_sample + 1)
        n = np.arange(n_first, n_last + 1)
        t_samp = n / fs
        idx = np.rint((t_samp - t[0]) / dt).astype(np.int64)
        if n.size and np.abs(t[idx] - t_samp).max() > 1e-6 * dt + 1e-12:
            raise LctFfError(f'sample instants (1/{fs:g} s) must be points of the fine grid '
                             f'(step {dt:g} s)')
        if n.size:
            self._last_sample = int(n[-1])
        out = y[:, idx].T
        if n.size and cfg.noise_psd_dps2_per_hz > 0:
            out = out + self._noise(n)
        if n.size and (cfg.bias_instability_dps > 0 or cfg.rate_random_walk_dps_per_sqrt_s > 0):
            out = out + self._bias_noise(n.size)
        if n.size:
            temp = cfg.reference_temperature_c if temperature_c is None else temperature_c
            temp = np.asarray(temp, dtype=float)
            if temp.ndim == 1:
                if temp.shape != t.shape:
                    raise LctFfError(f'temperature_c must be a scalar or have shape {t.shape}')
                temp = temp[idx]
            offset = (np.asarray(cfg.offset_rad_s)
                      + np.asarray(cfg.offset_temp_coeff_rad_s_per_k)
                      * (temp - cfg.reference_temperature_c)[..., None])   # Eq 1 offset
            out = out + offset
        return t_samp, self._output(out)

    def _bias_noise(self, k: int) -> np.ndarray:
        """Flicker (bias instability) plus rate random walk at the next ``k`` samples, rad/s.

        Exact discretisation at the sample period: ``x ← φ x + √(1 − φ²) σ w`` per
        Gauss-Markov component, ``b ← b + K √Δt w`` for the walk (state kept across chunks).
        """
        cfg = self.config
        dt = 1.0 / cfg.sample_rate_hz
        out = np.zeros((k, 3))
        if cfg.bias_instability_dps > 0:
            taus, sigma = cfg.flicker_components()
            phi = np.exp(-dt / taus)
            if self._flicker is None:          # stationary start: the sensor has been running
                self._flicker = self.rng.standard_normal((taus.size, 3)) * sigma
            w = self.rng.standard_normal((taus.size, k, 3)) * sigma
            for i in range(taus.size):
                x, _ = _lfilter(np.array([math.sqrt(1.0 - phi[i] ** 2)]),
                                np.array([1.0, -phi[i]]), w[i], 0,
                                (phi[i] * self._flicker[i])[None, :])
                self._flicker[i] = x[-1]
                out += x
        if cfg.rate_random_walk_dps_per_sqrt_s > 0:
            steps = self.rng.standard_normal((k, 3)) * (cfg.rate_random_walk_dps_per_sqrt_s
                                                        * math.sqrt(dt))
            walk = self._rrw + np.cumsum(steps, axis=0)
            self._rrw = walk[-1].copy()
            out += walk
        return out * DEG

    def _noise(self, n: np.ndarray) -> np.ndarray:
        """Filtered band-limited noise at samples ``n`` (the input held over [n, n+1))."""
        cfg = self.config
        epoch = n // cfg._noise_hold
        new = np.ones(n.size, dtype=bool)
        new[1:] = epoch[1:] != epoch[:-1]
        if self._noise_epoch is not None:
            new[0] = epoch[0] != self._noise_epoch
        draws = self.rng.standard_normal((int(new.sum()), 3)) * cfg.noise_sigma_rad_s
        # held values: each sample takes the latest draw (or the value held from before)
        vals = np.vstack([self._noise_value[None, :], draws])
        u = vals[np.cumsum(new)]
        self._noise_value = u[-1].copy()
        self._noise_epoch = int(epoch[-1])
        if not cfg.dynamics:
            return u
        y, self._zi_noise = _lfilter(self._b_noise, self._a_noise, u, 0, self._zi_noise)
        return y

    def _output(self, omega: np.ndarray) -> np.ndarray:
        cfg = self.config
        sens = cfg.sensitivity_lsb_per_dps
        if cfg.quantise:
            counts = np.rint(omega / DEG * sens)
            if cfg.saturate:
                np.clip(counts, COUNT_MIN, COUNT_MAX, out=counts)
            return counts / sens * DEG
        if cfg.saturate:
            return np.clip(omega, COUNT_MIN / sens * DEG, COUNT_MAX / sens * DEG)
        return omega


def simulate_gyro(t_truth_s, omega_true_rad_s, config: GyroModelConfig | None = None,
                  rng: np.random.Generator | None = None, temperature_c=None):
    """Batch IAM-20380 model: gyro samples from the true rate on a fine grid.

    Parameters
    ----------
    t_truth_s : array_like (N,)
        Uniform fine grid (s), e.g. the 1e-4 s truth grid.
    omega_true_rad_s : array_like (N, 3)
        True body rates (rad/s).
    config : GyroModelConfig, optional
    rng : numpy.random.Generator
        Noise source (required when the noise PSD is non-zero).
    temperature_c : float or array_like (N,), optional

    Returns
    -------
    t_samples_s : ndarray (K,)
        Sample instants ``n / sample_rate_hz`` within the grid.
    omega_meas_rad_s : ndarray (K, 3)
    """
    config = GyroModelConfig() if config is None else config
    if rng is None:
        if config.noise_psd_dps2_per_hz > 0:
            raise LctFfError('rng is required when noise_psd_dps2_per_hz > 0 '
                             '(pass np.random.default_rng(seed))')
        rng = np.random.default_rng(0)
    return GyroSensor(config, rng).step(t_truth_s, omega_true_rad_s, temperature_c)
