"""Calibration in the loop: the project's own calibrations, run on data from the emulated devices.

The bench's commander and gyro calibrator must not be handed the truth the simulation drew. This
module produces what a user would have after calibrating the bench hardware, from data only:

1. **Static gyro calibration (Section IV.B.1, Eq 1-2).** The turntable profile
   (:class:`lct_ff.sim.turntable.TurntableProfile`) is sampled by the gyro emulator with the
   bench gyro's as-built error model (the ``gyro_driver`` parameters: gain matrix, offset, noise,
   quantisation); :func:`lct_ff.core.calibration.fit_static_calibration` fits ``C``, ``b``
   against the table's rate (its encoders), as on the real bench.
2. **Mounting (Section IV.B.1, Table 3, Eq 24-26).** The body turns about all three nominal
   axes (:class:`MountingManoeuvre`: the roll about the beam, which the FSM cannot see, is
   excited as much as the other two, with equal rate amplitudes and whole numbers of cycles in
   the fit window, so that the least-squares fit of Eq 24 is not biased by it). The terminal
   keeps the beacon centred on the QPD by steering the mirror (an ideal tracker on the as-built
   plant, :mod:`lct_ff.sim.plant`); it knows its mirror only through the DAC codes it sent and
   its *nominal* chain, so its FSM-frame
   rates are ``ω_fsm = −dφ_nom/dt`` of those angles (the beacon moves opposite to the body). The
   gyro emulator measures the same motion; the static calibration of step 1 corrects it; then
   :func:`lct_ff.core.mounting.reconstruct_mounting` fits ``R_gyro_from_fsm``. The commander's
   ``fsm_from_body`` is its transpose (the gyro frame is the body frame after step 1).

:func:`calibrate_bench` runs both and returns a :class:`BenchCalibration`, which also carries the
truth each fit should have found and the error against it (the report a user cannot have, kept
apart from the values the nodes load), and the fingerprints of the devices it was made on
(:func:`gyro_fingerprint`, :meth:`lct_ff.sim.plant.PlantParams.fingerprint`): a calibration is
only valid for the devices it was measured on.
"""
from __future__ import annotations

from dataclasses import dataclass
import hashlib
import json
import math

import numpy as np

from lct_ff.core.calibration import StaticCalibration, calibration_error, fit_static_calibration
from lct_ff.core.fsm import FsmChainConfig, mech_from_dac, mech_to_optical_exa
from lct_ff.core.mounting import reconstruct_mounting
from lct_ff.errors import LctFfError
from lct_ff.sim import plant as P
from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro
from lct_ff.sim.streams import GYRO_MODEL_FIELDS, gyro_model_config
from lct_ff.sim.truth import integrate_attitude
from lct_ff.sim.turntable import TurntableProfile

DEG = math.pi / 180.0
#: the gyro_driver parameters that make up the device (its as-built error model)
GYRO_DEVICE_KEYS = ('gain_matrix', 'offset_rad_s', 'offset_temp_coeff_rad_s_per_k',
                    'reference_temperature_c', 'full_scale_dps')


def gyro_fingerprint(gyro_params: dict) -> str:
    """A short hash of the gyro's as-built error model (names the device a calibration fits)."""
    model = gyro_model_config({'rate_hz': float(gyro_params.get('rate_hz', 200.0)),
                               **{k: v for k, v in gyro_params.items()
                                  if k in GYRO_MODEL_FIELDS}})
    data = {k: np.asarray(getattr(model, k), float).round(15).tolist()
            for k in GYRO_DEVICE_KEYS}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class MountingManoeuvre:
    """Three sinusoids about the nominal FSM axes (x, y, and the beam axis z).

    ``ω_nom,i(t) = R cos(ω_i t)`` with ``ω_i = 2π cycles_i / window_s``: equal rate amplitudes
    ``R`` and whole numbers of cycles in the fit window ``[start_s, start_s + window_s)``, so
    that the three axes are uncorrelated there, and zero-mean angles ``(R / ω_i) sin(ω_i t)``
    (an offset pointing angle would couple the roll rate into the FSM rates, ``ω_z φ``). The
    body rate is ``axis_mapᵀ ω_nom``. The angle amplitudes (about 0.5 deg) keep the beacon
    within the mirror's range and the second-order kinematic bias of Eq 24 small (it grows with
    the square of the angle).
    """

    rate_amplitude_deg_s: float = 8.0
    #: 3.0, 2.5 and 3.5 Hz: no cycle count is a sum or difference of the others (up to three
    #: terms), so the products the finite angles bring in stay uncorrelated with the rates
    cycles: tuple = (887, 741, 1031)
    window_s: float = 296.0
    start_s: float = 1.0
    axis_map: tuple = ((0, 0, 1), (0, 1, 0), (-1, 0, 0))

    @property
    def duration_s(self) -> float:
        return self.window_s + 2.0 * self.start_s

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, float)[..., None]
        w = 2 * np.pi * np.asarray(self.cycles, float) / self.window_s
        nom = self.rate_amplitude_deg_s * DEG * np.cos(w * t)
        return nom @ np.asarray(self.axis_map, float)         # axis_mapᵀ ω_nom, row form


@dataclass(frozen=True)
class BenchCalibration:
    """Outcome of :func:`calibrate_bench`: what the nodes load, and how good it is."""

    static: StaticCalibration                 # gyro_calibrator static_c, static_b_rad_s
    fsm_from_body: np.ndarray                 # fsm_commander fsm_from_body (3, 3)
    gyro_device: str
    plant_device: str
    report: dict

    def node_parameters(self) -> dict:
        """``{node: {param: value}}`` the calibration sets."""
        return {'gyro_calibrator': {**self.static.to_ros_parameters()},
                'fsm_commander': {'fsm_from_body': [float(v) for v in
                                                    self.fsm_from_body.ravel()]}}


def _rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = (np.trace(a @ b.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def static_in_loop(gyro: GyroModelConfig, rng: np.random.Generator,
                   truth_dt_s: float = 1e-3):
    """Step 1: the turntable profile through the gyro emulator, fitted (Eq 2)."""
    profile = TurntableProfile()
    t = np.arange(int(round(profile.duration_s / truth_dt_s)) + 1) * truth_dt_s
    t_g, w_g = simulate_gyro(t, profile.omega_body_rad_s(t), gyro, rng)
    return fit_static_calibration(profile.omega_body_rad_s(t_g), w_g)


def track_beacon(plant: P.PlantParams, q_true, beacon_lab, iterations: int = 8) -> np.ndarray:
    """Mechanical angles (N, 2) that centre the beacon on the QPD (an ideal tracking loop).

    Fixed-point iterations on the plant's spot offset with the nominal small-signal gains
    (``φx ≈ −2 δx / M``, ``φy ≈ √2 δy / M`` at 45°): each removes ~99 % of the offset.
    """
    gain = np.array([-2.0, math.sqrt(2.0)]) / plant.magnification
    mech = np.zeros(np.shape(q_true)[:-1] + (2,))
    for _ in range(iterations):
        mech = mech + P.spot_offset(plant, q_true, mech, beacon_lab) / gain
    return mech


def mounting_in_loop(plant: P.PlantParams, chain: FsmChainConfig, gyro: GyroModelConfig,
                     static: StaticCalibration, rng: np.random.Generator,
                     truth_dt_s: float = 1e-3, manoeuvre: MountingManoeuvre | None = None):
    """Step 2: tracking data from the plant and the gyro emulator, fitted (Eq 24-26).

    Returns ``(MountingResult, fsm_from_body_est (3, 3), worst tracking offset (rad))``.
    """
    man = manoeuvre or MountingManoeuvre(axis_map=chain.axis_map)
    t = np.arange(int(round(man.duration_s / truth_dt_s)) + 1) * truth_dt_s
    w = man.omega_body_rad_s(t)
    t_g, w_g = simulate_gyro(t, w, gyro, rng)
    step = int(round(1.0 / (gyro.sample_rate_hz * truth_dt_s)))
    q = integrate_attitude(t, w)[::step][:t_g.size]
    beacon = P.rest_beacon_lab(plant)
    mech = track_beacon(plant, q, beacon)
    left = float(np.abs(P.spot_offset(plant, q, mech, beacon)).max())
    codes = np.round(np.stack([np.polynomial.polynomial.polyval(mech[:, i], plant.coeffs[i])
                               for i in range(2)], -1))       # the codes the tracker sent
    # the terminal's view: codes -> its nominal Eq 18 inverse and optics
    phi = mech_to_optical_exa(mech_from_dac(codes, chain.dac_coeffs, chain.theta_mech_max_rad),
                              chain)
    dt = 1.0 / gyro.sample_rate_hz
    w_fsm = -np.gradient(phi, dt, axis=0)
    # the gyro's group delay (dynamics + low-pass) would bias the fit on a fast manoeuvre: the
    # FSM stream is compared at the delayed instants (as a bench aligns the two streams)
    delay = (2 * gyro.damping / (2 * np.pi * gyro.natural_frequency_hz)
             + 1.0 / (2 * np.pi * gyro.lowpass_hz)) if gyro.dynamics else 0.0
    w_fsm = np.stack([np.interp(t_g - delay, t_g, w_fsm[:, i]) for i in range(2)], -1)
    w_cal = static.apply(w_g)
    keep = (t_g >= man.start_s - 1e-9) & (t_g < man.start_s + man.window_s - 1e-9)
    res = reconstruct_mounting(w_fsm[keep], w_cal[keep])
    return res, res.R_gyro_from_fsm.T, left


def calibrate_bench(gyro_params: dict, plant: P.PlantParams, chain: FsmChainConfig,
                    seed: int = 0,
                    manoeuvre: MountingManoeuvre | None = None) -> BenchCalibration:
    """Both calibrations on the bench's emulated devices (module doc), seeded."""
    gyro = gyro_model_config(gyro_params)
    rng = np.random.default_rng([int(seed), 20])
    fit = static_in_loop(gyro, rng)
    truth_static = StaticCalibration.from_error_model(np.asarray(gyro.gain_matrix),
                                                      np.asarray(gyro.offset_rad_s))
    c_err, b_err = calibration_error(fit.calibration, truth_static)
    man = manoeuvre or MountingManoeuvre(axis_map=chain.axis_map)
    mres, est, left = mounting_in_loop(plant, chain, gyro, fit.calibration, rng,
                                       manoeuvre=man)
    truth_m = plant.opt_from_body
    nominal = np.asarray(chain.axis_map, float)
    report = {
        'static': {'c_error_max': float(c_err), 'b_error_max_rad_s': float(b_err),
                   'truth_c': truth_static.C.ravel().tolist(),
                   'truth_b_rad_s': truth_static.b_rad_s.tolist(),
                   'fit_residual_rms_rad_s': np.asarray(fit.residual_rms_rad_s).tolist()},
        'mounting': {'error_mdeg': 1e3 * _rotation_angle_deg(est, truth_m),
                     'misalignment_mdeg': 1e3 * _rotation_angle_deg(nominal, truth_m),
                     'truth_fsm_from_body': truth_m.ravel().tolist(),
                     'fit_residual_rms_rad_s': mres.residual_rms_rad_s.tolist(),
                     'tracking_offset_max_rad': left, 'duration_s': man.duration_s},
        'seed': int(seed)}
    return BenchCalibration(static=fit.calibration, fsm_from_body=est,
                            gyro_device=gyro_fingerprint(gyro_params),
                            plant_device=plant.fingerprint(), report=report)


def validate_calibration_ros_block(data: dict, source: str) -> dict:
    """Check a calibration file's mapping (``lct_ff_calibration`` block) and return it."""
    if not isinstance(data, dict) or 'lct_ff_calibration' not in data:
        raise LctFfError(f'{source}: not a bench calibration file (no lct_ff_calibration '
                         'block): write one with lct-ff calibrate bench')
    block = data['lct_ff_calibration']
    for key in ('gyro_device', 'plant_device'):
        if not isinstance(block.get(key), str):
            raise LctFfError(f'{source}: lct_ff_calibration.{key} missing')
    return block
