"""The ``auto`` estimator: linear extrapolation, quaternion propagation and the MEKF run side by
side on the same inputs, and the output follows whichever predicted the last ADCS attitudes
best (beyond the paper).

Why a module of its own: it composes the estimators of :mod:`lct_ff.core.propagation` and
:mod:`lct_ff.core.mekf` under one per-sample interface (``propagate`` / ``update``) and adds
only the choice (:class:`lct_ff.core.tuning.AutoSelector`), so a node runs it like any other
estimator.

The paper's rule (Section IV.C: linear extrapolation below about 0.04 deg/s² of angular
acceleration) is a statement about which prediction error is smaller on a given motion. The
ADCS updates measure exactly that, on the motion at hand: at every update each candidate's
estimate at the update's validity time (``stamp − latency_s``, made before the update
arrived) is compared with the ADCS attitude, and the choice until the next update is the
candidate with the smallest mean squared innovation over the last ``window`` updates (the
MEKF until each has ``window // 2``). The choice is in :attr:`AutoEstimator.choice`.
"""
from __future__ import annotations

from collections import deque
import math

import numpy as np

from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.propagation import LinearExtrapolator, QuaternionPropagator
from lct_ff.core.quaternion import error_quaternion, quat_to_rotvec
from lct_ff.core.tuning import AUTO_CHOICES, AutoSelector
from lct_ff.errors import LctFfError

__all__ = ['AutoEstimator']


class AutoEstimator:
    """Per-sample ``auto`` estimator (module docstring).

    Parameters
    ----------
    mekf_config : MekfConfig
        The MEKF candidate (its ``adcs_latency_s`` is also where the innovations are taken).
    history_s, gap_s : float
        The quaternion propagator's history and gap limit.
    window : int
        ADCS updates the choice averages over.
    """

    def __init__(self, mekf_config: MekfConfig | None = None, history_s: float = 2.0,
                 gap_s: float = 0.05, window: int = 10):
        mekf_config = MekfConfig() if mekf_config is None else mekf_config
        if not isinstance(mekf_config, MekfConfig):
            raise LctFfError(f'mekf_config must be a MekfConfig, got {mekf_config!r}')
        self.linear = LinearExtrapolator()
        self.quaternion = QuaternionPropagator(history_s=history_s, gap_s=gap_s)
        self.mekf = Mekf(mekf_config)
        self.latency_s = mekf_config.adcs_latency_s
        self.history_s = max(float(history_s), self.latency_s + 0.1)
        self.selector = AutoSelector(AUTO_CHOICES, window=window, prior='mekf')
        self._pending: deque = deque()         # updates the gyro has not reached yet
        self._recent: deque = deque()          # (t, {name: q}) published estimates
        self._t_last = None
        self.replayed_samples = 0

    @property
    def choice(self) -> str:
        return self.selector.choice

    @property
    def switches(self) -> int:
        return self.selector.switches

    @property
    def ready(self) -> bool:
        return self.mekf.ready

    @property
    def attitude_covariance_rad2(self):
        return self.mekf.attitude_covariance_rad2

    def bias_state(self):
        """The MEKF's :meth:`~lct_ff.core.mekf.Mekf.bias_state` (the bias it carries)."""
        return self.mekf.bias_state()

    def seed_bias(self, bias_rad_s, cov_rad2_s2, t_s: float) -> None:
        """The MEKF's :meth:`~lct_ff.core.mekf.Mekf.seed_bias`."""
        self.mekf.seed_bias(bias_rad_s, cov_rad2_s2, t_s)

    def attitudes_at(self, times_s) -> list:
        """The MEKF's :meth:`~lct_ff.core.mekf.Mekf.attitudes_at` (the first arc after a start
        is published before the choice leaves its prior, the MEKF)."""
        return self.mekf.attitudes_at(times_s)

    def propagate(self, t_s, omega_meas_rad_s) -> np.ndarray | None:
        """Take one gyro sample; the chosen candidate's estimate at ``t_s`` (None before the
        first update)."""
        t = float(t_s)
        while self._pending and self._pending[0][0] <= t:
            self._reset(*self._pending.popleft())
        est = {'mekf': self.mekf.propagate(t, omega_meas_rad_s),
               'quaternion': self.quaternion.propagate(t, omega_meas_rad_s),
               'linear': self.linear.estimate(t) if self.linear.ready else None}
        if self.quaternion.ready and not self.quaternion.arc_complete:
            est['quaternion'] = None              # joined inside an arc
        self._t_last = t
        self._recent.append((t, est))
        while self._recent and self._recent[0][0] < t - self.history_s:
            self._recent.popleft()
        q = est.get(self.choice)
        return q if q is not None else est['mekf']

    def update(self, t_stamp_s, q_adcs) -> bool:
        """Take one ADCS attitude: score the candidates on it, then pass it to each."""
        t = float(t_stamp_s)
        if not math.isfinite(t):
            raise LctFfError(f't_stamp_s must be finite, got {t_stamp_s!r}')
        q = np.asarray(q_adcs, dtype=float)
        t_valid = t - self.latency_s
        before = [e for (ts, e) in self._recent if ts < t_valid]
        if before:
            e = before[-1]
            sq = []
            for name in AUTO_CHOICES:
                qe = e.get(name)
                if qe is None:
                    sq.append(math.nan)
                else:
                    sq.append(float(np.sum(quat_to_rotvec(error_quaternion(qe, q)) ** 2)))
            self.selector.add(sq)
        ok = self.mekf.update(t, q)
        if self._t_last is None or self._t_last < t:
            self._pending.append((t, q))
        else:
            self._reset(t, q)
        return ok

    def _reset(self, t: float, q) -> None:
        self.linear.reset(t, q)
        self.quaternion.reset(t, q)
