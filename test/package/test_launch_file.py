"""launch/contwrench.launch.py is consistent with setup.py and config/.

The launch and launch_ros packages are not installed here, so the file is
compiled and inspected as a syntax tree rather than executed.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from test_package_layout import NODE_EXECUTABLES, console_scripts

REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILE = REPO / "launch" / "contwrench.launch.py"


@pytest.fixture(scope="module")
def tree() -> ast.Module:
    source = LAUNCH_FILE.read_text()
    compile(source, str(LAUNCH_FILE), "exec")
    return ast.parse(source, str(LAUNCH_FILE))


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, "id", None) == name or getattr(n.func, "attr", None) == name)]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((kw.value for kw in call.keywords if kw.arg == name), None)


def _node_actions(tree: ast.AST) -> dict[str, ast.Call]:
    nodes = {}
    for call in _calls(tree, "Node"):
        executable = _keyword(call, "executable")
        assert isinstance(executable, ast.Constant), ast.dump(call)
        nodes[executable.value] = call
    return nodes


def test_defines_generate_launch_description(tree):
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in names


def test_every_executable_is_an_entry_point(tree):
    executables = {
        kw.value.value for call in _calls(tree, "Node") for kw in call.keywords
        if kw.arg == "executable" and isinstance(kw.value, ast.Constant)
    }
    assert executables == NODE_EXECUTABLES
    assert executables <= set(console_scripts())


def test_each_node_reads_its_own_config_file(tree):
    for executable, call in _node_actions(tree).items():
        parameters = _keyword(call, "parameters")
        configs = [c.args[0].value for c in _calls(parameters, "_config")]
        assert configs == [executable], f"{executable} loads {configs}"


def test_every_referenced_config_file_exists(tree):
    names = {c.args[0].value + ".yaml" for c in _calls(tree, "_config")}
    names |= {n.value.rsplit("/", 1)[-1] for n in ast.walk(tree)
              if isinstance(n, ast.Constant) and isinstance(n.value, str)
              and n.value.endswith(".yaml") and n.value != ".yaml"}
    assert names, "the launch file references no config file"
    missing = sorted(name for name in names if not (REPO / "config" / name).is_file())
    assert not missing, f"config files missing from config/: {missing}"


def test_declares_launch_arguments(tree):
    declared = {c.args[0].value for c in _calls(tree, "DeclareLaunchArgument")}
    assert {"use_sim_time", "namespace", "with_bridge"} <= declared


def test_only_the_bridge_is_conditional(tree):
    conditional = {exe for exe, call in _node_actions(tree).items()
                   if _keyword(call, "condition") is not None}
    assert conditional == {"haptic_bridge"}


def test_every_launched_config_file_applies_under_any_name(tree):
    """Keyed ``/**``: a namespace or a node name from launch cannot make rcl skip the file."""
    import yaml

    for executable in _node_actions(tree):
        document = yaml.safe_load((REPO / "config" / f"{executable}.yaml").read_text())
        assert list(document) == ["/**"], f"{executable}.yaml: keys {list(document)}"
        assert list(document["/**"]) == ["ros__parameters"]
