"""QoS profiles as rosbag2 stores them: plain dicts, enum names in lower case (version 9).

The bag layer imports no ROS module; the recorder converts ``rclpy.qos.QoSProfile`` to these
dicts with :func:`qos_dict` (duck-typed), the player converts them back.
"""
from __future__ import annotations

from typing import Any

import yaml

from lct_ff.errors import LctFfError

#: rmw enum values -> rosbag2 v9 names (identical numbering in rmw, rclpy and rosbag2)
HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
               4: 'best_available'}
DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
              4: 'best_available'}
LIVELINESS = {0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic',
              4: 'unknown', 5: 'best_available'}
_FIELDS = (('history', HISTORY), ('reliability', RELIABILITY), ('durability', DURABILITY),
           ('liveliness', LIVELINESS))
#: rmw's "infinite" duration (RMW_DURATION_INFINITE), as rosbag2 writes it
INFINITE_NS = 0x7FFF_FFFF_FFFF_FFFF


def _time(ns: int) -> dict[str, int]:
    ns = int(ns)
    if ns <= 0:
        # rmw reports "unspecified" as 0; rosbag2 writes it as infinite (the DDS default)
        ns = INFINITE_NS
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def _ns(obj: Any) -> int:
    if hasattr(obj, 'nanoseconds'):
        return int(obj.nanoseconds)
    return int(obj)


def qos_dict(profile: Any) -> dict:
    """A rosbag2 v9 QoS dict from anything with rclpy ``QoSProfile`` attributes."""
    out: dict[str, Any] = {}
    for name, table in _FIELDS:
        value = int(getattr(profile, name))
        out[name] = table.get(value, 'unknown')
    return {
        'history': out['history'],
        'depth': int(profile.depth),
        'reliability': out['reliability'],
        'durability': out['durability'],
        'deadline': _time(_ns(profile.deadline)),
        'lifespan': _time(_ns(profile.lifespan)),
        'liveliness': out['liveliness'],
        'liveliness_lease_duration': _time(_ns(profile.liveliness_lease_duration)),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def dump_qos_list(profiles: list[dict]) -> str:
    """The YAML string rosbag2 stores under the channel metadata key ``offered_qos_profiles``."""
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False).strip()


def load_qos_list(text: str | list | None) -> list[dict]:
    """Parse ``offered_qos_profiles`` (YAML string or list; v8 integers or v9 names)."""
    if not text:
        return []
    try:
        items = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        raise LctFfError(f'offered_qos_profiles is not YAML: {exc}') from None
    if not isinstance(items, list):
        raise LctFfError(f'offered_qos_profiles must be a list, got {type(items).__name__}')
    out = []
    for item in items:
        d = dict(item)
        for name, table in _FIELDS:
            v = d.get(name, 'system_default')
            d[name] = table.get(v, 'unknown') if isinstance(v, int) else str(v).lower()
        out.append(d)
    return out


def adapt_to_offers(offers: list[dict]) -> dict:
    """The subscription QoS that receives from every offered publisher (rosbag2's rule).

    Reliable only when every publisher offers reliable (a reliable reader refuses a best-effort
    writer); transient-local only when every publisher offers it (so late-joining data is
    replayed where it exists, and no volatile writer is refused). Durations stay default.

    Returns
    -------
    dict
        ``{'reliability': 'reliable'|'best_effort', 'durability': ...}``.
    """
    if not offers:
        return {'reliability': 'reliable', 'durability': 'volatile'}
    rel = ('reliable' if all(o.get('reliability') == 'reliable' for o in offers)
           else 'best_effort')
    dur = ('transient_local' if all(o.get('durability') == 'transient_local' for o in offers)
           else 'volatile')
    return {'reliability': rel, 'durability': dur}
