"""A real ``gyro_calibrator`` process whose bias estimator raises on marked samples (test only).

``python test/faulty_gyro_calibrator.py --ros-args ...`` patches
``OnlineBiasEstimator.correct`` in this process only (importing the module patches nothing),
so that a raw rate whose x component is exactly :data:`FAULT_X` raises RuntimeError inside
``on_raw``, and then runs the node's own console entry (runner, EventsExecutor, signal
handling) unchanged: what an unexpected fault in the core does to a deployed node process,
without a test hook in production code.
"""
from pathlib import Path
import sys

# this checkout, not an installed copy (the script's own directory is sys.path[0])
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lct_ff.core.online_bias import OnlineBiasEstimator  # noqa: E402
from lct_ff.nodes import gyro_calibrator  # noqa: E402

#: with the default identity calibration the calibrated rate equals the raw one exactly
FAULT_X = 0.125

_correct = OnlineBiasEstimator.correct


def _faulty_correct(self, omega_cal_rad_s):
    if omega_cal_rad_s[0] == FAULT_X:
        raise RuntimeError(f'injected fault at omega {omega_cal_rad_s.tolist()}')
    return _correct(self, omega_cal_rad_s)


if __name__ == '__main__':
    OnlineBiasEstimator.correct = _faulty_correct
    sys.exit(gyro_calibrator.main())
