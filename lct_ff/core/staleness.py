"""The stale-command rule: no actuator command computed from old data is ever sent.

A feed-forward command is computed from one gyro sample (its stamp) and sent at some later host
time. If the chain falls behind (a backlog of samples queued before the graph formed, a stall,
a CPU starved for a second) the commands it computes still *look* valid, but they steer the
mirror to where the body was, not where it is: on hardware that is a mirror driven by stale
data. The rule: a command whose source sample is older than ``max_command_age_s`` at send time
is withheld (the mirror holds its last command) and counted.

``age = send_time − sample_stamp`` in seconds, both on the host clock. A non-finite age is
stale. A negative age (a stamp slightly in the future, e.g. a mapped MCU clock) is not stale:
it can only come from clock mapping error, which is bounded elsewhere
(:mod:`lct_ff.drivers.clock_sync`), not from old data.

:func:`stale_mask` is the batch form of :meth:`StaleCommandGuard.check` (tested to agree).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

NS_PER_S = 1_000_000_000
#: default largest age of the source sample of a command at send time (s)
DEFAULT_MAX_COMMAND_AGE_S = 0.02


@dataclass(frozen=True)
class StalePolicy:
    """Settings of the rule.

    Parameters
    ----------
    max_command_age_s : float
        A command whose source sample is older than this at send time (s) is withheld; > 0
        and at most 10 s (beyond that the rule would not protect anything).
    """

    max_command_age_s: float = DEFAULT_MAX_COMMAND_AGE_S

    def __post_init__(self):
        v = finite_float('max_command_age_s', self.max_command_age_s, positive=True)
        if v > 10.0:
            raise LctFfError(f'max_command_age_s must be <= 10 s, got {self.max_command_age_s!r}')
        object.__setattr__(self, 'max_command_age_s', v)


def command_age_s(sample_stamp_ns: int, send_ns: int) -> float:
    """Age (s) of a command's source sample at send time (host clock, ns in)."""
    return (int(send_ns) - int(sample_stamp_ns)) / NS_PER_S


def is_stale(age_s: float, max_age_s: float) -> bool:
    """True when a command of source age ``age_s`` must not be sent (non-finite is stale)."""
    return not (math.isfinite(age_s) and age_s <= max_age_s)


def stale_mask(sample_stamp_ns, send_ns, max_age_s: float) -> np.ndarray:
    """Batch form of :func:`is_stale` on stamps (ns, int64 arrays): True = withheld."""
    age = (np.asarray(send_ns, np.int64) - np.asarray(sample_stamp_ns, np.int64)) / NS_PER_S
    return ~(np.isfinite(age) & (age <= max_age_s))


class StaleCommandGuard:
    """Per-command gate over :func:`is_stale` with counters (the ``fsm_commander`` wraps it).

    ``check(sample_stamp_ns, send_ns)`` returns True when the command may be sent. Counters:
    ``n_sent``, ``n_withheld``, ``max_age_sent_s`` (the oldest command let through, so a report
    can show that none above the limit was sent) and ``last_withheld_age_s``.
    """

    def __init__(self, policy: StalePolicy = StalePolicy()):
        self.policy = policy
        self.n_sent = 0
        self.n_withheld = 0
        self.max_age_sent_s = -math.inf
        self.last_withheld_age_s = math.nan

    def check(self, sample_stamp_ns: int, send_ns: int) -> bool:
        age = command_age_s(sample_stamp_ns, send_ns)
        if is_stale(age, self.policy.max_command_age_s):
            self.n_withheld += 1
            self.last_withheld_age_s = age
            return False
        self.n_sent += 1
        self.max_age_sent_s = max(self.max_age_sent_s, age)
        return True

    def summary(self) -> dict:
        return {'stale_commands_withheld': self.n_withheld,
                'commands_sent': self.n_sent,
                'max_command_age_s': self.policy.max_command_age_s,
                'max_age_sent_s': (self.max_age_sent_s if self.n_sent else None)}
