"""Settings of the MEKF (:class:`lct_ff.core.mekf.Mekf`): one frozen, validated dataclass.

:class:`MekfConfig` holds every setting of the filter and its three rate models (the classic
MEKF, the rate-state model and the harmonic model; the model equations are in the docstring of
:mod:`lct_ff.core.mekf`) with units in the names, and checks them in ``__post_init__``: a bad
value raises :class:`lct_ff.errors.LctFfError` naming the field, the value and what was
expected. :data:`PARAMETER_FIELDS` and :func:`config_from_parameters` map the
``attitude_propagator`` node's parameters onto it, so the node and the offline runs
(:mod:`lct_ff.sim.offline`) build the same settings from the same mapping.

The defaults that describe the motion (``angular_accel_psd_rad2_s3``, ``harmonic_band_hz``,
``harmonic_window_s``, ``harmonic_rate_sigma_rad_s``) come from :mod:`lct_ff.core.tuning`,
which also holds the rules that turn data into settings.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from lct_ff.core.quaternion import as_vector3
from lct_ff.core.tuning import (
    DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3,
    DEFAULT_RATE_SIGMA_RAD_S,
    IDENTIFICATION_WINDOW_S,
    SEARCH_BAND_HZ,
)
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

__all__ = ['DEG', 'PARAMETER_FIELDS', 'RATE_MODELS', 'MekfConfig', 'config_from_parameters']

#: one degree (rad)
DEG = math.pi / 180.0
#: motion models of the rate states (:attr:`MekfConfig.rate_model`)
RATE_MODELS = ('random_walk', 'harmonic')


@dataclass(frozen=True)
class MekfConfig:
    """Settings of the MEKF (frozen, validated).

    Parameters
    ----------
    arw_rad_per_sqrt_s : float
        Angle random walk ``σ_v`` (rad/√s), e.g. from the gyro data sheet or ``lct-ff allan``.
    bias_rw_rad_per_s_sqrt_s : float
        Rate random walk ``σ_u`` (rad/s/√s) driving the bias states (bias instability and
        drift; see :func:`lct_ff.core.tuning.bias_walk_from_instability`).
    adcs_noise_rad : float
        1-σ knowledge noise per axis of an ADCS quaternion (rad).
    adcs_latency_s : float
        Age of an ADCS quaternion at its stamp (s): it is applied at ``stamp − latency``.
    adcs_latency_jitter_s : float
        1-σ of the unknown part of that age (s); enters ``R`` as ``σ_j² ω̂ ω̂ᵀ``.
    initial_attitude_sigma_rad, initial_bias_sigma_rad_s : float
        1-σ of the first ADCS attitude's error (before ``R`` is added) and of the initial bias.
    initial_bias_rad_s : 3 floats
        Initial bias estimate (measured minus true, rad/s).
    estimate_scale : bool
        Add the three scale-factor states.
    scale_rw_per_sqrt_s, initial_scale_sigma : float
        Random walk and initial 1-σ of the scale factors (used with ``estimate_scale``).
    rate_states : bool
        Add three angular-rate states (the *rate model* of :mod:`lct_ff.core.mekf`): the rate is
        driven by a white angular acceleration and the gyro becomes a measurement of
        ``ω + β`` at every sample instead of the input of the kinematics.
    angular_accel_psd_rad2_s3 : float
        PSD ``q_α`` (rad²/s³) of that angular acceleration (used with ``rate_states``; see
        :func:`lct_ff.core.tuning.angular_accel_psd_for`).
    initial_rate_sigma_rad_s : float
        1-σ of the first rate estimate (used with ``rate_states``).
    rate_model : {'random_walk', 'harmonic'}
        The motion model of the rate states (with ``rate_states``): a random walk driven by
        ``angular_accel_psd_rad2_s3``, or two identified oscillators per axis (module
        docstring, "Harmonic rate model").
    harmonic_band_hz : (float, float)
        Band (Hz) searched for the oscillators' frequencies (``rate_model='harmonic'``).
    harmonic_window_s : float
        Length (s) of the gyro record whose periodogram gives the frequencies.
    harmonic_coherence_s : float
        Time (s) over which an oscillator forgets its amplitude (``1/λ``).
    harmonic_rate_sigma_rad_s : float
        RMS rate per axis of the motion (rad/s): the oscillators' stationary spread (the start
        value with ``identify_online``).
    identify_online : bool
        Identify ``q_α`` and the spread from the sliding gyro window at every ADCS update
        (rate and harmonic models); False keeps the configured values.
    consistency_window : int
        ADCS updates the harmonic model's consistency monitor sums the NIS over.
    consistency_false_alarm : float
        Its χ² tail probability (0.001: the lines are dropped when the sum exceeds the
        99.9 % quantile of a χ² with ``3 consistency_window`` degrees of freedom).
    recover_after_rejections : int
        Updates refused in a row by the gate after which the next is taken with a widened
        attitude covariance (and, when the filter is lost again before as many updates were
        accepted after that recovery, with the bias covariance re-opened as well).
    innovation_gate : float
        Largest accepted normalised innovation squared (χ², 3 dof).
    attitude_jitter_rad : float
        1-σ per axis (rad) of attitude motion the rate model does not follow (above the ADCS
        rate, below the gyro noise; :func:`lct_ff.core.tuning.motion_from_attitudes`): an
        ADCS attitude differs from the attitude the model follows by it (added to the ADCS
        ``R``), and so does the truth from the estimate (added to the published attitude
        covariance). 0 by default.
    history_s : float
        How far back (s) an update may be applied (covers the latency and the arrival order).
    gap_s : float
        A gyro step longer than this (s) is counted in :attr:`Mekf.gaps`.
    """

    arw_rad_per_sqrt_s: float = 0.02 * DEG
    bias_rw_rad_per_s_sqrt_s: float = 2e-5 * DEG
    adcs_noise_rad: float = 0.0005 * DEG
    adcs_latency_s: float = 0.0
    adcs_latency_jitter_s: float = 0.0
    initial_attitude_sigma_rad: float = 0.01 * DEG
    initial_bias_sigma_rad_s: float = 0.1 * DEG
    initial_bias_rad_s: tuple = (0.0, 0.0, 0.0)
    estimate_scale: bool = False
    scale_rw_per_sqrt_s: float = 1e-6
    initial_scale_sigma: float = 0.01
    rate_states: bool = False
    angular_accel_psd_rad2_s3: float = DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3
    initial_rate_sigma_rad_s: float = 0.01
    rate_model: str = 'random_walk'
    harmonic_band_hz: tuple = SEARCH_BAND_HZ
    harmonic_window_s: float = IDENTIFICATION_WINDOW_S
    harmonic_coherence_s: float = 2.5
    harmonic_rate_sigma_rad_s: float = DEFAULT_RATE_SIGMA_RAD_S
    identify_online: bool = True
    consistency_window: int = 10
    consistency_false_alarm: float = 1e-3
    recover_after_rejections: int = 3
    innovation_gate: float = 100.0
    attitude_jitter_rad: float = 0.0
    history_s: float = 2.0
    gap_s: float = 0.05

    def __post_init__(self):
        for name in ('arw_rad_per_sqrt_s', 'initial_attitude_sigma_rad',
                     'initial_bias_sigma_rad_s', 'innovation_gate', 'gap_s',
                     'initial_scale_sigma'):
            object.__setattr__(self, name, finite_float(f'MekfConfig.{name}',
                                                        getattr(self, name), positive=True))
        for name in ('bias_rw_rad_per_s_sqrt_s', 'adcs_noise_rad', 'adcs_latency_s',
                     'adcs_latency_jitter_s', 'scale_rw_per_sqrt_s', 'history_s',
                     'angular_accel_psd_rad2_s3', 'initial_rate_sigma_rad_s',
                     'attitude_jitter_rad'):
            v = finite_float(f'MekfConfig.{name}', getattr(self, name))
            if v < 0:
                raise LctFfError(f'MekfConfig.{name} must be >= 0, got {v!r}')
            object.__setattr__(self, name, v)
        if self.history_s <= self.adcs_latency_s:
            raise LctFfError(f'MekfConfig.history_s ({self.history_s} s) must exceed '
                             f'adcs_latency_s ({self.adcs_latency_s} s): the update is applied '
                             f'that far back')
        b = as_vector3(self.initial_bias_rad_s, 'MekfConfig.initial_bias_rad_s')
        if b.shape != (3,):
            raise LctFfError(f'MekfConfig.initial_bias_rad_s must be 3 values, got {b.shape}')
        object.__setattr__(self, 'initial_bias_rad_s', tuple(float(x) for x in b))
        if not isinstance(self.estimate_scale, (bool, np.bool_)):
            raise LctFfError(f'MekfConfig.estimate_scale must be a bool, got '
                             f'{self.estimate_scale!r}')
        object.__setattr__(self, 'estimate_scale', bool(self.estimate_scale))
        if not isinstance(self.rate_states, (bool, np.bool_)):
            raise LctFfError(f'MekfConfig.rate_states must be a bool, got {self.rate_states!r}')
        object.__setattr__(self, 'rate_states', bool(self.rate_states))
        if self.rate_states and self.estimate_scale:
            raise LctFfError('MekfConfig: rate_states and estimate_scale cannot be combined '
                             '(the rate model has no scale-factor states)')
        if self.rate_model not in RATE_MODELS:
            raise LctFfError(f'MekfConfig.rate_model must be one of {RATE_MODELS}, got '
                             f'{self.rate_model!r}')
        if self.rate_model == 'harmonic':
            if not self.rate_states:
                raise LctFfError("MekfConfig: rate_model 'harmonic' needs rate_states=True")
            try:
                lo, hi = (float(x) for x in self.harmonic_band_hz)
            except (TypeError, ValueError):
                raise LctFfError(f'MekfConfig.harmonic_band_hz must be (low, high) in Hz, got '
                                 f'{self.harmonic_band_hz!r}') from None
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
                raise LctFfError(f'MekfConfig.harmonic_band_hz must be (low, high) with '
                                 f'0 < low < high, got {self.harmonic_band_hz!r}')
            object.__setattr__(self, 'harmonic_band_hz', (lo, hi))
            for name in ('harmonic_window_s', 'harmonic_coherence_s',
                         'harmonic_rate_sigma_rad_s'):
                object.__setattr__(self, name, finite_float(f'MekfConfig.{name}',
                                                            getattr(self, name), positive=True))
            if self.harmonic_window_s < 4.0:
                raise LctFfError(f'MekfConfig.harmonic_window_s must be >= 4 s (the line '
                                 f'search resolves 1/window), got {self.harmonic_window_s}')
        if not isinstance(self.identify_online, (bool, np.bool_)):
            raise LctFfError(f'MekfConfig.identify_online must be a bool, got '
                             f'{self.identify_online!r}')
        object.__setattr__(self, 'identify_online', bool(self.identify_online))
        if not (isinstance(self.consistency_window, (int, np.integer))
                and self.consistency_window >= 2):
            raise LctFfError(f'MekfConfig.consistency_window must be an integer >= 2 updates, '
                             f'got {self.consistency_window!r}')
        if not 0 < self.consistency_false_alarm < 0.5:
            raise LctFfError(f'MekfConfig.consistency_false_alarm must be in (0, 0.5), got '
                             f'{self.consistency_false_alarm!r}')
        if not (isinstance(self.recover_after_rejections, (int, np.integer))
                and self.recover_after_rejections >= 1):
            raise LctFfError(f'MekfConfig.recover_after_rejections must be an integer >= 1, '
                             f'got {self.recover_after_rejections!r}')
        if self.rate_states and not (self.angular_accel_psd_rad2_s3 > 0
                                     and self.initial_rate_sigma_rad_s > 0):
            raise LctFfError(f'MekfConfig: rate_states needs angular_accel_psd_rad2_s3 > 0 and '
                             f'initial_rate_sigma_rad_s > 0, got '
                             f'{self.angular_accel_psd_rad2_s3!r} and '
                             f'{self.initial_rate_sigma_rad_s!r}')

    @property
    def harmonic(self) -> bool:
        return self.rate_states and self.rate_model == 'harmonic'

    @property
    def n_states(self) -> int:
        if self.harmonic:
            return 18
        return 9 if (self.estimate_scale or self.rate_states) else 6

    @property
    def bias_slice(self) -> slice:
        """Where the bias states are in the error state."""
        if self.harmonic:
            return slice(15, 18)
        return slice(6, 9) if self.rate_states else slice(3, 6)

    def initial_covariance(self) -> np.ndarray:
        """``P₀`` (attitude block without ``R``: the first update adds it)."""
        d = [self.initial_attitude_sigma_rad ** 2] * 3
        if self.harmonic:            # starts in the walk fallback: the rate on oscillator 0
            for _ in range(3):
                d += [self.initial_rate_sigma_rad_s ** 2, 0.0, 0.0, 0.0]
        elif self.rate_states:
            d += [self.initial_rate_sigma_rad_s ** 2] * 3
        d += [self.initial_bias_sigma_rad_s ** 2] * 3
        if self.estimate_scale:
            d += [self.initial_scale_sigma ** 2] * 3
        return np.diag(d)


#: ``attitude_propagator`` parameter name -> :class:`MekfConfig` field
PARAMETER_FIELDS = {
    'mekf_arw_rad_per_sqrt_s': 'arw_rad_per_sqrt_s',
    'mekf_bias_rw_rad_per_s_sqrt_s': 'bias_rw_rad_per_s_sqrt_s',
    'mekf_adcs_noise_rad': 'adcs_noise_rad',
    'mekf_adcs_latency_s': 'adcs_latency_s',
    'mekf_adcs_latency_jitter_s': 'adcs_latency_jitter_s',
    'mekf_initial_bias_sigma_rad_s': 'initial_bias_sigma_rad_s',
    'mekf_estimate_scale': 'estimate_scale',
    'mekf_angular_accel_psd_rad2_s3': 'angular_accel_psd_rad2_s3',
    'mekf_harmonic_band_hz': 'harmonic_band_hz',
    'mekf_harmonic_window_s': 'harmonic_window_s',
    'mekf_harmonic_coherence_s': 'harmonic_coherence_s',
    'mekf_harmonic_rate_sigma_rad_s': 'harmonic_rate_sigma_rad_s',
    'mekf_identify_online': 'identify_online',
    'mekf_attitude_jitter_rad': 'attitude_jitter_rad',
    'replay_window_s': 'history_s',
    'gyro_max_gap_s': 'gap_s',
}


def config_from_parameters(values: dict) -> MekfConfig:
    """The :class:`MekfConfig` of an ``attitude_propagator`` parameter mapping (the keys of
    :data:`PARAMETER_FIELDS` that are present; the others keep their defaults;
    ``method: mekf_rate`` sets ``rate_states``, ``method: mekf_harmonic`` also
    ``rate_model='harmonic'``)."""
    kw = {f: values[k] for k, f in PARAMETER_FIELDS.items() if k in values}
    if 'harmonic_band_hz' in kw:
        kw['harmonic_band_hz'] = tuple(kw['harmonic_band_hz'])
    kw['rate_states'] = values.get('method') in ('mekf_rate', 'mekf_harmonic')
    if values.get('method') == 'mekf_harmonic':
        kw['rate_model'] = 'harmonic'
    return MekfConfig(**kw)
