"""Topic names of the lct_ff graph and the namespace they resolve in."""
from __future__ import annotations

import re

from lct_ff.errors import LctFfError


class Topics:
    """Topic names of the graph (docs/nodes.md holds the full contract).

    Relative names: each resolves against the node's namespace, so ``--ros-args -r __ns:=/bench``
    moves a node together with its topics (``/bench/gyro/rate``) and two terminals can share one
    graph in one domain. ``/diagnostics`` stays absolute, as the ROS convention expects (one
    aggregated health topic per graph; each status names its node). :func:`resolved` gives the
    absolute name of a topic in a namespace.
    """

    ADCS = 'adcs/attitude'
    TRUTH = 'truth/attitude'
    GYRO_RAW = 'gyro/rate_raw'
    GYRO_TEMPERATURE = 'gyro/temperature'
    GYRO_RATE = 'gyro/rate'
    GYRO_BIAS = 'gyro/bias'
    LCT_ATTITUDE = 'lct/attitude'
    LCT_ATTITUDE_COVARIANCE = 'lct/attitude_covariance'
    TARGET = 'lct/target_attitude'
    FSM_COMMAND = 'fsm/command'
    FSM_DAC = 'fsm/dac'
    OPTICAL_SPOT = 'optical/spot_offset'
    OPTICAL_QPD = 'optical/qpd'
    QPD_SIGNALS = 'optical/qpd_signals'
    PAT_OFFSET = 'pat/offset'
    PAT_STATE = 'pat/state'
    DIAGNOSTICS = '/diagnostics'


def normalize_namespace(namespace: str) -> str:
    """``''``, ``'/'``, ``'bench'`` or ``'/bench/'`` as a ROS namespace (``'/'``, ``'/bench'``).

    Raises :class:`LctFfError` naming the value if it is not a valid ROS namespace (tokens of
    letters, digits and underscores, not starting with a digit), or contains ``__``: rmw
    accepts that, but the remapping ``-r __ns:=...`` that hands it to a node does not parse
    (ROS names must not repeat underscores; ``__`` starts a remapping keyword).
    """
    ns = '/' + str(namespace).strip().strip('/')
    if ns != '/' and (not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', ns) or '__' in ns):
        raise LctFfError(f'namespace {namespace!r} is not a valid ROS namespace (expected '
                         f'/name[/name...], each name of letters, digits and _, not starting '
                         f'with a digit, no repeated _)')
    return ns


def resolved(topic: str, namespace: str = '/') -> str:
    """The absolute name of ``topic`` in ``namespace`` (an absolute topic stays as it is)."""
    if topic.startswith('/'):
        return topic
    ns = normalize_namespace(namespace)
    return f'{ns.rstrip("/")}/{topic}'
