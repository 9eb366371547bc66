"""ROS messages as text and back: the YAML and CSV layouts of ``ros2 topic echo``, fields by path,
and YAML values into a message for ``ros2 topic pub`` (used by ``lct-ff topic``).

The layout follows ros2cli (``rosidl_runtime_py.convert``, which PyPI does not carry): fields in
``.msg`` order, block-style YAML of unlimited width, arrays and strings truncated after
``truncate_length`` items with ``'...'``, ``no_arr`` / ``no_str`` abbreviating them to
``<sequence type: T, length: N>`` / ``<array type: T[N]>`` / ``<string length: <N>>``. One
deliberate difference: ``byte`` values are printed as integers (``level: 0``), where ros2cli
prints the raw character (``level: "\\0"``), which no one can read.
"""
from __future__ import annotations

import array
import sys

from lct_ff.errors import LctFfError


def is_message(value) -> bool:
    return hasattr(value, 'get_fields_and_field_types')


def _type_name(value_type) -> str:
    """The element type of a rosidl_parser field definition, as ros2cli names it."""
    kind = type(value_type).__name__
    if kind == 'BasicType':
        return value_type.typename
    if kind in ('UnboundedString', 'BoundedString'):
        return 'string'
    if kind in ('UnboundedWString', 'BoundedWString'):
        return 'wstring'
    if kind == 'NamespacedType':
        return '/'.join(value_type.namespaced_name())
    return getattr(value_type, 'name', 'unknown')


def _abbreviate(value, field_type) -> str:
    kind = type(field_type).__name__
    name = _type_name(getattr(field_type, 'value_type', None))
    if kind == 'Array':
        return f'<array type: {name}[{field_type.size}]>'
    if kind == 'BoundedSequence':
        return f'<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>'
    return f'<sequence type: {name}, length: {len(value)}>'


def _is_sequence(value) -> bool:
    if isinstance(value, (list, tuple, array.array)):
        return True
    return type(value).__name__ == 'ndarray'


def _convert(value, field_type=None, truncate_length=None, no_arr=False, no_str=False):
    if isinstance(value, (bytes, bytearray)):
        ints = list(value)                    # bytes as integers (see the module docstring)
        return ints[0] if len(ints) == 1 and field_type is not None and \
            type(field_type).__name__ == 'BasicType' else ints
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if _is_sequence(value):
        if no_arr and field_type is not None:
            return _abbreviate(value, field_type)
        items = list(value)
        cut = truncate_length is not None and len(items) > truncate_length
        if cut:
            items = items[:truncate_length]
        elem = getattr(field_type, 'value_type', None)
        out = [_convert(v, elem, truncate_length, no_arr, no_str) for v in items]
        return out + ['...'] if cut else out
    if hasattr(value, 'item') and not is_message(value):          # numpy scalar
        return value.item()
    if is_message(value):
        return message_to_ordered(value, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str)
    return value


def message_to_ordered(msg, *, truncate_length=None, no_arr=False, no_str=False) -> dict:
    """A message as a dict of plain values in ``.msg`` field order (nested messages as dicts)."""
    types = getattr(msg, 'SLOT_TYPES', None) or [None] * len(msg.get_fields_and_field_types())
    return {name: _convert(getattr(msg, name), ftype, truncate_length, no_arr, no_str)
            for name, ftype in zip(msg.get_fields_and_field_types(), types)}


def value_to_yaml(value, *, truncate_length=None, no_arr=False, no_str=False,
                  flow_style=False, field_type=None) -> str:
    """A message (or one field's value, from :func:`get_field`) in ``ros2 topic echo``'s YAML."""
    # lazy: yaml is slow to import; only value_to_yaml() needs it
    import yaml
    data = _convert(value, field_type, truncate_length, no_arr, no_str)
    if not isinstance(data, (dict, list)):
        return f'{data}\n'                      # a single field: its value, as ros2cli does
    return yaml.dump(data, sort_keys=False, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style)


def value_to_csv(value, *, truncate_length=None, no_arr=False, no_str=False,
                 field_type=None) -> str:
    """Every leaf value, depth first, comma-separated (``ros2 topic echo --csv``)."""
    def leaves(v, ftype):
        if is_message(v):
            types = getattr(v, 'SLOT_TYPES', None) or [None] * len(v.get_fields_and_field_types())
            for name, t in zip(v.get_fields_and_field_types(), types):
                yield from leaves(getattr(v, name), t)
            return
        c = _convert(v, ftype, truncate_length, no_arr, no_str)
        if isinstance(c, list):
            elem = getattr(ftype, 'value_type', None)
            for item, raw in zip(c, list(v) + [None] * (len(c) - len(v))):
                if is_message(raw):
                    yield from leaves(raw, elem)
                else:
                    yield str(item)
        else:
            yield str(c)
    return ','.join(leaves(value, field_type))


def get_field(msg, path: str):
    """``(value, field_type)`` of ``path`` (``a.b.c``) in ``msg``; a clear error if absent."""
    value, ftype = msg, None
    for i, part in enumerate(p for p in path.split('.') if p):
        if not is_message(value):
            raise LctFfError(f"field '{path}': '{'.'.join(path.split('.')[:i])}' is not a "
                             f'message (no field {part!r})')
        names = list(value.get_fields_and_field_types())
        if part not in names:
            raise LctFfError(f"field '{path}': {type(value).__name__} has no field {part!r} "
                             f'(fields: {", ".join(names)})')
        types = getattr(value, 'SLOT_TYPES', None) or [None] * len(names)
        ftype = types[names.index(part)]
        value = getattr(value, part)
    return value, ftype


def set_fields(msg, values, now_ns: int | None = None, path: str = ''):
    """Fill ``msg`` from a dict parsed from YAML (``ros2 topic pub``'s VALUES); returns ``msg``.

    ``stamp: now`` sets a ``builtin_interfaces/Time`` to ``now_ns``; ``header: auto`` sets a
    header's stamp to ``now_ns`` (frame_id left empty), as ros2cli does. An unknown field or a
    value of the wrong kind is an :class:`LctFfError` naming the field and what was expected.
    """
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise LctFfError(f"values for {path or type(msg).__name__}: expected a mapping "
                         f'{{field: value}}, got {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, v in values.items():
        where = f'{path}.{name}' if path else str(name)
        if name not in fields:
            raise LctFfError(f"field '{where}': {type(msg).__name__} has no such field "
                             f'(fields: {", ".join(fields)})')
        current = getattr(msg, name)
        if is_message(current):
            tname = type(current).__name__
            if v in ('now', 'auto') and now_ns is not None and tname in ('Time', 'Header'):
                stamp = current if tname == 'Time' else current.stamp
                stamp.sec, stamp.nanosec = divmod(int(now_ns), 1_000_000_000)
                continue
            set_fields(current, v, now_ns, where)
            continue
        setattr(msg, name, _checked(where, fields[name], current, v))
    return msg


def _checked(where: str, type_name: str, current, v):
    """``v`` as the value of a field whose present value is ``current`` (rclpy checks field
    types only with ROS_PYTHON_CHECK_FIELDS set, so a wrong one would surface only at publish
    time, or never)."""
    def bad(expected: str):
        return LctFfError(f"field '{where}': expected {expected} ({type_name}), got {v!r}")
    number = isinstance(v, (int, float)) and not isinstance(v, bool)
    if isinstance(current, bool):
        if not isinstance(v, bool):
            raise bad('true or false')
        return v
    if isinstance(current, bytes):
        if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255:
            return bytes([v])
        raise bad('an integer 0..255')
    if isinstance(current, int):
        if not (isinstance(v, int) and not isinstance(v, bool)):
            raise bad('an integer')
        return v
    if isinstance(current, float):
        if not number:
            raise bad('a number')
        return float(v)
    if isinstance(current, str):
        if not isinstance(v, str):
            raise bad('a string')
        return v
    if _is_sequence(current):
        if not isinstance(v, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise bad('a list of numbers (sequences of messages or strings cannot be set '
                      'from the command line)')
        if type(current).__name__ == 'ndarray' and len(v) != len(current):
            raise bad(f'{len(current)} numbers')
        return [float(x) for x in v] if any(isinstance(x, float) for x in v) or \
            'double' in type_name or 'float' in type_name else v
    raise bad('a value of the field\'s type')
