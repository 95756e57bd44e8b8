"""Node parameters as one declarative spec per node: name, type (the default's), default, range
or choices, read-only, description, and for arrays their length, for topic names their
validity. The spec makes the descriptors (``ros2 param describe``), checks every value at start
and at run time, and turns a bad value into one line naming the parameter. The spec imports no
ROS (command-line tools make their flags from it too): rclpy only where a node uses it."""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .errors import SonarFusionError

if TYPE_CHECKING:          # the spec itself needs no ROS (bag_to_map makes its flags from it)
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node

_INT_LIMIT = 2**62
_FLOAT_LIMIT = 1e300


class ParameterValueError(SonarFusionError, ValueError):
    """A parameter value the spec refuses (the message names the parameter)."""


@dataclass(frozen=True)
class Param:
    """One parameter of a node."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True
    size: int | None = None          # an array of exactly this many values
    topic: bool = False              # a topic name, or an array of them ('' for none)

    def __post_init__(self) -> None:
        numeric = isinstance(self.default, (int, float)) and not isinstance(self.default, bool)
        if (self.lo is not None or self.hi is not None) and not numeric:
            raise TypeError(f'{self.name}: ranges need a numeric default')
        if self.choices and self.default not in self.choices:
            raise TypeError(f'{self.name}: the default "{self.default}" is not one of its choices')

    def descriptor(self) -> ParameterDescriptor:
        """The ParameterDescriptor ``ros2 param describe`` shows."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        # a double parameter takes an integer too (-p dombi_lambda:=3): typed by the spec, not by rclpy
        desc = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                   dynamic_typing=self.double)
        if self.choices:
            desc.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.size is not None:
            desc.additional_constraints = f'exactly {self.size} values'
        if self.topic:
            many = isinstance(self.default, list)
            desc.additional_constraints = 'valid topic names' if many else 'a valid topic name'
        if self.lo is not None or self.hi is not None:
            if isinstance(self.default, int):
                desc.integer_range = [IntegerRange(
                    from_value=int(self.lo if self.lo is not None else -_INT_LIMIT),
                    to_value=int(self.hi if self.hi is not None else _INT_LIMIT), step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(self.lo if self.lo is not None else -_FLOAT_LIMIT),
                    to_value=float(self.hi if self.hi is not None else _FLOAT_LIMIT), step=0.0)]
        return desc

    @property
    def double(self) -> bool:
        """True for a floating-point parameter (which takes an integer value as well)."""
        return isinstance(self.default, float)

    def refusal(self, value: Any) -> str | None:
        """Why ``value`` is refused (one line naming the parameter), or None."""
        if self.double and (isinstance(value, bool) or not isinstance(value, (int, float))):
            return f'parameter {self.name} must be a number, got {value!r}'
        if self.choices and value not in self.choices:
            return f'parameter {self.name} must be one of {", ".join(self.choices)}, got "{value}"'
        if isinstance(value, float) and not math.isfinite(value) and isinstance(self.default, float):
            return f'parameter {self.name} must be a finite number, got {value}'
        if isinstance(value, (list, tuple)):
            return self._array_refusal(list(value))
        if self.lo is not None and value < self.lo or self.hi is not None and value > self.hi:
            low = '-inf' if self.lo is None else f'{self.lo:g}'
            high = 'inf' if self.hi is None else f'{self.hi:g}'
            return f'parameter {self.name} must be in [{low}, {high}], got {value}'
        return None

    def _array_refusal(self, value: list) -> str | None:
        if self.size is not None and len(value) != self.size:
            return f'parameter {self.name} must hold {self.size} values, got {len(value)}: {value}'
        if any(isinstance(v, float) and not math.isfinite(v) for v in value):
            return f'parameter {self.name} must hold finite numbers, got {value}'
        return None

    def topic_refusal(self, node: Node, value: Any) -> str | None:
        """Why a topic parameter's value is no valid topic name (the first bad one), or None."""
        for name in ([value] if isinstance(value, str) else value) if self.topic else ():
            if not name:
                continue
            try:
                node.resolve_topic_name(name)
            except Exception as exc:  # noqa: BLE001 -- rclpy raises RCLError or a NameValidationException
                why = str(exc).split(', at ')[0].removeprefix('failed to resolve name: ')
                return f'parameter {self.name}: "{name}" is not a valid topic name ({" ".join(why.split())})'
        return None


def declare_all(node: Node, spec: Sequence[Param]) -> dict[str, Any]:
    """Declare every parameter of ``spec`` on ``node``; their values by name.

    A value the spec refuses raises ParameterValueError (one line naming the parameter); a value
    of the wrong type is refused by rclpy with a message naming it too."""
    from rclpy.parameter import Parameter
    values = {}
    for param in spec:
        value = node.declare_parameter(param.name, param.default, param.descriptor()).value
        reason = param.refusal(value) or param.topic_refusal(node, value)
        if reason:
            raise ParameterValueError(reason)
        if param.double and isinstance(value, int):        # an integer given for a double: stored as one
            value = float(value)
            node.set_parameters([Parameter(param.name, Parameter.Type.DOUBLE, value)])
        values[param.name] = value
    return values


def refusal(spec: Sequence[Param], params: Iterable) -> str | None:
    """Why a set_parameters request is refused by the spec (choices, finiteness, ranges), or None;
    read-only parameters and types are rclpy's to refuse."""
    by_name = {p.name: p for p in spec}
    for p in params:
        param = by_name.get(p.name)
        reason = param.refusal(p.value) if param is not None else None
        if reason:
            return reason
    return None


def markdown_table(spec: Sequence[Param]) -> str:
    """The spec as a Markdown table (name, default, range or choices, run time, description)."""
    rows = ['| parameter | default | range / choices | set at run time | description |', '|---|---|---|---|---|']
    for p in spec:
        if p.choices:
            limits = ' \\| '.join(p.choices)
        elif p.lo is not None or p.hi is not None:
            limits = f'[{"-inf" if p.lo is None else f"{p.lo:g}"}, {"inf" if p.hi is None else f"{p.hi:g}"}]'
        elif p.size is not None:
            limits = f'{p.size} values'
        else:
            limits = ''
        default = p.default if not isinstance(p.default, bool) else str(p.default).lower()
        text = p.description.replace('|', '\\|')
        rows.append(f'| `{p.name}` | `{default}` | {limits} | {"" if p.read_only else "yes"} | {text} |')
    return '\n'.join(rows) + '\n'

