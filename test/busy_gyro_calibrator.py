"""A real ``gyro_calibrator`` process whose bias correction spins on marked samples (test only).

``python test/busy_gyro_calibrator.py --ros-args ...`` patches ``OnlineBiasEstimator.correct``
in this process only, so that a raw rate whose x component is exactly :data:`BUSY_X` keeps the
callback busy on the CPU for :data:`BUSY_S` seconds (a runaway the real-time watchdog must
catch), and one of :data:`STUCK_X` for :data:`STUCK_S` (a callback that does not return before
the process is asked to stop), then runs the node's own console entry (runner, executor,
real-time set-up, signal handling) unchanged.
"""
from pathlib import Path
import sys
import time

# this checkout, not an installed copy (the script's own directory is sys.path[0])
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lct_ff.core.online_bias import OnlineBiasEstimator  # noqa: E402
from lct_ff.nodes import gyro_calibrator  # noqa: E402

BUSY_X, BUSY_S = 0.25, 3.0
STUCK_X, STUCK_S = 0.5, 60.0

_correct = OnlineBiasEstimator.correct


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:       # on the CPU all the time: no sleep, no I/O
        x += 1


def _busy_correct(self, omega_cal_rad_s):
    if omega_cal_rad_s[0] == BUSY_X:
        _spin(BUSY_S)
    elif omega_cal_rad_s[0] == STUCK_X:
        _spin(STUCK_S)
    return _correct(self, omega_cal_rad_s)


if __name__ == '__main__':
    OnlineBiasEstimator.correct = _busy_correct
    sys.exit(gyro_calibrator.main())
