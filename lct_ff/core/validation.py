"""Shared checks for the frozen settings dataclasses (used in their ``__post_init__``) and for
the time arrays the simulation functions take (:func:`as_times`)."""
from __future__ import annotations

import math

import numpy as np

from lct_ff.errors import LctFfError


def finite_float(name: str, value, *, positive: bool = False) -> float:
    """``value`` as a finite float (``> 0`` with ``positive``), else :class:`LctFfError`.

    The message names the field and the value as given.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(v):
        raise LctFfError(f'{name} must be finite, got {value!r}')
    if positive and v <= 0.0:
        raise LctFfError(f'{name} must be > 0, got {value!r}')
    return v


def coerce_positive_fields(obj, *names: str) -> None:
    """Replace each named field of a frozen dataclass by its checked positive float."""
    for name in names:
        object.__setattr__(obj, name, finite_float(name, getattr(obj, name), positive=True))


def as_times(t_s, name: str = 't_s') -> np.ndarray:
    """``t_s`` as a finite 1-D float array (a scalar becomes length 1), else LctFfError."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1:
        raise LctFfError(f'{name} must be a scalar or 1-D array of times (s), got shape {t.shape}')
    if not np.all(np.isfinite(t)):
        raise LctFfError(f'{name} must be finite, got a non-finite time')
    return t
