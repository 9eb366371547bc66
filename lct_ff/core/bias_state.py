"""The online gyro-bias estimate kept in a small JSON file across restarts of the calibrator.

:class:`BiasState` writes the estimate atomically and reads it back only when it was written
for the same mode and static calibration; the ``gyro_calibrator`` node owns one.
"""
from __future__ import annotations

import json
import os

import numpy as np


class BiasState:
    """The online bias estimate in a small JSON file, so that it survives a restart.

    Written whenever a window changes the estimate (at most once per ADCS update) to a
    temporary file that then replaces the old one (``os.replace``: a reader, or a restart after
    SIGKILL, sees the old or the new file, never half of one). Floats are written with
    ``repr`` precision, so the restored bias equals the saved one exactly. A file written for
    another mode or static calibration is not used (its bias corrects something else).
    No ``fsync``: the file survives a killed process (it is in the page cache), not a power
    cut, and the 1 Hz write must not stall the gyro path for a disk flush.
    """

    VERSION = 1

    def __init__(self, path: str, key: dict):
        self.path, self.key = path, key
        self.saves = 0

    def load(self):
        """``(bias (3,) or None, note)``: the saved bias, or why there is none (note '' when
        there is no file configured or none yet)."""
        if not self.path or not os.path.exists(self.path):
            return None, ''
        try:
            with open(self.path, encoding='utf-8') as f:
                data = json.load(f)
            bias = np.asarray(data['bias_rad_s'], dtype=float)
            if bias.shape != (3,) or not np.all(np.isfinite(bias)):
                raise ValueError(f'bias_rad_s {data["bias_rad_s"]!r} is not 3 finite numbers')
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return None, f'state_file {self.path}: not used ({exc}); starting from the default'
        if data.get('version') != self.VERSION or data.get('key') != self.key:
            return None, (f'state_file {self.path}: written for another mode or static '
                          f'calibration ({data.get("key")}); starting from the default')
        return bias, ''

    def save(self, bias_rad_s, t_ns: int) -> str:
        """Write the bias; returns '' or the error text (the node goes on without a file)."""
        if not self.path:
            return ''
        tmp = f'{self.path}.tmp'
        try:
            with open(tmp, 'w', encoding='utf-8') as f:
                json.dump({'version': self.VERSION, 'key': self.key, 'stamp_ns': int(t_ns),
                           'bias_rad_s': [float(b) for b in bias_rad_s]}, f)
            os.replace(tmp, self.path)
        except OSError as exc:
            return f'state_file {self.path}: cannot save the bias ({exc})'
        self.saves += 1
        return ''
