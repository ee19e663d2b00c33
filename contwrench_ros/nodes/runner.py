"""The ``main()`` shared by the package's nodes (the demo_nodes_py structure).

Initializes rclpy, builds the node, spins until SIGINT, SIGTERM or an
external shutdown, and shuts down in order: the node's loop threads stop
and the node is destroyed while the context is still valid, then
``rclpy.try_shutdown()``. rclpy's own signal handlers are not installed,
because they shut the context down at once, under the loop threads' feet
(a publish in flight then fails with "publisher's context is invalid").

A node declares its parameters from its schema (:func:`declare_schema`,
:mod:`contwrench_ros.online.parameters`). A node that raises a configuration
error while it is built (a bad parameter), or that is given a parameter its
schema does not list (a typo in a parameter file, a parameter of another
node; :func:`check_parameters`, public rclpy API only), is not started: one line on
standard error (``<node>: error: invalid configuration: ...``) names the
problem, and the process exits with code 2.

Once the node is built, everything alive is moved out of the garbage
collector's view (``gc.freeze``): the imports, the model, ROS types and
caches are never garbage, and a full collection over them stalls every
thread for longer than the estimator's ``max_output_age`` (the figure and
how it was measured: docs/performance.md).
"""
from __future__ import annotations

import gc
import re
import signal
import sys
import threading
from typing import Callable, Iterable, Sequence

import yaml

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from contwrench_ros.online.parameters import Parameter, Schema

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


class UnknownParameterError(ValueError):
    """A parameter override (file or ``-p``) names a parameter the node does not declare."""


#: Parameters rclpy declares on every node itself (in no schema, never unknown).
RCLPY_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
_KINDS = {'bool': ParameterType.PARAMETER_BOOL, 'integer': ParameterType.PARAMETER_INTEGER,
          'double': ParameterType.PARAMETER_DOUBLE, 'string': ParameterType.PARAMETER_STRING,
          'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
          'string_array': ParameterType.PARAMETER_STRING_ARRAY}


def schema_descriptor(parameter: Parameter) -> ParameterDescriptor:
    """The ROS descriptor of one schema entry (type, description, range, read-only unless live)."""
    kind = _KINDS[parameter.type]
    ranged = parameter.range is not None and parameter.type in ('double', 'integer')
    d = descriptor(parameter.description, kind, read_only=not parameter.live,
                   bounds=parameter.range if ranged else None, integer=parameter.type == 'integer')
    d.dynamic_typing = parameter.dynamic
    return d


def _empty(value: object) -> bool:
    return value is None or (isinstance(value, (list, tuple)) and len(value) == 0)


def declare_schema(node: Node, schema: Schema, names: Iterable[str] | None = None,
                   defaults: dict[str, object] | None = None) -> dict[str, object]:
    """Declare the parameters ``names`` (default: all) of ``schema`` on ``node``; their values by name.

    ``defaults`` replaces a schema default at run time (the robot's joint names); for
    such a parameter an empty array given to the node (``[]`` in a file, which rcl
    reads as "not set") means that default: it is declared once with dynamic typing
    to see what was given, then again with its schema descriptor. A value of the
    wrong type or out of range raises rclpy's exception, which names the parameter
    (the node then stops with exit code 2).
    """
    defaults = defaults or {}
    values: dict[str, object] = {}
    for name in (schema.names if names is None else names):
        parameter = schema[name]
        ignore = False
        if name in defaults:
            probe = ParameterDescriptor(dynamic_typing=True)
            ignore = _empty(node.declare_parameter(name, defaults[name], probe).value)
            node.undeclare_parameter(name)
        values[name] = node.declare_parameter(
            name, defaults.get(name, parameter.default), schema_descriptor(parameter),
            ignore_override=ignore).value
    return values


def _ros_arguments(argv: Sequence[str]) -> list[str]:
    """The arguments inside ``--ros-args ... [--]`` sections of ``argv``."""
    out, inside = [], False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif arg == '--' and inside:
            inside = False
        elif inside:
            out.append(arg)
    return out


def _node_pattern(key: str) -> re.Pattern:
    """rcl's node-name match of a parameter file key: ``*`` one name token, ``**`` any number."""
    tokens = [t for t in key.strip().split('/') if t]
    parts = ['(?:/[^/]+)*' if t == '**' else '/[^/]+' if t == '*' else '/' + re.escape(t) for t in tokens]
    return re.compile(''.join(parts) or '/')


def given_parameters(argv: Sequence[str], node_name: str) -> list[str]:
    """Names of the parameters ``argv`` gives the node ``node_name`` (fully qualified).

    Read as rcl reads them: ``-p``/``--param name:=value`` and the ``ros__parameters``
    of each ``--params-file`` key that matches the node (``/**``, ``/ns/*``, ``node``, ...).
    """
    names: set[str] = set()
    args = _ros_arguments(argv)
    for option, value in zip(args, args[1:] + ['']):
        if option in ('-p', '--param') and ':=' in value:
            names.add(value.split(':=', 1)[0].rsplit(':', 1)[-1])
        elif option == '--params-file':
            with open(value, encoding='utf-8') as stream:
                document = yaml.safe_load(stream) or {}
            for key, section in document.items():
                if (isinstance(section, dict) and _node_pattern(str(key)).fullmatch(node_name)
                        and isinstance(section.get('ros__parameters'), dict)):
                    names.update(_flat_names(section['ros__parameters']))
    return sorted(names)


def _flat_names(parameters: dict, prefix: str = '') -> list[str]:
    out = []
    for key, value in parameters.items():
        name = f'{prefix}{key}'
        out += _flat_names(value, name + '.') if isinstance(value, dict) else [name]
    return out


def unknown_parameters(node: Node, schema: Schema, argv: Sequence[str]) -> list[str]:
    """Names ``argv`` gives ``node`` that are neither in its ``schema`` nor rclpy's own.

    ``qos_overrides.*`` are left to rclpy.
    """
    known = set(schema.names) | RCLPY_PARAMETERS
    return [name for name in given_parameters(argv, node.get_fully_qualified_name())
            if name not in known and not name.startswith('qos_overrides.')]


def check_parameters(node: Node, schema: Schema, argv: Sequence[str]) -> None:
    """Raise :class:`UnknownParameterError` naming each parameter ``argv`` gives ``node`` not in ``schema``."""
    unknown = unknown_parameters(node, schema, argv)
    if unknown:
        raise UnknownParameterError(
            f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
            f"(node {node.get_fully_qualified_name()} declares: {', '.join(sorted(schema.names))})")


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
        schema = getattr(node, 'schema', None)
        if schema is not None:
            check_parameters(node, schema, sys.argv if args is None else args)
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
