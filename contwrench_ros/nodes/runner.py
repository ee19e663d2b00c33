"""The ``main()`` shared by the package's nodes (the demo_nodes_py structure).

Initializes rclpy, builds the node, spins until SIGINT, SIGTERM or an
external shutdown, and shuts down in order: the node's loop threads stop
and the node is destroyed while the context is still valid, then
``rclpy.try_shutdown()``. rclpy's own signal handlers are not installed,
because they shut the context down at once, under the loop threads' feet
(a publish in flight then fails with "publisher's context is invalid").

A node that raises a configuration error while it is built (a bad
parameter), or that is given a parameter it does not declare (a typo in a
parameter file, a parameter of another node), is not started: one line on
standard error (``<node>: error: invalid configuration: ...``) names the
problem, and the process exits with code 2.

Once the node is built, everything alive is moved out of the garbage
collector's view (``gc.freeze``): the imports, the model, ROS types and
caches are never garbage, and a full collection over them stalls every
thread for about 30 ms, six times the estimator's ``max_output_age``
(measured with a ``gc.callbacks`` probe at 1 kHz, docs/performance.md).
"""
from __future__ import annotations

import gc
import signal
import sys
import threading
from typing import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

CONFIGURATION_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, InvalidParameterTypeException, InvalidParameterValueException)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
SPIN_PERIOD = 0.1  # s: the executor wakes at least this often to see a stop signal


def descriptor(description: str, kind: int, read_only: bool = True,
               bounds: tuple[float, float] | None = None, integer: bool = False) -> ParameterDescriptor:
    """A parameter's descriptor: its text, type, read-only flag and, with ``bounds``, its range."""
    d = ParameterDescriptor(description=description, type=kind, read_only=read_only)
    if bounds is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=bounds[0],
                                                         to_value=bounds[1], step=0.0)]
    return d


def declare_double(node: Node, name: str, default: float, description: str, upper: float) -> float:
    """Declare a read-only double parameter in [0, ``upper``] on ``node``; its value."""
    return float(node.declare_parameter(name, float(default), descriptor(
        description, ParameterType.PARAMETER_DOUBLE, bounds=(0.0, upper))).value)


class UnknownParameterError(ValueError):
    """A parameter override (file or ``-p``) names a parameter the node does not declare."""


def unknown_parameters(node: Node) -> list[str]:
    """Names given to ``node`` (``--params-file``, ``-p``) that it did not declare.

    ``qos_overrides.*`` are left to rclpy. The overrides are the node's own
    (``Node._parameter_overrides``: rclpy keeps those applying to this node by
    name and namespace, wildcards included).
    """
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    return sorted(name for name in overrides
                  if not node.has_parameter(name) and not name.startswith('qos_overrides.'))


def check_parameters(node: Node) -> None:
    """Raise :class:`UnknownParameterError` naming each undeclared parameter given to ``node``."""
    unknown = unknown_parameters(node)
    if unknown:
        raise UnknownParameterError(
            f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
            f"(node {node.get_fully_qualified_name()} declares: "
            f"{', '.join(sorted(node._parameters))})")


def run_node(make_node: Callable[[], Node], name: str, args: list[str] | None = None,
             configuration_errors: tuple[type[BaseException], ...] = CONFIGURATION_ERRORS) -> int:
    """Run one node until SIGINT/SIGTERM or shutdown; returns the exit code (0, or 2 for a bad configuration)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    exit_code = 0
    node = None
    executor = None
    try:
        node = make_node()
        check_parameters(node)
        gc.collect()
        gc.freeze()  # what exists now lives as long as the node: later full collections skip it
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (UnknownParameterError, *configuration_errors) as exc:
        print(f'{name}: error: invalid configuration: {exc}', file=sys.stderr)
        exit_code = 2
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()  # stops the node's loop threads while the context is valid
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return exit_code


def exit_with(code: int) -> None:
    """Exit the process with ``code`` when it is nonzero (entry points return None on success)."""
    if code:
        sys.exit(code)
