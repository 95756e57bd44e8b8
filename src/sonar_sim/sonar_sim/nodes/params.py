"""Helpers the suite's nodes share: parameters with descriptors and ranges, and spinning."""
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



def spin(node: Node) -> None:
    """Spin the node with a single-threaded executor.

    (rclpy.experimental.EventsExecutor of the PyPI wheels never fired a timer in our trials, so
    the nodes keep rclpy's default executor.)"""
    import rclpy
    rclpy.spin(node)


def _ignore_signals() -> None:
    """A second Ctrl-C or SIGTERM (a script's group kill, ``timeout -s INT``) must not cut the
    clean-up short with a traceback: from here on both are ignored."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def run_node(factory, name: str, args: list[str] | None = None, fatal: tuple[type[Exception], ...] = ()) -> None:
    """init, build the node, spin until Ctrl-C, SIGTERM or shutdown, clean up; ``fatal`` errors
    exit 2 with a one-line message (bad parameters, an unreadable world) instead of a traceback.

    Every way a signal can end the node exits 0 without a traceback: a signal while rclpy is
    building its wait set (RCLError once the context is shut down), a second signal during the
    clean-up (ignored), and the shutdown summary goes to the console only (rosout's publisher is
    gone with the context)."""
    import sys

    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException
    try:
        rclpy.init(args=args)
    except RCLError as exc:      # e.g. an unparsable -p name:=value
        print(f'{name}: invalid arguments: {" ".join(str(exc).split(", at ")[0].split())}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    node = None
    try:
        node = factory()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():           # not a shutdown racing the executor: a real error
            raise
    except (*fatal, ParameterException, NameValidationException, MemoryError) as exc:
        text = ' '.join(str(exc).split()) or type(exc).__name__
        print(f'{name}: {text}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    finally:
        _ignore_signals()
        if node is not None:
            summary = getattr(node, 'summary', None)
            if summary is not None:
                # a logger no node owns: the console, not rosout (whose publisher may be gone)
                rclpy.logging.get_logger(f'{node.get_name()}.shutdown').info(summary())
            node.destroy_node()
        rclpy.try_shutdown()
        _ignore_signals()        # rclpy restores the handlers it found when it shuts down
