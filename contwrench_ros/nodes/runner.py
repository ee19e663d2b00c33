"""The ``main()`` shared by the package's nodes (the demo_nodes_py structure).

Initializes rclpy, builds the node, spins until SIGINT or an external
shutdown, and shuts down cleanly with ``rclpy.try_shutdown()``.  A node that
raises a configuration error while it is built (a bad parameter) is not
started: one line on standard error (``<node>: error: invalid configuration:
...``) names the problem, and the process exits with code 2.
"""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

CONFIGURATION_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, InvalidParameterTypeException, InvalidParameterValueException)


def run_node(make_node: Callable[[], Node], name: str, args: list[str] | None = None,
             configuration_errors: tuple[type[BaseException], ...] = CONFIGURATION_ERRORS) -> int:
    """Run one node until shutdown; returns the exit code (0, or 2 for a bad configuration)."""
    rclpy.init(args=args)
    exit_code = 0
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except configuration_errors as exc:
        print(f'{name}: error: invalid configuration: {exc}', file=sys.stderr)
        exit_code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_code


def exit_with(code: int) -> None:
    """Exit the process with ``code`` when it is nonzero (entry points return None on success)."""
    if code:
        sys.exit(code)
