"""Shared pytest fixtures for contwrench_ros: installed tree, node processes, rclpy.

Session environment
-------------------
At import (pytest session start) this module sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and, unless the caller (the
Makefile) already set one, a ``ROS_DOMAIN_ID`` of ``1 + pid % 100`` for this
pytest session. Both go into ``os.environ`` before rclpy is imported, so the
in-test rclpy contexts and every child process started by ``launch_node`` use
the same domain. rclpy itself is imported lazily (inside ``ros_node`` only), so
tests of the pure numpy core never import it.

Fixtures
--------
``install_prefix`` (session) -> pathlib.Path
    ``install/contwrench_ros`` of this repository, or ``$CONTWRENCH_INSTALL_PREFIX``
    when set. Fails with a message naming ``make build`` when it is missing.

``launch_node`` (function) -> NodeLauncher, a factory::

    proc = launch_node(executable, parameters=None, params_file=None,
                       ros_args=None, node_name=None, env=None)

    ``executable`` is an entry point name (run from
    ``<install_prefix>/lib/contwrench_ros/<executable>``) or an absolute path
    (a ``.py`` file or a non-executable file is run with ``sys.executable``).
    ``parameters`` become ``-p name:=value`` (bools as ``true``/``false``,
    lists as ``[a, b]``, strings quoted only where ROS would read them as
    another type), ``params_file`` becomes ``--params-file``, ``node_name``
    becomes ``-r __node:=<name>``, ``ros_args`` are appended after
    ``--ros-args`` as given, ``env`` entries are added to the environment.
    Returns the ``subprocess.Popen``; it gets two extra attributes,
    ``log_path`` (stdout and stderr together, a file under ``tmp_path`` that is
    kept) and ``label``. The process runs in its own session.

    ``launch_node.read_log(proc) -> str``: the log so far.
    ``launch_node.stop(proc, timeout=5.0) -> int``: SIGINT to the process
    group, wait ``timeout`` s, then SIGKILL; returns the exit code (negative =
    killed by that signal, as in ``Popen.returncode``).
    ``launch_node.format_value(value) -> str``: the ``-p`` value text.
    At teardown every process still running is stopped as by ``stop``. When a
    test fails, the tail of each node's log is added to its report.

``ctrl_c_child`` (function) -> dict of ``subprocess.Popen`` keywords for a
    child a test will interrupt with SIGINT: its own session, and SIGINT at
    its default disposition. A shell starts background jobs (``make test &``,
    ``nohup``) with SIGINT ignored, and Python then installs no
    KeyboardInterrupt handler, so without this the child would never see the
    Ctrl-C the test sends.

Markers and profiles
--------------------
``dds``: every test that needs DDS or the installed executables (all of
``test/nodes/``, and elsewhere each test that uses ``launch_node``,
``ros_node`` or ``install_prefix``) is marked at collection, so
``pytest -m "not dds"`` runs the rest without a build, in about a minute.
Hypothesis runs the profile ``ci`` (derandomized, no example database: the
same examples on every machine; failures found are pinned as ``@example``),
unless ``HYPOTHESIS_PROFILE`` names another (``explore``: random, with a
local database, for hunting new failures).

``ros_node`` (function) -> RosTestNode, with
    ``.node`` (an rclpy Node in a private Context), ``.context``, ``.executor``
    (a SingleThreadedExecutor on that context),
    ``.spin_until(predicate, timeout=10.0) -> bool`` (spins until
    ``predicate()`` is true; False on timeout), ``.spin_for(seconds)``,
    ``.collect(topic, msg_type, qos=10) -> list`` (a list that fills with the
    messages as they arrive while spinning), ``.create_node(name)`` (another
    node in the same context, spun by the same executor). The context is shut
    down at teardown.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

from contwrench_ros.core.processes import stop_process_group

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "contwrench_ros"
LOG_TAIL_LINES = 40

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if not os.environ.get("ROS_DOMAIN_ID"):
    os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)

_LAUNCHER_KEY = pytest.StashKey["NodeLauncher"]()

# --------------------------------------------------------------------------
# markers and hypothesis profiles

DDS_FIXTURES = frozenset({"launch_node", "ros_node", "install_prefix"})
NODES_DIR = Path(__file__).resolve().parent / "nodes"

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "dds: needs DDS or the installed executables (deselect: -m 'not dds')")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``dds`` every test under test/nodes/ and every test using a DDS fixture."""
    for item in items:
        if NODES_DIR in Path(str(item.path)).parents or DDS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.dds)


# --------------------------------------------------------------------------
# installed tree


def _install_prefix() -> Path:
    override = os.environ.get("CONTWRENCH_INSTALL_PREFIX")
    return Path(override) if override else REPO_ROOT / "install" / PACKAGE


@pytest.fixture(scope="session")
def install_prefix() -> Path:
    """Path of the installed package (``install/contwrench_ros``)."""
    prefix = _install_prefix()
    if not (prefix / "lib" / PACKAGE).is_dir():
        pytest.fail(
            f"installed package not found at {prefix} (no lib/{PACKAGE}); "
            "run `make build` first (or set CONTWRENCH_INSTALL_PREFIX)",
            pytrace=False,
        )
    return prefix


# --------------------------------------------------------------------------
# node processes


def _looks_numeric(text: str) -> bool:
    """True if rcl (strtol/strtod) could read ``text`` as a number."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def _format_scalar(value: Any) -> str:
    import yaml  # only needed for strings; PyYAML is a test dependency

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, (str, os.PathLike)):
        text = os.fspath(value)
        try:
            plain = (text != "" and yaml.safe_load(text) == text
                     and not any(c in text for c in ",[]{}'\"")
                     and not _looks_numeric(text))
        except yaml.YAMLError:
            plain = False
        return text if plain else "'" + text.replace("'", "''") + "'"
    raise TypeError(f"unsupported ROS parameter value {value!r} ({type(value).__name__})")


def format_ros_parameter(value: Any) -> str:
    """Text of ``value`` for ``--ros-args -p name:=<text>``.

    Lists mixing ints and floats are written as floats so ROS sees a double
    array; other mixtures are left for the node to reject.
    """
    if isinstance(value, (list, tuple)):
        items = list(value)
        if any(isinstance(v, float) for v in items) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in items
        ):
            items = [float(v) for v in items]
        return "[" + ", ".join(_format_scalar(v) for v in items) + "]"
    return _format_scalar(value)


class NodeLauncher:
    """Factory behind the ``launch_node`` fixture (see the module docstring)."""

    format_value = staticmethod(format_ros_parameter)

    def __init__(self, log_dir: Path, prefix_getter: Callable[[], Path]) -> None:
        self._log_dir = log_dir
        self._prefix_getter = prefix_getter
        self.processes: list[subprocess.Popen] = []

    def _command(self, executable: str) -> list[str]:
        path = Path(executable)
        if not path.is_absolute():
            path = self._prefix_getter() / "lib" / PACKAGE / executable
            if not path.is_file():
                pytest.fail(f"executable {executable!r} not installed at {path}; "
                            "run `make build`", pytrace=False)
            return [str(path)]
        if not path.is_file():
            raise FileNotFoundError(f"executable not found: {path}")
        if path.suffix == ".py" or not os.access(path, os.X_OK):
            return [sys.executable, str(path)]
        return [str(path)]

    def __call__(
        self,
        executable: str,
        parameters: Mapping[str, Any] | None = None,
        params_file: str | os.PathLike | None = None,
        ros_args: Sequence[str] | None = None,
        node_name: str | None = None,
        env: Mapping[str, str] | None = None,
    ) -> subprocess.Popen:
        command = self._command(executable)
        args = ["--ros-args"]
        if node_name:
            args += ["-r", f"__node:={node_name}"]
        for name, value in (parameters or {}).items():
            args += ["-p", f"{name}:={format_ros_parameter(value)}"]
        if params_file is not None:
            args += ["--params-file", os.fspath(params_file)]
        args += list(ros_args or [])

        child_env = dict(os.environ)
        child_env["PYTHONUNBUFFERED"] = "1"
        child_env.update(env or {})

        label = f"{len(self.processes):02d}-{node_name or Path(executable).stem}"
        log_path = self._log_dir / f"{label}.log"
        with open(log_path, "wb") as log:
            log.write(("$ " + " ".join(command + args) + "\n").encode())
            log.flush()
            proc = subprocess.Popen(
                command + args, stdout=log, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, env=child_env, start_new_session=True,
            )
        proc.log_path = log_path  # type: ignore[attr-defined]
        proc.label = label  # type: ignore[attr-defined]
        self.processes.append(proc)
        return proc

    @staticmethod
    def read_log(proc: subprocess.Popen) -> str:
        """Everything the process wrote to stdout and stderr so far."""
        return Path(proc.log_path).read_text(errors="replace")  # type: ignore[attr-defined]

    @staticmethod
    def stop(proc: subprocess.Popen, timeout: float = 5.0) -> int:
        """SIGINT the process group, then SIGKILL after ``timeout`` s; exit code."""
        return stop_process_group(proc, timeout)

    def log_tails(self, lines: int = LOG_TAIL_LINES) -> list[tuple[str, str]]:
        """(title, last lines) of every launched node's log."""
        tails = []
        for proc in self.processes:
            text = self.read_log(proc).splitlines()
            state = "running" if proc.poll() is None else f"exit code {proc.returncode}"
            tails.append((f"node log {proc.label} ({state}) {proc.log_path}",
                          "\n".join(text[-lines:])))
        return tails

    def stop_all(self) -> None:
        for proc in reversed(self.processes):
            self.stop(proc)


def _default_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def ctrl_c_child() -> dict:
    return {"start_new_session": True, "preexec_fn": _default_sigint}


@pytest.fixture
def launch_node(request: pytest.FixtureRequest, tmp_path: Path):
    """Factory starting project executables (or given scripts) as ROS nodes."""
    log_dir = tmp_path / "node_logs"
    log_dir.mkdir()
    launcher = NodeLauncher(log_dir, lambda: request.getfixturevalue("install_prefix"))
    request.node.stash[_LAUNCHER_KEY] = launcher
    yield launcher
    launcher.stop_all()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "processes: starts worker processes (a pool, a Dask cluster)")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Attach the tail of every launched node's log to a failing test's report."""
    report = yield
    launcher = item.stash.get(_LAUNCHER_KEY, None)
    if launcher is not None and report.failed and report.when in ("setup", "call"):
        for title, tail in launcher.log_tails():
            report.sections.append((title, tail))
    return report


# --------------------------------------------------------------------------
# in-test rclpy node


class RosTestNode:
    """An rclpy node in a private context plus the executor that spins it."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(args=["contwrench_test"], context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Any] = []
        self.node = self.create_node(name)

    def create_node(self, name: str):
        """Another node in the same context, spun by the same executor."""
        node = self._rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin until ``predicate()`` is true (True) or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return bool(predicate())
            self.executor.spin_once(timeout_sec=min(0.05, remaining))

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` whatever arrives."""
        self.spin_until(lambda: False, timeout=seconds)

    def collect(self, topic: str, msg_type: type, qos: Any = 10) -> list:
        """Subscribe ``topic``; the returned list fills while spinning."""
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def close(self) -> None:
        self.executor.shutdown()
        for node in self._nodes:
            node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def ros_node(request: pytest.FixtureRequest):
    """A test rclpy node in its own context (rclpy imported only here)."""
    name = "contwrench_test_" + "".join(c if c.isalnum() else "_" for c in request.node.name)[:40]
    test_node = RosTestNode(name)
    try:
        yield test_node
    finally:
        test_node.close()
