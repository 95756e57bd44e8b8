"""Running a node: init, spin, signals and clean-up the same way for every executable."""
from __future__ import annotations

import gc

from rclpy.node import Node

WAKE_S = 0.2   # the executor wakes at least this often, so that a signal is acted on promptly


def spin(node: Node) -> None:
    """Spin the node with a single-threaded executor until the context shuts down.

    The executor waits at most WAKE_S at a time: a signal is handled by Python in this thread
    (KeyboardInterrupt, see :func:`run_node`), and only between waits and callbacks.
    (rclpy.experimental.EventsExecutor of the PyPI wheels never fired a timer in our trials, so
    the nodes keep rclpy's default executor.)"""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context):
            executor.spin_once(timeout_sec=WAKE_S)
    finally:
        executor.shutdown(timeout_sec=0)


def ignore_signals() -> None:
    """A second Ctrl-C or SIGTERM (a script's group kill, ``timeout -s INT``) must not cut the
    clean-up short with a traceback: from here on both are ignored."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def python_signals() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread, between Python steps (init
    rclpy with ``SignalHandlerOptions.NO`` so that rclpy installs none of its own)."""
    import signal
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)


def run_node(factory, name: str, args: list[str] | None = None, fatal: tuple[type[Exception], ...] = ()) -> None:
    """init, build the node, spin until Ctrl-C, SIGTERM or shutdown, clean up; ``fatal`` errors
    exit 2 with a one-line message (bad parameters, an unreadable world) instead of a traceback.

    Signals are Python's, not rclpy's: SIGINT and SIGTERM raise KeyboardInterrupt in this thread
    between callbacks. (rclpy's own handler shuts the context down from another thread, in the
    middle of whatever a callback does: a publish then raced the shutdown, and one stop in 16
    under load left the process spinning in an exception unwind for good.) A second signal
    during the clean-up is ignored, and the shutdown summary goes to the console only (rosout's
    publisher goes with the context). Every stop exits 0 without a traceback."""
    import sys

    import rclpy
    from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    python_signals()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:      # e.g. an unparsable -p name:=value
        print(f'{name}: invalid arguments: {" ".join(str(exc).split(", at ")[0].split())}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    except UnknownROSArgsError as exc:   # e.g. -p name:=two words (the second is no ROS argument)
        print(f'{name}: invalid arguments: unknown ROS arguments {exc} (quote a value with spaces)', file=sys.stderr,
              flush=True)
        raise SystemExit(2) from None
    fatal_errors: tuple[type[BaseException], ...] = (*fatal, ParameterException, NameValidationException, MemoryError)
    node = None
    try:
        node = factory()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():           # not a shutdown racing the executor: a real error
            raise
    except fatal_errors as exc:
        text = ' '.join(str(exc).split()) or type(exc).__name__
        print(f'{name}: {text}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    finally:
        ignore_signals()
        if node is not None:
            summary = getattr(node, 'summary', None)
            if summary is not None:
                # a logger no node owns: the console, not rosout (whose publisher may be gone)
                rclpy.logging.get_logger(f'{node.get_name()}.shutdown').info(summary())
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_signals()        # rclpy restores the handlers it found when it shuts down
        # the process ends here: spare it the final garbage collections over numba's objects (0.2-0.3 s)
        gc.freeze()
