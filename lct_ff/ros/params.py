"""Declare every node parameter once, with a descriptor, and validate it.

A node lists its parameters as :class:`Param` specs. :class:`ParameterSet` declares each one
with a ``ParameterDescriptor`` (description, ``FloatingPointRange`` / ``IntegerRange``,
``read_only`` where a change at run time is unsafe), checks the values loaded from
``config/*.yaml`` / ``-p`` overrides at start-up (range, choices, and the node's combination
check), and installs an ``add_on_set_parameters_callback`` that refuses a bad change at run time
with the same message. A bad value at start-up raises :class:`ParameterStartupError`; the run
helper (:mod:`lct_ff.ros.runner`) prints it and exits with status 2.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
import re
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.parameter import Parameter

from lct_ff.errors import LctFfError
from lct_ff.ros.inprocess import CALLBACK_LOCK


class ParameterStartupError(LctFfError):
    """A node cannot start: a parameter (named in the message) is invalid."""


@dataclass(frozen=True)
class Param:
    """One node parameter.

    Parameters
    ----------
    name : str
        Parameter name (as in the YAML file).
    default : bool, int, float, str or list
        Default value; its type is the parameter's type (``1.0`` float, ``1`` integer).
    description : str
        What it is, with units.
    min_value, max_value : float, optional
        Inclusive range (published in the descriptor as Floating/IntegerRange).
    read_only : bool
        Refuse changes at run time (sizes, rates, backends, anything the node built at start).
    choices : tuple of str, optional
        Allowed values of a string parameter.
    length : int, optional
        Required length of an array parameter.
    """

    name: str
    default: Any
    description: str
    min_value: float | None = None
    max_value: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None

    def __post_init__(self):
        if not self.name or not self.description:
            raise LctFfError(f'parameter {self.name!r} needs a name and a description')
        if self.choices is not None and self.default not in self.choices:
            raise LctFfError(f'parameter {self.name!r}: default {self.default!r} not in '
                             f'{self.choices}')

    def descriptor(self) -> ParameterDescriptor:
        text = self.description
        if self.choices:
            text += f' One of: {", ".join(self.choices)}.'
        desc = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if self.choices:
            desc.additional_constraints = 'one of ' + ', '.join(self.choices)
        if self.length is not None:
            desc.additional_constraints = f'exactly {self.length} elements'
        is_int = isinstance(self.default, int) and not isinstance(self.default, bool)
        if self.min_value is not None or self.max_value is not None:
            lo = -math.inf if self.min_value is None else self.min_value
            hi = math.inf if self.max_value is None else self.max_value
            if is_int:
                # rcl IntegerRange needs finite bounds
                lo_i = -2 ** 62 if math.isinf(lo) else int(lo)
                hi_i = 2 ** 62 if math.isinf(hi) else int(hi)
                desc.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=0)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(lo), to_value=float(hi), step=0.0)]
        return desc

    def check(self, value) -> None:
        """Raise :class:`LctFfError` naming the parameter if ``value`` is out of its limits."""
        values = value if isinstance(value, (list, tuple)) else [value]
        if self.length is not None and len(values) != self.length:
            raise LctFfError(f'parameter {self.name!r} must have {self.length} elements, '
                             f'got {len(values)}')
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise LctFfError(f'parameter {self.name!r} must be finite, got {v}')
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if self.min_value is not None and v < self.min_value:
                    raise LctFfError(f'parameter {self.name!r} = {v} is below the minimum '
                                     f'{self.min_value}')
                if self.max_value is not None and v > self.max_value:
                    raise LctFfError(f'parameter {self.name!r} = {v} is above the maximum '
                                     f'{self.max_value}')
        if self.choices is not None and value not in self.choices:
            raise LctFfError(f'parameter {self.name!r} = {value!r} is not one of '
                             f'{", ".join(self.choices)}')


Validator = Callable[[dict], None]


class ParameterSet:
    """The declared parameters of one node, their current values and their validation.

    Parameters
    ----------
    node : rclpy.node.Node
    specs : sequence of Param
    validate : callable(dict) -> None, optional
        Combination check on the full ``{name: value}`` mapping; raises :class:`LctFfError`
        naming the parameter(s). Run at start-up and before every accepted change.
    on_change : callable(dict) -> None, optional
        Called with ``{name: new value}`` after a change was accepted at run time.

    Raises
    ------
    ParameterStartupError
        A loaded value has the wrong type, is out of range, or fails ``validate``. The node
        is destroyed first (its services must not outlive a node that cannot run).
    """

    def __init__(self, node, specs, validate: Validator | None = None,
                 on_change: Callable[[dict], None] | None = None):
        try:
            self._declare(node, specs, validate, on_change)
        except ParameterStartupError:
            node.destroy_node()
            raise

    def _declare(self, node, specs, validate, on_change) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        if len(self._specs) != len(specs):
            raise LctFfError('parameter specs contain a duplicate name')
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        for spec in specs:
            try:
                param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
                value = param.value
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterUninitializedException) as exc:
                raise ParameterStartupError(
                    f'parameter {spec.name!r}: {exc} (expected {_type_name(spec.default)}; '
                    f'{spec.description})') from None
            value = _plain(value)
            try:
                spec.check(value)
            except LctFfError as exc:
                raise ParameterStartupError(str(exc)) from None
            self.values[spec.name] = value
        if validate is not None:
            try:
                validate(dict(self.values))
            except LctFfError as exc:
                raise ParameterStartupError(str(exc)) from None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name: str):
        return self.values[name]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        proposed = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # use_sim_time and other rclpy-owned parameters
            value = _plain(p.value)
            try:
                # the descriptor has already enforced type, range and read-only
                spec.check(value)
            except LctFfError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            proposed[p.name] = value
        if self._validate is not None:
            try:
                self._validate(proposed)
            except LctFfError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        changed = {}
        with CALLBACK_LOCK:         # a source's ticker thread reads values and the backend
            for p in params:
                if p.name in self._specs:
                    value = _plain(p.value)
                    self.values[p.name] = value
                    changed[p.name] = value
            if changed and self._on_change is not None:
                self._on_change(changed)


def _plain(value):
    """Array parameter values (tuple, list, ``array.array``) as lists; scalars unchanged."""
    if hasattr(value, '__len__') and not isinstance(value, str | bytes):
        return list(value)
    return value


def _type_name(default) -> str:
    if isinstance(default, bool):
        return 'a bool'
    if isinstance(default, int):
        return 'an integer'
    if isinstance(default, float):
        return 'a float (write it with a decimal point)'
    if isinstance(default, str):
        return 'a string'
    if isinstance(default, list) and default:
        return f'a list of {_type_name(default[0]).removeprefix("a ").removeprefix("an ")}'
    return type(default).__name__


# --------------------------------------------------------------------------------------------
# params files, checked before rclpy sees them
# --------------------------------------------------------------------------------------------
class ParamsFileError(LctFfError):
    """A params file cannot be used: missing, unparsable, or a value that does not fit its
    parameter (the one-line message names the file, the parameter and what was expected)."""


#: parameters rclpy declares on every node itself
ROS_OWNED = ('use_sim_time', 'start_type_description_service')


def params_files(argv) -> list[str]:
    """The ``--params-file FILE`` arguments of a command line, in order."""
    out = []
    for i, arg in enumerate(argv):
        if arg == '--params-file' and i + 1 < len(argv):
            out.append(argv[i + 1])
    return out


def _node_fqn(argv, name: str) -> list[str]:
    """Tokens of the node's fully qualified name (``__ns`` and ``__node`` remaps applied)."""
    ns = ''
    for i, arg in enumerate(argv):
        rule = argv[i + 1] if arg in ('-r', '--remap') and i + 1 < len(argv) else ''
        key, _, value = rule.partition(':=')
        if key == '__ns':
            ns = value
        elif key == '__node':
            name = value
    return [t for t in ns.split('/') if t] + [name]


def _matches(pattern: list[str], tokens: list[str]) -> bool:
    """rcl's node-name wildcards: ``*`` one token, ``**`` any number of them."""
    if not pattern:
        return not tokens
    head, rest = pattern[0], pattern[1:]
    if head == '**':
        return any(_matches(rest, tokens[i:]) for i in range(len(tokens) + 1))
    return bool(tokens) and head in ('*', tokens[0]) and _matches(rest, tokens[1:])


def _sections(path: str, data, prefix=()):
    """``(node pattern tokens, {parameter: value})`` per ``ros__parameters`` block."""
    if not isinstance(data, dict):
        raise ParamsFileError(f"{path}: expected '<node name>: ros__parameters: "
                              f"{{name: value}}', got {type(data).__name__} at "
                              f"{'/'.join(prefix) or 'the top level'}")
    for key, value in data.items():
        if key == 'ros__parameters':
            if not isinstance(value, dict):
                raise ParamsFileError(f"{path}: 'ros__parameters' of {'/'.join(prefix)!r} "
                                      f'must map names to values, got {value!r}')
            yield list(prefix), dict(_flatten(value))
        else:
            tokens = [t for t in str(key).split('/') if t]
            yield from _sections(path, value, (*prefix, *tokens))


def _flatten(d: dict, prefix: str = ''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f'{prefix}{k}.')
        else:
            yield f'{prefix}{k}', v


def _type_ok(default, value) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, float)
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, list):
        if not isinstance(value, list):
            return False
        if not default or not value:
            return True
        return all(_type_ok(default[0], v) for v in value)
    return True


def _loader():
    """PyYAML's safe loader, reading plain floats as rcl does (``1e-4`` is a float there; YAML
    1.1 wants ``1.0e-4`` and would make it a string), and a ``!!python/tuple`` sequence as a
    list: launch_ros writes a list given in a launch file's ``parameters`` dict that way into
    the params file it hands the node (rcl reads it as an array)."""

    # lazy: yaml is slow to import; only _loader() needs it
    import yaml

    class Loader(yaml.SafeLoader):
        pass
    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r'^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$'),
        list('-+0123456789.'))
    Loader.add_constructor('tag:yaml.org,2002:python/tuple',
                           lambda loader, node: loader.construct_sequence(node))
    return Loader


def check_params_files(argv, nodes, strict: bool = False) -> list[str]:
    """Check every ``--params-file`` of ``argv`` against the nodes' declared parameters.

    ``nodes``: ``(node name, [Param, ...])`` per node of the process. Raises
    :class:`ParamsFileError` with one line naming the file for a missing or unparsable file,
    a block that is not ``name: ros__parameters: {...}``, or a value of the wrong type, out of
    range, not one of the choices or of the wrong length for a parameter of one of the nodes
    (so that a second file cannot be silently shadowed, whatever rcl makes of the two).
    Returns one warning per name that a block naming the node explicitly sets but the node
    does not declare, with the closest declared name; ``strict`` turns them into the error.
    Wildcard blocks (``/**``) are shared by design and only type-checked.
    """
    # lazy: difflib takes ~3 ms to import; only check_params_files() needs it
    import difflib

    # lazy: yaml is slow to import; only check_params_files() needs it
    import yaml
    warnings = []
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                data = yaml.load(f, Loader=_loader())  # noqa: S506 - a SafeLoader
        except FileNotFoundError:
            raise ParamsFileError(f'{path}: params file not found') from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ParamsFileError(f'{path}: cannot read the params file ({exc})') from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            raise ParamsFileError(f'{path}: not valid YAML{where}: {problem}') from None
        if data is None:
            continue
        for pattern, values in _sections(path, data):
            wildcard = any('*' in t for t in pattern)
            for node_name, specs in nodes:
                if not _matches(pattern, _node_fqn(argv, node_name)):
                    continue
                by_name = {s.name: s for s in specs}
                for name, value in values.items():
                    spec = by_name.get(name)
                    if spec is None:
                        if wildcard or name in ROS_OWNED or name.startswith('qos_overrides.'):
                            continue
                        close = difflib.get_close_matches(name, list(by_name), n=1,
                                                          cutoff=0.6)
                        hint = f"; did you mean '{close[0]}'?" if close else ''
                        text = (f"{path}: node '{node_name}' declares no parameter "
                                f"'{name}'{hint}")
                        if strict:
                            raise ParamsFileError(text + ' (--strict-params)')
                        warnings.append(text)
                        continue
                    if not _type_ok(spec.default, value):
                        raise ParamsFileError(
                            f"{path}: parameter '{name}' of node '{node_name}' = {value!r}: "
                            f'expected {_type_name(spec.default)}')
                    try:
                        spec.check(value)
                    except LctFfError as exc:
                        raise ParamsFileError(f"{path}: node '{node_name}': {exc}") from None
    return warnings
