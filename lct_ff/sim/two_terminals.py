"""Two terminals acquiring each other offline (Fig 1): T-PAT's spiral against T-DAT's grid.

Terminal A (T-PAT) searches with the spiral, terminal B (T-DAT) with the grid, each over its
own field of uncertainty (the paper's 3.2 s and 30.2 s at ±0.1 deg, scaled by the covered area
as everywhere in the project: the same scan speed and pitch, :func:`lct_ff.core.patterns.
make_pattern`). Each terminal is the whole offline loop of :mod:`lct_ff.sim.pat` (its own
as-built plant behind its own mirror, its QPD, :class:`~lct_ff.core.pat.PatMachine`, the
knowledge-step filter and :class:`~lct_ff.core.fsm.FsmFeedForward` with the feed-forward on or
off), with its own seeded body drift (:func:`lct_ff.sim.acquisition.trial_draws`) and its own
ADCS + gyro knowledge error (:func:`lct_ff.sim.pat.knowledge_estimate`). A's plant is the
plant file's draw, B's the same file drawn with the next seed (two units of one design).

Geometry (kept simple)
----------------------
- Each terminal lives in its own inertial (lab) frame in which the partner's direction is
  fixed: the partner lies at an offset ``β`` drawn uniform in the FOU disk from the
  terminal's as-built boresight at rest (:func:`lct_ff.sim.pat.beacon_at_offset`; the FOU is
  the terminal's own attitude and ephemeris uncertainty). Relative orbital motion, point
  ahead and the light time (3 ms at 1000 km) are left out: a link partner is a fixed star.
- A terminal's transmit beam and its QPD's field of view are co-aligned through its FSM: both
  leave along the line of sight the mirror and the as-built optics give. ``ρ_X`` is the angle
  between X's line of sight and the direction to its partner (the pointing residual of the
  one-terminal loop).
- The transmit beam is Gaussian: the intensity at angle ``ρ`` off its axis, relative to the
  axis, is ``G(ρ) = exp(−2 ρ² / θ²)`` with ``θ = divergence_deg`` the 1/e² half-angle
  (:func:`beam_gain`). The QPD's sum for a partner on axis is the one-terminal envelope
  ``S(ρ)`` (Gaussian fall-off, zero outside the FOV: :func:`lct_ff.sim.optical_head.qpd_sum`).
- X receives ``P_X = G(ρ_Y) · S_X(ρ_X)`` (:func:`received_power`): nothing when Y's beam
  points away, however well X looks at Y, and nothing when Y is outside X's field, however
  well Y points. The QPD splits ``P_X`` over its quadrants with its own noise
  (:mod:`lct_ff.sim.qpd`). Acquisition needs the two searches to meet; once one terminal
  tracks, its beam stays on the other, and the other's detection needs only its own search.

Experiment (:func:`two_terminal_trials`)
----------------------------------------
Both start searching at ``t = 0`` from their FOU centres; a trial runs ``run_s`` (default
one grid period plus one spiral period plus the track confirmation: the grid's last line may
reach A at the end of its period, and A's spiral then needs up to one period of its own to
find B's beam) or until both are in ``track`` (then ``after_s`` more). Per trial:
``time_both_track_s`` (the first reading at which both are in ``track``; inf when never),
each terminal's first ``acquired`` and first ``track``. The feed-forward columns run on the
same draws and the same QPD noise (a paired comparison).

Batch and per-sample
--------------------
While both machines search, every command is known ahead (the search offset of a reading is a
function of time, :meth:`lct_ff.core.pat.PatMachine.search_offsets`; the knowledge-step filter
only decays): the commands (:func:`lct_ff.core.fsm.feed_forward_batch`), the mirror
(:func:`lct_ff.sim.optical_head.mirror_response_batch`), the optics and the quadrant signals
are computed for a chunk at once, and only the state machines step reading by reading; the
first reading at which either leaves ``search`` ends the chunk, and its command is computed
by the per-sample commander, which brings the commander's and the filter's state up to date
through their own methods; the per-sample mirror is replayed over its settling time (the
batch mirror's own approximation, 1e-14). From then on both terminals run sample by sample
(as :func:`lct_ff.sim.pat.run_loop`) until both search again. ``batch=False`` runs every
sample per-sample: the test holds the two equal.

Why this file is longer than 250 lines: the two-terminal loop has a per-sample and a batch
form that must stay in step (one module keeps them side by side), and the trial scoring and
its summary belong with it.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import functools
import math

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward, Limit, feed_forward_batch
from lct_ff.core.pat import KnowledgeJumpFilter, PatMachine, PatSettings, PatState, QpdSample
from lct_ff.core.qpd import normalised_differences, offset_from_differences
from lct_ff.core.quaternion import IDENTITY
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import DRIFT_MODELS, trial_draws
from lct_ff.sim.optical_head import MirrorDynamics, mirror_response_batch, qpd_sum
from lct_ff.sim.pat import (
    PatSimConfig,
    PlantHead,
    aggregate,
    beacon_at_offset,
    default_pat_settings,
    knowledge_estimate,
    optical_angles_fast,
    quantiles,
    score_trial,
    spot_from_phi,
)
from lct_ff.sim.plant import (
    PlantParams,
    beacon_optical,
    load_plant,
    mech_from_codes,
    residual_rad,
    spot_offset,
)
from lct_ff.sim.qpd import quadrant_signals
from lct_ff.sim.truth import integrate_attitude

__all__ = ['TwoTerminalConfig', 'beam_gain', 'format_two_terminals', 'received_power',
           'run_pair', 'two_terminal_trial', 'two_terminal_trials']

NAMES = ('A', 'B')
_ENGAGED = (int(PatState.ACQUIRED), int(PatState.TRACK))


@dataclass(frozen=True)
class TwoTerminalConfig:
    """The two-terminal experiment (frozen, validated; module doc).

    Parameters
    ----------
    fou_deg : float
        Each terminal's field-of-uncertainty half-angle (deg), in (0, 1].
    divergence_deg : float
        Each transmit beam's 1/e² intensity half-angle (deg), in (0, 1]. The default, 0.05°
        (twice the QPD's 25 mdeg field), is in the "tens of milli-degrees" of Section II.A.
    patterns : (str, str)
        The search patterns of A (T-PAT) and B (T-DAT).
    run_s : float or None
        Trial length (s); None: the grid period + the spiral period + ``track_confirm_s``.
    after_s : float
        Run on this long after both are in ``track`` (0: stop there).
    drift_model : str
        The Monte-Carlo's body drift ('sinusoid' or 'constant').
    sim : PatSimConfig
        Each terminal's loop constants (the loop delay of ``lct-ff pat``: 25 ms).
    """

    fou_deg: float = 0.2
    divergence_deg: float = 0.05
    patterns: tuple = ('spiral', 'grid')
    run_s: float | None = None
    after_s: float = 0.0
    drift_model: str = 'sinusoid'
    sim: PatSimConfig = field(default_factory=lambda: PatSimConfig(command_delay=4))

    def __post_init__(self):
        fou = finite_float('fou_deg', self.fou_deg, positive=True)
        if fou > 1.0:
            raise LctFfError(f'fou_deg must be within (0, 1] deg, got {self.fou_deg!r}')
        object.__setattr__(self, 'fou_deg', fou)
        div = finite_float('divergence_deg', self.divergence_deg, positive=True)
        if div > 1.0:
            raise LctFfError(f'divergence_deg must be within (0, 1] deg, got '
                             f'{self.divergence_deg!r}')
        object.__setattr__(self, 'divergence_deg', div)
        pats = tuple(self.patterns)
        if len(pats) != 2 or any(p not in ('spiral', 'grid') for p in pats):
            raise LctFfError(f"patterns must be two of 'spiral', 'grid', got {self.patterns!r}")
        object.__setattr__(self, 'patterns', pats)
        if self.run_s is not None:
            r = finite_float('run_s', self.run_s, positive=True)
            if r > 3600.0:
                raise LctFfError(f'run_s must be within (0, 3600] s, got {self.run_s!r}')
            object.__setattr__(self, 'run_s', r)
        a = finite_float('after_s', self.after_s)
        if not 0.0 <= a <= 600.0:
            raise LctFfError(f'after_s must be within [0, 600] s, got {self.after_s!r}')
        object.__setattr__(self, 'after_s', a)
        if self.drift_model not in DRIFT_MODELS:
            raise LctFfError(f'drift_model must be one of {DRIFT_MODELS}, got '
                             f'{self.drift_model!r}')
        if not isinstance(self.sim, PatSimConfig):
            raise LctFfError('sim must be a PatSimConfig')

    @property
    def divergence_rad(self) -> float:
        return math.radians(self.divergence_deg)

    def settings(self, which: int) -> PatSettings:
        """Terminal ``which``'s (0: A, 1: B) PAT settings: the Monte-Carlo's pitch for the
        QPD, the pattern's period scaled by the FOU area, a PI designed for the loop."""
        return _settings(self.sim, self.fou_deg, self.patterns[which])

    def period_s(self, which: int) -> float:
        return self.settings(which).full_pattern.period_s

    @property
    def duration_s(self) -> float:
        if self.run_s is not None:
            return self.run_s
        per = sorted(self.period_s(i) for i in (0, 1))
        return per[1] + per[0] + self.settings(0).track_confirm_s

    def to_dict(self) -> dict:
        return {'fou_deg': self.fou_deg, 'divergence_deg': self.divergence_deg,
                'patterns': dict(zip(NAMES, self.patterns)),
                'periods_s': {n: round(self.period_s(i), 4) for i, n in enumerate(NAMES)},
                'run_s': round(self.duration_s, 4), 'after_s': self.after_s,
                'drift_model': self.drift_model, 'rate_hz': self.sim.rate_hz,
                'loop_delay_s': self.sim.loop_delay_s, 'knowledge': self.sim.knowledge,
                'qpd_fov_half_deg': self.sim.fov_half_angle_deg}


@functools.lru_cache(maxsize=16)
def _settings(sim: PatSimConfig, fou_deg: float, pattern: str) -> PatSettings:
    return default_pat_settings(sim, fou_deg, pattern)


@functools.lru_cache(maxsize=4)
def terminal_plants(path: str | None = None) -> tuple[PlantParams, PlantParams]:
    """A's and B's as-built plants: the plant file drawn with its seed and with the next."""
    spec = load_plant(path)
    other = replace(spec, exact={**spec.exact, 'seed': int(spec.exact['seed']) + 1})
    return spec.draw(), other.draw()


# --------------------------------------------------------------------------------------------
# the link geometry
# --------------------------------------------------------------------------------------------
def beam_gain(rho_rad, divergence_rad: float):
    """Relative intensity of a Gaussian beam ``ρ`` rad off its axis: ``exp(−2ρ²/θ²)``, ``θ``
    the 1/e² half-angle (a non-finite ``ρ``, no beam yet, gives 0)."""
    rho = np.asarray(rho_rad, float)
    g = np.exp(-2.0 * (np.where(np.isfinite(rho), rho, 0.0) / divergence_rad) ** 2)
    return np.where(np.isfinite(rho), g, 0.0)


def received_power(rho_rx_rad, rho_tx_rad, head, divergence_rad: float):
    """The sum X's QPD gets (noise-free, normalised): ``G(ρ_Y) · S_X(ρ_X)`` with ``ρ_X`` X's
    pointing residual (its field, ``head`` its :class:`~lct_ff.sim.optical_head.
    OpticalHeadConfig`) and ``ρ_Y`` the partner's (its beam)."""
    rx = np.asarray(rho_rx_rad, float)
    s = qpd_sum(np.where(np.isfinite(rx), rx, np.inf), head)
    return s * beam_gain(rho_tx_rad, divergence_rad)


# --------------------------------------------------------------------------------------------
# one terminal: the run_loop pieces, per sample and in batch
# --------------------------------------------------------------------------------------------
class _Terminal:
    """One terminal's loop state and its per-reading records."""

    def __init__(self, sim: PatSimConfig, settings: PatSettings, plant: PlantParams, t,
                 q_true, q_est, partner_lab, noise, compensate: bool, fsm: FsmChainConfig):
        n = t.size
        self.sim, self.s, self.plant, self.t = sim, settings, plant, t
        self.q_true, self.q_est, self.z = q_true, q_est, noise
        self.partner_lab = np.asarray(partner_lab, float)
        self.v_opt = beacon_optical(plant, q_true, self.partner_lab)
        self.head = PlantHead(plant, sim.head(plant))
        self.fsm, self.compensate = fsm, compensate
        self.ff = FsmFeedForward(fsm, None, compensate=compensate)
        self.machine = PatMachine(settings, t0_s=float(t[0]))
        self.jf = KnowledgeJumpFilter(sim.jump_filter) if sim.jump_filter is not None else None
        self.sigma = sim.spot_sigma_rad
        self.d = sim.command_delay
        self.offsets = np.zeros((n, 2))
        self.states = np.full(n, -1, int)
        self.sum = np.zeros(n)
        self.power = np.zeros(n)
        self.rho = np.full(n, np.nan)
        self.spot = np.full((n, 2), np.nan)
        self.valid = np.zeros(n, bool)
        self.cmd_t = np.full(n, np.nan)          # when each command reaches the mirror
        self.cmd_mech = np.zeros((n, 2))         # the plant's angle for its codes
        self.ff_mech = np.zeros((n, 2))          # the commander's mechanical command
        self.n_batch_saturated = 0

    # ------------------------------------------------------------------ per sample
    def look(self, k: int):
        """Spot offset and residual at reading ``k`` (NaN before any command)."""
        h = self.head
        if not h.n_commands:
            return
        mech = h.mirror.position(float(self.t[k]))
        phi = optical_angles_fast(self.plant, float(mech[0]), float(mech[1]))
        off, rho = spot_from_phi(phi, self.v_opt[k])
        self.spot[k] = off
        self.rho[k] = rho
        self.valid[k] = True

    def read(self, k: int, power: float) -> None:
        """The QPD reading ``k`` with ``power`` received; the machine steps."""
        tk = float(self.t[k])
        valid = bool(self.valid[k])
        p = power if valid else 0.0
        self.power[k] = p
        quads = quadrant_signals(self.spot[k][None] if valid else np.zeros((1, 2)),
                                 np.array([p]), self.sigma, self.sim.qpd_noise, self.z[k])
        diff, ssum = normalised_differences(quads)
        s = float(ssum[0])
        self.sum[k] = s
        e = offset_from_differences(diff[0], self.sigma)
        po = self.machine.step(tk, QpdSample(tk, s, tuple(e), valid=valid or k == 0))
        self.offsets[k] = po.offset_rad
        self.states[k] = int(po.state)

    def command(self, k: int) -> None:
        """The command of reading ``k`` (the PAT offset of reading ``k − d``), per sample."""
        tk, d = float(self.t[k]), self.d
        j = max(k - d, 0)
        st_cmd = int(self.states[k - d]) if k >= d else -1
        efilt = None
        if self.jf is not None:
            engaged = st_cmd in _ENGAGED

            def efilt(e, tk=tk, engaged=engaged):
                return self.jf.filter(tk, e, engaged)
        cmd = self.ff.step(tk, self.q_est[k], IDENTITY, offset_rad=self.offsets[j],
                           error_filter=efilt)
        self.ff_mech[k] = cmd.theta_mech_rad
        self.head.apply_dac(tk + self.sim.dac_latency_s, cmd.dac)
        self.cmd_t[k] = tk + self.sim.dac_latency_s
        self.cmd_mech[k] = mech_from_codes(self.plant, np.asarray(cmd.dac, float))

    # ------------------------------------------------------------------ batch
    def may_batch(self, k: int) -> bool:
        """Searching, and no command of the next ``d`` readings comes from a tracking state."""
        if self.machine.state != PatState.SEARCH:
            return False
        return not np.isin(self.states[max(0, k - self.d):k], _ENGAGED).any()

    def predict(self, k: int, m: int):
        """Readings ``k .. k+m-1`` while searching: commands, mirror, residual and spot.

        Returns False when the commander's slew limit would act (then the chunk is not
        used: the per-sample commander handles it)."""
        t, d = self.t, self.d
        sl = slice(k, k + m)
        ahead = self.machine.search_offsets(t[sl])              # offsets of readings k..
        # reading j is commanded with the offset of reading max(j − d, 0): recorded before k,
        # predicted from k on
        idx = np.maximum(np.arange(k, k + m) - d, 0)
        off_cmd = np.where((idx >= k)[:, None], ahead[np.clip(idx - k, 0, m - 1)],
                           self.offsets[np.minimum(idx, max(k - 1, 0))])
        if self.compensate and self.jf is not None and self.jf.t_prev is not None:
            # not engaged: the filter's bias only decays; (offset + bias) − err is the
            # commander's offset − (err − bias)
            decay = np.exp(-np.maximum(t[sl] - self.jf.t_prev, 0.0) / self.jf.s.leak_s)
            off_cmd = off_cmd + self.jf.bias[None, :] * decay[:, None]
        fb = feed_forward_batch(self.fsm, t[sl], self.q_est[sl], IDENTITY, off_cmd,
                                self.compensate)
        if np.any(fb.limits & int(Limit.SLEW)):
            return False
        if k > 0:
            step_max = self.fsm.slew_rate_max_rad_s * float(t[k] - t[k - 1])
            if np.any(np.abs(fb.theta_mech_rad[0] - self.ff_mech[k - 1]) > step_max):
                return False
        self._fb = fb
        self.cmd_t[sl] = t[sl] + self.sim.dac_latency_s
        self.cmd_mech[sl] = mech_from_codes(self.plant, fb.dac)
        self.ff_mech[sl] = fb.theta_mech_rad
        # the mirror from every command before each reading (older steps settled)
        w = self._settle_n()
        c0 = max(0, k - w)
        theta0 = self.cmd_mech[c0 - 1] if c0 > 0 else np.zeros(2)
        t_ev = t[sl]
        mech = mirror_response_batch(self.head.head, self.cmd_t[c0:k + m],
                                     self.cmd_mech[c0:k + m], t_ev, theta0)
        valid = np.searchsorted(self.cmd_t[c0:k + m], t_ev, side='right') > 0
        if c0 > 0:
            valid[:] = True
        self.valid[sl] = valid
        self.spot[sl] = np.where(valid[:, None],
                                 spot_offset(self.plant, self.q_true[sl], mech,
                                             self.partner_lab), np.nan)
        self.rho[sl] = np.where(valid, residual_rad(self.plant, self.q_true[sl], mech,
                                                    self.partner_lab), np.nan)
        return True

    def _settle_n(self) -> int:
        return int(math.ceil(self.head.head.settle_s * self.sim.rate_hz)) + 2

    def read_batch(self, k: int, power) -> tuple[np.ndarray, np.ndarray]:
        """Sums and offset estimates of readings ``k ..`` from their received ``power``."""
        m = power.size
        sl = slice(k, k + m)
        valid = self.valid[sl]
        p = np.where(valid, power, 0.0)
        self.power[sl] = p
        off = np.where(valid[:, None], self.spot[sl], 0.0)
        quads = quadrant_signals(off, p, self.sigma, self.sim.qpd_noise, self.z[sl])
        diff, ssum = normalised_differences(quads)
        self.sum[sl] = ssum
        return ssum, offset_from_differences(diff, self.sigma)

    def step_machine(self, k: int, s: float, e) -> bool:
        """The machine's reading ``k`` from the batch; True while it still searches."""
        tk = float(self.t[k])
        po = self.machine.step(tk, QpdSample(tk, float(s), tuple(e),
                                             valid=bool(self.valid[k]) or k == 0))
        self.offsets[k] = po.offset_rad
        self.states[k] = int(po.state)
        return po.state == PatState.SEARCH

    def commit(self, k0: int, k_last: int) -> None:
        """The batch commands of readings ``k0 .. k_last−1`` reach the per-sample mirror
        (replayed over its settling time), the batch's saturations are counted; reading
        ``k_last``'s command is the per-sample commander's (its own state, and the
        filter's, brought up to date)."""
        if k_last > k0:
            w = self._settle_n()
            h = self.head
            c0 = max(k0, k_last - w)
            if c0 > k0 or not h.n_commands:
                c0 = max(0, k_last - w)
                theta0 = self.cmd_mech[c0 - 1] if c0 > 0 else np.zeros(2)
                h.mirror = MirrorDynamics(h.head, theta0)
            for j in range(c0, k_last):
                h.mirror.command(float(self.cmd_t[j]), self.cmd_mech[j])
            h.n_commands += k_last - k0
            self.n_batch_saturated += int(np.sum(self._fb.saturated[:k_last - k0]))
        self.command(k_last)


# --------------------------------------------------------------------------------------------
# the pair
# --------------------------------------------------------------------------------------------
def run_pair(cfg: TwoTerminalConfig, t_s, q_true, q_est, partner_lab, noise, *,
             compensate: bool = True, batch: bool = True, plants=None,
             fsm: FsmChainConfig | None = None, settings=None) -> dict:
    """Both terminals' loops over ``t_s`` (module doc).

    ``q_true``, ``q_est`` (2, N, 4), ``partner_lab`` (2, 3) each terminal's direction to the
    other in its own lab frame, ``noise`` (2, N, 4) standard normals of the quadrant noise.
    Returns per-terminal series (``sum``, ``power``, ``state``, ``rho_rad``, ...), the
    machines, ``time_both_track_s`` and ``n`` (readings run). ``settings``: the two
    terminals' :class:`~lct_ff.core.pat.PatSettings` in place of ``cfg``'s."""
    t = np.asarray(t_s, float)
    n = t.size
    plants = plants if plants is not None else terminal_plants()
    fsm = fsm or FsmChainConfig()
    sim = cfg.sim
    settings = settings or (cfg.settings(0), cfg.settings(1))
    terms = [_Terminal(sim, settings[i], plants[i], t, q_true[i], q_est[i],
                       partner_lab[i], noise[i], compensate, fsm) for i in (0, 1)]
    a, b = terms
    div = cfg.divergence_rad
    heads = [x.head.head for x in terms]
    k_both = None
    k_stop = n
    k = 0
    chunk0 = int(round(sim.rate_hz))
    while k < k_stop:
        m = chunk0
        used = False
        while batch and k < k_stop and a.may_batch(k) and b.may_batch(k):
            mm = min(m, k_stop - k)
            if not (a.predict(k, mm) and b.predict(k, mm)):
                break
            used = True
            pa = received_power(a.rho[k:k + mm], b.rho[k:k + mm], heads[0], div)
            pb = received_power(b.rho[k:k + mm], a.rho[k:k + mm], heads[1], div)
            (sa, ea), (sb, eb) = a.read_batch(k, pa), b.read_batch(k, pb)
            k0, left = k, None
            for j in range(mm):
                go_a = a.step_machine(k + j, sa[j], ea[j])
                go_b = b.step_machine(k + j, sb[j], eb[j])
                if not (go_a and go_b):
                    left = k + j
                    break
            if left is not None:
                for x in terms:
                    x.commit(k0, left)
                k = left + 1
                break
            for x in terms:
                x.commit(k0, k0 + mm - 1)
            k = k0 + mm
            m = min(2 * m, 16 * chunk0)
        if used or k >= k_stop:
            continue
        for x in terms:
            x.look(k)
        a.read(k, float(received_power(a.rho[k], b.rho[k], heads[0], div)))
        b.read(k, float(received_power(b.rho[k], a.rho[k], heads[1], div)))
        for x in terms:
            x.command(k)
        if k_both is None and a.states[k] == int(PatState.TRACK) \
                and b.states[k] == int(PatState.TRACK):
            k_both = k
            k_stop = min(n, k + 1 + int(round(cfg.after_s * sim.rate_hz)))
        k += 1
    out = {'t_s': t[:k_stop], 'n': k_stop,
           'time_both_track_s': float(t[k_both] - t[0]) if k_both is not None else math.inf}
    for name, x in zip(NAMES, terms):
        out[name] = {'sum': x.sum[:k_stop], 'power': x.power[:k_stop],
                     'state': x.states[:k_stop], 'rho_rad': x.rho[:k_stop],
                     'spot_rad': x.spot[:k_stop], 'valid': x.valid[:k_stop],
                     'pat_offset_rad': x.offsets[:k_stop], 'machine': x.machine,
                     'ff_saturated': x.ff.n_saturated + x.n_batch_saturated}
    return out


def _trial_inputs(cfg: TwoTerminalConfig, seed: int, trial: int, t, plants):
    """Each terminal's draws from its own seed sequence ``[seed, trial, stream, terminal]``:
    the partner's offset in the FOU and the body drift (0), the knowledge error (1), the
    quadrant noise (2). A trial's draws do not depend on the number of trials."""
    sim = cfg.sim
    q_true, q_est, lab, noise = [], [], [], []
    for i in (0, 1):
        acq = replace(sim.acquisition_config(cfg.fou_deg, 1, seed, cfg.patterns[i]),
                      drift_model=cfg.drift_model)
        beta, drift = trial_draws(acq, np.random.default_rng([seed, trial, 0, i]))
        w, wd = drift.omega(t, 0)
        q = integrate_attitude(t, w, IDENTITY, wd)
        q_true.append(q)
        q_est.append(knowledge_estimate(sim, t, q, np.random.default_rng([seed, trial, 1, i])))
        lab.append(beacon_at_offset(plants[i], beta[0]))
        noise.append(np.random.default_rng([seed, trial, 2, i]).standard_normal((t.size, 4)))
    return np.array(q_true), np.array(q_est), np.array(lab), np.array(noise)


def two_terminal_trial(cfg: TwoTerminalConfig, seed: int, trial: int, *,
                       compensate=(True, False), batch: bool = True) -> dict:
    """Trial ``trial`` with the feed-forward on and/or off: ``{True: run, False: run}`` of
    :func:`run_pair`, each with ``row`` (:func:`_score`)."""
    rate = cfg.sim.rate_hz
    t = np.arange(int(round(cfg.duration_s * rate)) + 1) / rate
    plants = terminal_plants()
    inputs = _trial_inputs(cfg, seed, trial, t, plants)
    out = {}
    for ff in ((compensate,) if isinstance(compensate, bool) else compensate):
        r = run_pair(cfg, t, *inputs, compensate=ff, batch=batch, plants=plants)
        r['row'] = _score(cfg, r)
        out[ff] = r
    return out


def _first(t, state, which: PatState) -> float:
    i = np.flatnonzero(state == int(which))
    return float(t[i[0]] - t[0]) if i.size else math.inf


def _score(cfg: TwoTerminalConfig, r: dict) -> dict:
    t = r['t_s']
    row = {'time_both_track_s': r['time_both_track_s']}
    thr = cfg.sim.in_fov_threshold
    for name in NAMES:
        x = r[name]
        row[name] = score_trial(t - t[0], x['state'], x['rho_rad'], x['valid']
                                & (x['sum'] >= thr), cfg.duration_s) | {
            'track_time_s': _first(t, x['state'], PatState.TRACK)}
    return row


def _r(v, nd=4):
    return round(float(v), nd) if v is not None and math.isfinite(v) else None


def _column(cfg: TwoTerminalConfig, rows: list) -> dict:
    run = cfg.duration_s
    tt = np.array([r['time_both_track_s'] for r in rows], float)
    n = len(rows)
    ok = np.isfinite(tt)
    frac = float(ok.mean())
    med_all = float(np.median(tt))
    out = {'n_trials': n,
           'both_track_fraction': round(frac, 4),
           'both_track_fraction_se': round(math.sqrt(max(frac * (1 - frac), 1e-12) / n), 4),
           'time_both_track_s': quantiles(tt[ok]),
           # a trial that never got there counts as never (inf): None when more than half
           'median_time_all_trials_s': _r(med_all),
           'restricted_mean_time_s': round(float(np.mean(np.minimum(tt, run))), 4),
           'times_both_track_s': [_r(v) for v in tt]}
    for name in NAMES:
        sub = [r[name] for r in rows]
        agg = aggregate(sub, run)
        out[name] = {k: agg[k] for k in ('acquired_fraction', 'acquisition_time_s',
                                          'tracking_residual_rms_urad', 'time_in_fov_fraction',
                                          'link_losses', 'track_minutes')}
        tr = np.array([s['track_time_s'] for s in sub], float)
        out[name]['track_time_s'] = quantiles(tr)
        out[name]['tracked_fraction'] = round(float(np.mean(np.isfinite(tr))), 4)
    return out


def two_terminal_trials(cfg: TwoTerminalConfig, n_trials: int, seed: int = 0,
                        progress=None) -> dict:
    """``n_trials`` trials with and without the feed-forward; the JSON ``two_terminals``.

    Per column (``ff``, ``no_ff``): ``both_track_fraction`` (within ``run_s``, with its
    binomial standard error), ``time_both_track_s`` (median, p90 over the trials that got
    there), ``median_time_all_trials_s`` (a failure counts as never), the restricted mean
    ``E[min(T, run_s)]`` and, per terminal, the one-terminal figures
    (:func:`lct_ff.sim.pat.aggregate`: first acquisition, tracking residual, losses) and its
    first ``track``. ``ratios``: FF over no FF."""
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or not 1 <= n_trials <= 10_000:
        raise LctFfError(f'n_trials must be an integer within 1..10000, got {n_trials!r}')
    rows = {True: [], False: []}
    for i in range(n_trials):
        res = two_terminal_trial(cfg, seed, i)
        for ff in (True, False):
            rows[ff].append(res[ff]['row'])
        if progress is not None:
            progress(i)
    out = {'config': cfg.to_dict() | {'n_trials': n_trials, 'seed': seed},
           'ff': _column(cfg, rows[True]), 'no_ff': _column(cfg, rows[False])}
    f, nf = out['ff'], out['no_ff']
    a, b = f['median_time_all_trials_s'], nf['median_time_all_trials_s']
    out['ratios'] = {
        'both_track_fraction_ff': f['both_track_fraction'],
        'both_track_fraction_no_ff': nf['both_track_fraction'],
        'median_time_ratio_ff_over_no_ff': round(a / b, 4) if a and b else None,
        'restricted_mean_ratio_ff_over_no_ff': round(f['restricted_mean_time_s']
                                                      / nf['restricted_mean_time_s'], 4)}
    # the columns share their draws: the trials counted by which column got both to track
    # (the discordant pairs carry the feed-forward's effect, McNemar's test)
    ok_f = np.isfinite(np.array([r['time_both_track_s'] for r in rows[True]], float))
    ok_n = np.isfinite(np.array([r['time_both_track_s'] for r in rows[False]], float))
    n_f, n_n = int(np.sum(ok_f & ~ok_n)), int(np.sum(ok_n & ~ok_f))
    out['ratios']['paired'] = {'both': int(np.sum(ok_f & ok_n)), 'ff_only': n_f,
                               'no_ff_only': n_n, 'neither': int(np.sum(~ok_f & ~ok_n)),
                               'mcnemar_exact_p': _mcnemar_p(n_f, n_n)}
    return out


def _mcnemar_p(b: int, c: int) -> float | None:
    """Two-sided exact McNemar p-value of ``b`` against ``c`` discordant pairs (binomial,
    p = 1/2); None without discordant pairs."""
    n = b + c
    if not n:
        return None
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return round(min(1.0, 2.0 * tail), 4)


def _f(v, nd=3) -> str:
    return '—' if v is None else (f'{v:.{nd}f}' if isinstance(v, (int, float)) else str(v))


def format_two_terminals(p: dict) -> str:
    """Lines for the printed summary of :func:`two_terminal_trials`."""
    c = p['config']
    lines = [f'Two terminals offline ({c["n_trials"]} trials, seed {c["seed"]}): A (T-PAT) '
             f'{c["patterns"]["A"]} {c["periods_s"]["A"]:g} s, B (T-DAT) {c["patterns"]["B"]} '
             f'{c["periods_s"]["B"]:g} s over ±{c["fou_deg"]:g}° FOU each, beam divergence '
             f'{c["divergence_deg"]:g}° (1/e² half-angle), run {c["run_s"]:g} s',
             f'  {"":<38}{"FF":>12}{"no FF":>12}']
    rows = [('both in track within the run', lambda x: x['both_track_fraction'], 3),
            ('time to both track, median (s)', lambda x: x['time_both_track_s']['median'], 2),
            ('time to both track, p90 (s)', lambda x: x['time_both_track_s']['p90'], 2),
            ('median over all trials (s)', lambda x: x['median_time_all_trials_s'], 2),
            ('restricted mean E[min(T, run)] (s)', lambda x: x['restricted_mean_time_s'], 2)]
    for name in NAMES:
        rows += [(f'{name}: first acquired, median (s)',
                  lambda x, n=name: x[n]['acquisition_time_s']['median'], 2),
                 (f'{name}: ever tracked', lambda x, n=name: x[n]['tracked_fraction'], 3),
                 (f'{name}: link losses', lambda x, n=name: x[n]['link_losses'], 0)]
    for label, get, nd in rows:
        lines.append(f'  {label:<38}{_f(get(p["ff"]), nd):>12}{_f(get(p["no_ff"]), nd):>12}')
    r = p['ratios']
    lines.append(f'  feed-forward: both-track fraction {r["both_track_fraction_ff"]:.3f} vs '
                 f'{r["both_track_fraction_no_ff"]:.3f}; median time ratio FF/no FF '
                 f'{_f(r["median_time_ratio_ff_over_no_ff"])}, restricted mean ratio '
                 f'{_f(r["restricted_mean_ratio_ff_over_no_ff"])}')
    pr = r['paired']
    lines.append(f'  paired trials: both {pr["both"]}, FF only {pr["ff_only"]}, no FF only '
                 f'{pr["no_ff_only"]}, neither {pr["neither"]} (exact McNemar p '
                 f'{_f(pr["mcnemar_exact_p"], 4)})')
    return '\n'.join(lines)
