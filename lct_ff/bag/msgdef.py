"""ROS 2 message definitions as rosbag2 stores them in MCAP schemas (encoding ``ros2msg``).

rosbag2 (``LocalMessageDefinitionSource::get_full_text``) stores the root ``.msg`` text
followed, depth first, by every dependency not seen before, each preceded by ``"\\n"``, a line
of 80 ``=`` and a line ``MSG: pkg/Type``; dependencies of one definition are visited in sorted
order (a ``std::set``). Reproducing that byte for byte lets Foxglove, ``rosbags`` and
``ros2 bag`` decode our bags exactly as they decode rosbag2's.

The ``.msg`` files are found under ``<prefix>/share/<pkg>/msg/`` for each prefix in
``AMENT_PREFIX_PATH`` (and the running interpreter's prefix, where the PyPI wheels put them).
"""
from __future__ import annotations

from functools import cache
import os
from pathlib import Path
import re
import sys

from lct_ff.errors import LctFfError

SEPARATOR = '=' * 80 + '\n'

# the regular expression rosbag2 uses to find field types ("foo_msgs/Bar" in "foo_msgs/Bar[] b")
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'})
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_2 = re.compile(rf'^({_NAME})/({_NAME})$')
_TYPE_3 = re.compile(rf'^({_NAME})/({_NAME})/({_NAME})$')


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'msg', 'Type')``."""
    m = _TYPE_3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE_2.match(type_name)
    if m:
        return m.group(1), 'msg', m.group(2)
    raise LctFfError(f'message type {type_name!r} is not of the form pkg/msg/Type or pkg/Type')


def share_dirs() -> list[Path]:
    """Candidate ``share`` directories, in ``AMENT_PREFIX_PATH`` order, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    out: list[Path] = []
    for p in prefixes:
        d = Path(p) / 'share'
        if d not in out:
            out.append(d)
    return out


@cache
def load_msg_text(type_name: str) -> str:
    """The raw text of the ``.msg`` file of ``type_name``."""
    pkg, ns, name = split_type_name(type_name)
    for share in share_dirs():
        f = share / pkg / ns / f'{name}.msg'
        if f.is_file():
            return f.read_text(encoding='utf-8')
    raise LctFfError(f'no .msg definition for {type_name!r} under any of '
                     f'{[str(s) for s in share_dirs()]}')


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text as ``pkg/Type``, sorted (as rosbag2)."""
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)


@cache
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` exactly as rosbag2 writes it.

    Parameters
    ----------
    type_name : str
        ``'geometry_msgs/msg/Vector3Stamped'``.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise LctFfError(f'recursion too deep resolving the definition of {type_name!r}')
        text = load_msg_text(name)
        result = text
        for dep in msg_dependencies(text, split_type_name(name)[0]):
            key = '/'.join(split_type_name(dep))
            if key not in seen:
                seen.add(key)
                result += '\n' + SEPARATOR + f'MSG: {dep}\n' + append(dep, depth - 1)
        return result

    return append(type_name, 50)


def has_header_first(type_name: str) -> bool:
    """True when the first field of the message is ``std_msgs/Header`` (stamp at CDR offset 4).

    Then ``header.stamp`` (int32 sec, uint32 nanosec) are the first 8 bytes after the 4-byte
    CDR encapsulation header, so the recorder can read it without deserialising.
    """
    pkg = split_type_name(type_name)[0]
    for line in load_msg_text(type_name).splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            first = line.split()[0]
            return first == 'std_msgs/Header' or (pkg == 'std_msgs' and first == 'Header')
    return False


def header_stamp_ns(cdr: bytes) -> int | None:
    """``header.stamp`` in ns from raw CDR of a message whose first field is a Header."""
    if len(cdr) < 12:
        return None
    order = 'little' if cdr[1] & 1 else 'big'
    sec = int.from_bytes(cdr[4:8], order, signed=True)
    nsec = int.from_bytes(cdr[8:12], order, signed=False)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec
