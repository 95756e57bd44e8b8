"""Node parameters declared with descriptors: ranges, choices, read-only."""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node


def declare(node: Node, name: str, default: Any, description: str, *, lo: float | None = None,
            hi: float | None = None, read_only: bool = False, choices: tuple[str, ...] | None = None) -> Any:
    """Declare a parameter (with range or choices in its descriptor) and return its value."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    if lo is not None or hi is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f'{name}: ranges need a numeric default')
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                               to_value=int(hi if hi is not None else 2**62), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo if lo is not None else -1e300),
                                                            to_value=float(hi if hi is not None else 1e300),
                                                            step=0.0)]
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ValueError(f'parameter {name} must be one of {", ".join(choices)}, got "{value}"')
    return value
