"""The terminal's frame tree for display: reference → body → FSM → beam.

A 3D view (Foxglove's 3D panel, fed by ``live_bridge``) draws the terminal and its beam from
three rotations, all scalar-last quaternions ``[x, y, z, w]`` giving a child frame's
orientation in its parent (``p_parent = R(q) p_child``, the convention of ROS ``tf`` and of
Foxglove's ``FrameTransform``):

``hexapod → lct_body``
    the attitude ``q`` of the body w.r.t. the reference as published on ``/lct/attitude`` (and
    ``/truth/attitude``): ``Λ(q)`` (Eq 8) maps reference vectors into the body, so the body's
    orientation in the reference is ``Λ(q)ᵀ = R(q)`` and the quaternion is ``q`` itself.
``lct_body → fsm``
    fixed, from the Eq 10 axis map ``T`` (rows: FSM x, y, z in body/hexapod components):
    ``v_fsm = T v_body``, so ``R = Tᵀ``. FSM z is the outgoing beam at rest (−x of the body
    with the paper's map). ``T`` must be a proper rotation (det +1) to be drawn as a frame.
``fsm → fsm_beam``
    the beam the mirror sends out: the ex-aperture optical angles ``θ_exa = (θx, θy)`` that the
    commanded mechanical angles produce (exact fold-mirror model, Eq 11-14), taken as small
    rotations about the FSM x and y axes: ``R = exp([θx, θy, 0]×)``. These are the axes and
    the sense in which the chain computes the compensation ``θ_exa = pattern − T θ_hxp``
    (Eq 10), so with a perfect estimate and no pattern the beam's direction in the reference
    stays where the target wants it while the body moves (``test_frames.py`` checks this
    through the real chain). The beam is the ``+z`` axis of ``fsm_beam``.
"""
from __future__ import annotations

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, mech_to_optical_exa
from lct_ff.core.quaternion import as_quaternion
from lct_ff.errors import LctFfError


def _rotation():
    """:class:`scipy.spatial.transform.Rotation`, imported on first use: the import costs about
    0.5 s of CPU (scipy's array-API layer), more than the live_bridge node's whole start-up
    budget (``scripts/benchmark.py startup``)."""
    # lazy: scipy is slow to import; only _rotation() needs it
    from scipy.spatial.transform import Rotation
    return Rotation

#: frame names (reference, body, FSM, beam); the message frame_ids of the graph
REFERENCE_FRAME = 'hexapod'
BODY_FRAME = 'lct_body'
TRUTH_FRAME = 'lct_body_truth'
FSM_FRAME = 'fsm'
BEAM_FRAME = 'fsm_beam'


def fsm_in_body(axis_map) -> np.ndarray:
    """Orientation ``[x, y, z, w]`` of the FSM frame in the body frame (fixed, Eq 10 ``T``).

    Raises
    ------
    LctFfError
        ``axis_map`` is not a proper rotation (a reflection, det −1, cannot be a frame).
    """
    t = np.asarray(axis_map, dtype=float).reshape(3, 3)
    if not np.allclose(t @ t.T, np.eye(3), atol=1e-12) or np.linalg.det(t) < 0.5:
        raise LctFfError(f'axis_map {t.astype(int).tolist()} is not a proper rotation '
                         '(det +1): the FSM frame cannot be drawn from it')
    return _rotation().from_matrix(t.T).as_quat()


def beam_in_fsm(theta_exa_rad) -> np.ndarray:
    """Orientation ``[x, y, z, w]`` of the beam frame in the FSM frame, shape (..., 4).

    Parameters
    ----------
    theta_exa_rad : array_like, shape (..., 2)
        Ex-aperture optical angles ``[θx, θy]`` (rad) about the FSM x and y axes.
    """
    th = np.asarray(theta_exa_rad, dtype=float)
    if th.shape[-1:] != (2,) or not np.all(np.isfinite(th)):
        raise LctFfError(f'optical angles must be finite [θx, θy] pairs, got {th.tolist()}')
    rotvec = np.concatenate([th, np.zeros(th.shape[:-1] + (1,))], axis=-1)
    return _rotation().from_rotvec(rotvec.reshape(-1, 3)).as_quat().reshape(th.shape[:-1] + (4,))


def beam_from_mech(theta_mech_rad, config: FsmChainConfig) -> np.ndarray:
    """Beam frame in the FSM frame for mechanical mirror angles ``[δx, δy]`` (rad), (..., 4).

    The mirror's exact model gives the optical angles the command produces (Eq 11-14,
    :func:`lct_ff.core.fsm.mech_to_optical_exa`); :func:`beam_in_fsm` turns them into a frame.
    """
    mech = np.asarray(theta_mech_rad, dtype=float)[..., :2]
    return beam_in_fsm(mech_to_optical_exa(mech, config))


def body_in_reference(q) -> np.ndarray:
    """Orientation of the body in the reference: the attitude quaternion itself (normalised).

    ``Λ(q)`` (Eq 8) maps reference vectors into the body; the body axes in the reference are
    the columns of ``Λ(q)ᵀ = R(q)``.
    """
    return as_quaternion(q, 'attitude')


def beam_direction_reference(q_body, fsm_q, beam_q) -> np.ndarray:
    """Unit beam direction (the beam frame's +z) in reference coordinates, shape (3,)."""
    rot = _rotation()
    r = rot.from_quat(np.asarray(q_body, float)) * rot.from_quat(fsm_q) * rot.from_quat(beam_q)
    return r.apply([0.0, 0.0, 1.0])
