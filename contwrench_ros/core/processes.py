"""Starting and stopping the package's node processes (demo, benchmarks, tests).

Python processes in the PyPI ROS wheels' virtualenv re-execute themselves
once at start-up, so a node is started in a process group of its own and
stopped through the group: SIGINT first (a clean rclpy shutdown), SIGKILL
after a timeout, for the leader and any child it left.  No rclpy here.
"""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

PACKAGE = "contwrench_ros"

__all__ = ["PACKAGE", "InstallNotFound", "install_prefix", "executable", "stop_process_group"]


class InstallNotFound(RuntimeError):
    """The package's install tree cannot be found."""


def install_prefix() -> Path:
    """``$CONTWRENCH_INSTALL_PREFIX`` if set, else the ament index's prefix of the package."""
    override = os.environ.get("CONTWRENCH_INSTALL_PREFIX")
    if override:
        return Path(override)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        raise InstallNotFound("ament_index_python is not importable: activate the ROS environment "
                              "(or run through `make`)") from None
    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise InstallNotFound(f"{PACKAGE} is not installed in this environment: source "
                              "install/setup.bash, set CONTWRENCH_INSTALL_PREFIX, or run `make demo`") from None


def executable(name: str, prefix: Path | None = None) -> Path:
    """``<prefix>/lib/contwrench_ros/<name>``, what ``ros2 run contwrench_ros <name>`` runs."""
    path = (prefix or install_prefix()) / "lib" / PACKAGE / name
    if not path.is_file():
        raise InstallNotFound(f"executable {path} not found: rebuild with `make build`")
    return path


def stop_process_group(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGINT to the process group of ``proc``, SIGKILL after ``timeout`` s; the exit code.

    The group is killed in the end in any case, so no child the leader left keeps running.
    """
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return proc.wait()
