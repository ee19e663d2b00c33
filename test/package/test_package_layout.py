"""Package metadata, entry points and the installed colcon tree are consistent."""

from __future__ import annotations

import ast
import configparser
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = "contwrench_ros"
EMAIL = re.compile(r"^[A-Za-z0-9._%+-]+@[A-Za-z0-9.-]+\.[A-Za-z]{2,}$")
EXEC_DEPENDS = {
    "rclpy", "geometry_msgs", "sensor_msgs", "std_msgs", "std_srvs", "diagnostic_msgs",
    "python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
}
TEST_DEPENDS = {"python3-pytest", "python3-hypothesis"}
NODE_EXECUTABLES = {"wrench_estimator", "load_cell_sim", "haptic_bridge"}


def _package_manifest() -> dict:
    """Name, version, format, maintainers, license, dependencies, build type."""
    path = REPO / "package.xml"
    try:
        from catkin_pkg.package import parse_package
    except ImportError:
        import xml.etree.ElementTree as ET

        root = ET.parse(path).getroot()
        return {
            "format": int(root.get("format", "1")),
            "name": root.findtext("name"),
            "version": root.findtext("version"),
            "emails": [m.get("email") for m in root.findall("maintainer")],
            "licenses": [e.text for e in root.findall("license")],
            "exec_depends": {e.text for e in root.findall("exec_depend")}
            | {e.text for e in root.findall("depend")},
            "test_depends": {e.text for e in root.findall("test_depend")},
            "build_type": root.findtext("export/build_type"),
        }
    package = parse_package(str(path))  # validates, e.g. the e-mail addresses
    return {
        "format": package.package_format,
        "name": package.name,
        "version": package.version,
        "emails": [m.email for m in package.maintainers],
        "licenses": list(package.licenses),
        "exec_depends": {d.name for d in package.exec_depends},
        "test_depends": {d.name for d in package.test_depends},
        "build_type": package.get_build_type(),
    }


def _setup_keywords() -> dict[str, ast.expr]:
    """Keyword arguments of the setup() call in setup.py (not executed)."""
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            return {kw.arg: kw.value for kw in node.keywords if kw.arg}
    raise AssertionError("setup.py has no setup(...) call")


def console_scripts() -> dict[str, str]:
    """``{executable: "module:function"}`` from setup.py's entry_points."""
    entry_points = ast.literal_eval(_setup_keywords()["entry_points"])
    scripts = {}
    for line in entry_points["console_scripts"]:
        name, _, target = line.partition("=")
        scripts[name.strip()] = target.strip()
    return scripts


def test_package_xml_is_valid_format_3_ament_python():
    manifest = _package_manifest()
    assert manifest["format"] == 3
    assert manifest["name"] == PACKAGE
    assert manifest["build_type"] == "ament_python"
    assert manifest["licenses"] == ["Apache-2.0"]
    assert manifest["emails"] and all(EMAIL.match(e or "") for e in manifest["emails"])


def test_package_xml_declares_runtime_and_test_dependencies():
    manifest = _package_manifest()
    assert EXEC_DEPENDS - manifest["exec_depends"] == set()
    assert TEST_DEPENDS - manifest["test_depends"] == set()
    assert "pip install rosbags" in (REPO / "package.xml").read_text()


def test_versions_agree():
    init = ast.parse((REPO / PACKAGE / "__init__.py").read_text())
    versions = {
        node.targets[0].id: node.value.value for node in init.body
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
    }
    setup_version = ast.literal_eval(_setup_keywords()["version"])
    assert versions["__version__"] == setup_version == _package_manifest()["version"]


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    config = configparser.ConfigParser(interpolation=None)
    config.read(REPO / "setup.cfg")
    assert config["develop"]["script_dir"] == f"$base/lib/{PACKAGE}"
    assert config["install"]["install_scripts"] == f"$base/lib/{PACKAGE}"


def test_console_scripts_cover_nodes_and_cli():
    assert set(console_scripts()) == NODE_EXECUTABLES | {"contwrench"}


@pytest.mark.parametrize("executable", sorted(NODE_EXECUTABLES | {"contwrench"}))
def test_entry_point_module_exists_with_function(executable):
    module, _, function = console_scripts()[executable].partition(":")
    path = REPO.joinpath(*module.split(".")).with_suffix(".py")
    assert path.is_file(), f"entry point {executable!r} names {module}, but {path} is missing"
    tree = ast.parse(path.read_text())
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert function in functions, f"{path} defines no top-level {function}()"


def test_colcon_finds_exactly_this_package():
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    assert Path(colcon).exists(), "colcon not found: run the tests through `make test`"
    result = subprocess.run([colcon, "--log-base", os.devnull, "list"], cwd=REPO,
                            capture_output=True, text=True, check=True)
    assert result.stdout.split() == [PACKAGE, ".", "(ros.ament_python)"], result.stdout


@pytest.mark.parametrize("executable", sorted(NODE_EXECUTABLES | {"contwrench"}))
def test_installed_executable(install_prefix, executable):
    path = install_prefix / "lib" / PACKAGE / executable
    assert path.is_file() and os.access(path, os.X_OK), path


def test_installed_share_tree(install_prefix):
    share = install_prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").read_text() == (REPO / "package.xml").read_text()
    for pattern, folder in (("config/*.yaml", "config"), ("launch/*.launch.py", "launch")):
        for source in REPO.glob(pattern):
            assert (share / PACKAGE / folder / source.name).is_file(), source


def test_installed_bags_keep_their_directories(install_prefix):
    bags = REPO / "bags"
    sources = [p for p in bags.rglob("*") if p.is_file() and not p.name.startswith(".")
               and p.suffix != ".sh"] if bags.is_dir() else []
    for source in sources:
        installed = install_prefix / "share" / PACKAGE / source.relative_to(REPO)
        assert installed.is_file(), f"{source} not installed at {installed}"
    # the regeneration script belongs to the source tree only
    assert not (install_prefix / "share" / PACKAGE / "bags" / "make_samples.sh").exists()


def test_contwrench_launcher_is_on_path(install_prefix):
    launcher = install_prefix / "bin" / "contwrench"
    assert launcher.is_file() and os.access(launcher, os.X_OK)
    found = shutil.which("contwrench")
    assert found and Path(found).resolve() == launcher.resolve(), (
        f"`contwrench` resolves to {found}; source install/setup.bash (make test does)")


@pytest.mark.parametrize("command", [["contwrench"], [sys.executable, "-m", PACKAGE]])
def test_cli_help_runs_from_installed_tree(install_prefix, command, tmp_path):
    if command == ["contwrench"]:
        command = [str(install_prefix / "bin" / "contwrench")]
    result = subprocess.run(command + ["--help"], cwd=tmp_path, capture_output=True,
                            text=True, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr
    assert "estimate" in result.stdout
