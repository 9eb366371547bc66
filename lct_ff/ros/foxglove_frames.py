"""What the live bridge sends Foxglove besides the graph's own topics, built from arrays.

The channel names and the JSON schema of the pointing error; the pointing-error record of an
estimate and the truth of the same stamp (Eq 20-22, :func:`lct_ff.core.metrics.error_vectors`)
and the pairing of the two by stamp; the ``FrameTransforms`` of the terminal's frame tree and
the ``SceneUpdate`` that draws it; the server callbacks that count the clients' subscriptions;
the FSM chain read from a parameter file. Messages are built with the ``foxglove.messages``
module the caller passes in (the node imports the SDK, this module does not), so everything
here runs and is tested without a server.
"""
from __future__ import annotations

from collections import Counter
import math
from pathlib import Path
import threading

import yaml

from lct_ff.core import frames
from lct_ff.core.fsm import FsmChainConfig
from lct_ff.core.metrics import error_vectors
from lct_ff.errors import LctFfError
from lct_ff.ros import convert

FRAMES_CHANNEL = '/foxglove/frames'
SCENE_CHANNEL = '/foxglove/scene'
POINTING_CHANNEL = '/foxglove/pointing_error'
#: JSON schema of the pointing-error channel (Eq 20-22 between estimate and truth)
POINTING_SCHEMA = {
    'type': 'object', 'title': 'lct_ff.PointingError',
    'properties': {
        'timestamp': {'type': 'object', 'properties': {'sec': {'type': 'integer'},
                                                       'nsec': {'type': 'integer'}}},
        'alpha_rad': {'type': 'number', 'description': 'Eq 22 pointing error angle, rad'},
        'alpha_deg': {'type': 'number', 'description': 'the same in degrees'},
        'eps_rad': {'type': 'object', 'description': 'Eq 20-21 error vector, rad',
                    'properties': {k: {'type': 'number'} for k in 'xyz'}},
    }}
#: truth samples kept to pair with estimates of the same stamp
PAIR_DEPTH = 4000


def load_fsm_config(path: str) -> FsmChainConfig:
    """The FSM chain of a parameter file's ``fsm_commander`` block ('' = defaults)."""
    if not path:
        return FsmChainConfig()
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise LctFfError(f'fsm_params_file {path!r} cannot be read: {exc}') from None
    try:
        block = data['fsm_commander']['ros__parameters']
    except (TypeError, KeyError):
        raise LctFfError(f'fsm_params_file {path!r} has no fsm_commander: ros__parameters: '
                         'block (expected a file like config/fsm.yaml)') from None
    return FsmChainConfig.from_params(block)


class SubscriptionCounter:
    """foxglove-sdk server callbacks (they run on the server's own thread): count the
    subscriptions per channel and raise a flag; the executor changes the ROS subscriptions."""

    def __init__(self, wake):
        self.lock = threading.Lock()
        self.wanted: Counter[int] = Counter()
        self._wake = wake

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.wanted[channel.id] += 1
        self._wake()

    def on_unsubscribe(self, client, channel) -> None:
        with self.lock:
            self.wanted[channel.id] -= 1
            if self.wanted[channel.id] <= 0:
                del self.wanted[channel.id]
        self._wake()

    def wanted_ids(self) -> set[int]:
        with self.lock:
            return set(self.wanted)

    def subscriptions(self) -> int:
        with self.lock:
            return sum(self.wanted.values())


class StampPairer:
    """Match estimate and truth samples by stamp (either may arrive first); each side keeps
    at most :data:`PAIR_DEPTH` unmatched samples, the oldest dropped first."""

    def __init__(self):
        self.truth_by_stamp: dict[int, object] = {}
        self.estimate_by_stamp: dict[int, object] = {}

    def add(self, t_ns: int, q, is_estimate: bool):
        """``(q_est, q_true)`` when the other side of stamp ``t_ns`` is known, else None."""
        mine, other = ((self.estimate_by_stamp, self.truth_by_stamp) if is_estimate
                       else (self.truth_by_stamp, self.estimate_by_stamp))
        partner = other.pop(t_ns, None)
        if partner is None:
            mine[t_ns] = q
            while len(mine) > PAIR_DEPTH:
                del mine[next(iter(mine))]    # oldest first (insertion order)
            return None
        return (q, partner) if is_estimate else (partner, q)


def pointing_record(t_ns: int, q_est, q_true) -> dict:
    """The JSON record of :data:`POINTING_SCHEMA` for one estimate against its truth."""
    eps, alpha = error_vectors(q_est, q_true)          # Eq 20-22
    e = eps[0]
    return {'timestamp': {'sec': t_ns // convert.NS_PER_S, 'nsec': t_ns % convert.NS_PER_S},
            'alpha_rad': float(alpha[0]), 'alpha_deg': math.degrees(float(alpha[0])),
            'eps_rad': {'x': float(e[0]), 'y': float(e[1]), 'z': float(e[2])}}


def frame_transforms(m, t_ns: int, q_body, fsm_q, beam_q=None, q_truth=None):
    """``m.FrameTransforms`` of the whole tree at stamp ``t_ns`` (``m``: foxglove.messages);
    the beam and the truth frames only when they are known."""
    stamp = m.Timestamp(sec=t_ns // convert.NS_PER_S, nsec=t_ns % convert.NS_PER_S)

    def tf(parent, child, q):
        x, y, z, w = (float(c) for c in q)
        return m.FrameTransform(timestamp=stamp, parent_frame_id=parent,
                                child_frame_id=child, translation=m.Vector3(x=0, y=0, z=0),
                                rotation=m.Quaternion(x=x, y=y, z=z, w=w))

    tfs = [tf(frames.REFERENCE_FRAME, frames.BODY_FRAME, q_body),
           tf(frames.BODY_FRAME, frames.FSM_FRAME, fsm_q)]
    if beam_q is not None:      # no beam is drawn before the first command
        tfs.append(tf(frames.FSM_FRAME, frames.BEAM_FRAME, beam_q))
    if q_truth is not None:
        tfs.append(tf(frames.REFERENCE_FRAME, frames.TRUTH_FRAME, q_truth))
    return m.FrameTransforms(transforms=tfs)


def scene_update(m):
    """``m.SceneUpdate``: the terminal as a box in the body frame and its beam as an arrow
    along ``+z`` of the beam frame, both frame-locked."""
    s = math.sqrt(0.5)
    beam_pose = m.Pose(position=m.Vector3(x=0, y=0, z=0),
                       orientation=m.Quaternion(x=0, y=-s, z=0, w=s))   # arrow x -> +z
    terminal = m.SceneEntity(
        frame_id=frames.BODY_FRAME, id='terminal', frame_locked=True,
        cubes=[m.CubePrimitive(pose=m.Pose(position=m.Vector3(x=0, y=0, z=0),
                                            orientation=m.Quaternion(x=0, y=0, z=0, w=1)),
                               size=m.Vector3(x=0.3, y=0.2, z=0.2),
                               color=m.Color(r=0.6, g=0.6, b=0.7, a=0.8))])
    beam = m.SceneEntity(
        frame_id=frames.BEAM_FRAME, id='beam', frame_locked=True,
        arrows=[m.ArrowPrimitive(pose=beam_pose, shaft_length=2.0, shaft_diameter=0.01,
                                 head_length=0.08, head_diameter=0.04,
                                 color=m.Color(r=1.0, g=0.1, b=0.1, a=1.0))])
    return m.SceneUpdate(entities=[terminal, beam])
