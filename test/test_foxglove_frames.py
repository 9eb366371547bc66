"""The live bridge's Foxglove contents built from arrays (lct_ff.ros.foxglove_frames), without
a server: stamp pairing, the pointing-error record, the frame tree."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from lct_ff.core import frames
from lct_ff.ros import foxglove_frames as ff


def _q(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[axis * math.sin(angle_rad / 2), math.cos(angle_rad / 2)]


@pytest.mark.parametrize('estimate_first', [True, False])
def test_pairer_matches_by_stamp_in_either_order(estimate_first):
    p = ff.StampPairer()
    q_est, q_true = _q([1, 0, 0], 0.1), _q([0, 1, 0], 0.2)
    first, second = ((q_est, True), (q_true, False)) if estimate_first else \
        ((q_true, False), (q_est, True))
    assert p.add(5, *first) is None
    assert p.add(6, *second) is None                  # another stamp: no pair
    pair = p.add(5, *second)
    assert pair[0] is q_est and pair[1] is q_true     # (estimate, truth) whatever the order
    assert 5 not in p.truth_by_stamp and 5 not in p.estimate_by_stamp


def test_pairer_keeps_at_most_pair_depth_oldest_dropped():
    p = ff.StampPairer()
    for t in range(ff.PAIR_DEPTH + 3):
        p.add(t, _q([0, 0, 1], 0.0), False)
    assert len(p.truth_by_stamp) == ff.PAIR_DEPTH
    assert min(p.truth_by_stamp) == 3
    assert p.add(2, _q([0, 0, 1], 0.0), True) is None     # dropped: no partner any more


def test_pointing_record_angle_is_the_rotation_between_estimate_and_truth():
    # an estimate 1 mrad off the truth about x: alpha is that angle (independent of the
    # metric's implementation: the angle of a rotation about one axis)
    q_true = _q([0, 0, 1], 0.3)
    err = _q([1, 0, 0], 1e-3)
    x, y, z, w = q_true
    ex, ey, ez, ew = err
    # q_est = q_true * err (Hamilton product, scalar last)
    q_est = np.array([w * ex + x * ew + y * ez - z * ey, w * ey - x * ez + y * ew + z * ex,
                      w * ez + x * ey - y * ex + z * ew, w * ew - x * ex - y * ey - z * ez])
    rec = ff.pointing_record(1_500_000_007, q_est, q_true)
    assert rec['timestamp'] == {'sec': 1, 'nsec': 500_000_007}
    assert rec['alpha_rad'] == pytest.approx(1e-3, rel=1e-6)
    assert rec['alpha_deg'] == pytest.approx(math.degrees(1e-3), rel=1e-6)
    assert set(rec['eps_rad']) == {'x', 'y', 'z'}


def _messages():
    """A stand-in for foxglove.messages that records the constructor arguments."""
    return SimpleNamespace(**{name: (lambda **kw: SimpleNamespace(**kw)) for name in (
        'Timestamp', 'FrameTransform', 'FrameTransforms', 'Vector3', 'Quaternion', 'Pose',
        'SceneEntity', 'CubePrimitive', 'ArrowPrimitive', 'Color', 'SceneUpdate')})


def test_frame_tree_has_beam_and_truth_only_when_known():
    m = _messages()
    q = _q([0, 0, 1], 0.5)
    tree = ff.frame_transforms(m, 2_000_000_001, q, q)
    assert [(t.parent_frame_id, t.child_frame_id) for t in tree.transforms] == [
        (frames.REFERENCE_FRAME, frames.BODY_FRAME), (frames.BODY_FRAME, frames.FSM_FRAME)]
    assert tree.transforms[0].timestamp.sec == 2 and tree.transforms[0].timestamp.nsec == 1
    r = tree.transforms[0].rotation
    assert (r.x, r.y, r.z, r.w) == pytest.approx(tuple(q))       # scalar last, unchanged
    full = ff.frame_transforms(m, 0, q, q, beam_q=q, q_truth=q)
    assert [t.child_frame_id for t in full.transforms][2:] == [frames.BEAM_FRAME,
                                                               frames.TRUTH_FRAME]
    scene = ff.scene_update(m)
    assert [e.id for e in scene.entities] == ['terminal', 'beam']


def test_fsm_config_file_errors_name_the_file(tmp_path):
    bad = tmp_path / 'x.yaml'
    bad.write_text('other: {}\n')
    with pytest.raises(ff.LctFfError, match='x.yaml.*has no fsm_commander'):
        ff.load_fsm_config(str(bad))
    assert ff.load_fsm_config('') == ff.FsmChainConfig()
