"""Declare every node parameter once, with a descriptor, and validate it.

A node lists its parameters as :class:`Param` specs. :class:`ParameterSet` declares each one
with a ``ParameterDescriptor`` (description, ``FloatingPointRange`` / ``IntegerRange``,
``read_only`` where a change at run time is unsafe), checks the values loaded from
``config/*.yaml`` / ``-p`` overrides at start-up (range, choices, and the node's combination
check), and installs an ``add_on_set_parameters_callback`` that refuses a bad change at run time
with the same message. A bad value at start-up raises :class:`ParameterStartupError`; the run
helper (:mod:`lct_ff.nodes.runner`) prints it and exits with status 2.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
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
from lct_ff.nodes.inprocess import CALLBACK_LOCK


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
