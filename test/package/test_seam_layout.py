"""Issue 12: models behind one interface, the import floors, no references outside the repository."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import contwrench_ros
from contwrench_ros.estimation.estimator import _estimate_flat, estimate_wrench
from contwrench_ros.models import DEFAULT_MODEL, MODELS, Model, get_model
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.estimation.priors import REGISTRY, NoOptions
from contwrench_ros.core.robot import load_preset, simple_robot

REPO = Path(__file__).resolve().parents[2]
SOURCE = REPO / "contwrench_ros"

# Import floors (docs/conventions.md): each subpackage is a floor; a module imports its own
# package and the floors below, never a neighbour on its own floor.
FLOORS = {
    0: {"core"},
    1: {"io", "models"},
    2: {"estimation"},
    3: {"sim"},
    4: {"research", "online"},
    5: {"cli", "commands", "nodes", "__main__", "demo"},
}
FLOOR_OF = {name: floor for floor, names in FLOORS.items() for name in names}


def _modules() -> dict[str, Path]:
    out = {}
    for path in SOURCE.rglob("*.py"):
        parts = path.relative_to(SOURCE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(("contwrench_ros",) + parts)] = path
    return out


def _imports(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Modules of this package that ``module`` imports anywhere in its source (also inside functions)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [f"{target}.{a.name}" for a in node.names]
            candidates = [n for n in names if n in modules] or [target]
        elif isinstance(node, ast.Import):
            candidates = [a.name for a in node.names]
        else:
            continue
        for c in candidates:
            while c and c not in modules:
                c = c.rpartition(".")[0]
            if c and c != module and c.startswith("contwrench_ros."):
                found.add(c)
    return found


def _graph():
    modules = _modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def _package(module: str) -> str:
    return module.split(".")[1]


def _floor(module: str) -> int | None:
    parts = module.split(".")
    return FLOOR_OF.get(parts[1]) if len(parts) > 1 else None


def test_every_module_has_a_floor():
    missing = sorted(m for m in _modules() if m != "contwrench_ros" and _floor(m) is None)
    assert not missing, f"modules without an import floor in this test: {missing}"


def test_no_import_circles():
    graph = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, f"import circles: {cycles}"


def test_imports_go_down_the_floors_only_never_to_a_neighbour():
    graph = _graph()
    upward = []
    for m, deps in graph.items():
        fm = _floor(m)
        for d in deps:
            fd = _floor(d)
            if fm is not None and fd is not None and fd > fm:
                upward.append(f"{m} (floor {fm}) imports {d} (floor {fd})")
            elif fm is not None and fd == fm and fm < 5 and _package(m) != _package(d):
                upward.append(f"{m} imports {d}, its neighbour on floor {fm}")
    assert not upward, "\n".join(sorted(upward))


def test_no_rclpy_below_nodes_and_commands():
    ros = {"rclpy", "rosidl_runtime_py", "geometry_msgs", "sensor_msgs", "std_msgs", "std_srvs",
           "diagnostic_msgs", "rcl_interfaces", "builtin_interfaces", "visualization_msgs"}
    bad = []
    for m, path in _modules().items():
        if ".nodes" in m or m == "contwrench_ros.demo":  # demo: the live demo's launcher, a ROS face like nodes/
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad += [f"{m}: {n}" for n in names if n.split(".")[0] in ros]
    assert not bad, bad


def test_simulation_imports_without_research():
    code = ("import sys, contwrench_ros.sim.scenarios, contwrench_ros.sim.phantom, contwrench_ros.sim.simulation; "
            "print(sorted(m for m in sys.modules if m.split('.')[-1] in "
            "('palpation', 'experiments', 'calibration', 'plots', 'rclpy')))")
    out = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------- no references outside

OUTSIDE = ("shared/design", "../shared", "model.md", "interfaces.md", "architecture.md", "/work/")
OWNED_ELSEWHERE = {"contwrench_ros/nodes/messages.py", "contwrench_ros/nodes/wrench_estimator.py"}


MAX_MODULE_LINES = 500  # issue 24: no module above this
MAX_NODE_LINES = 300  # issue 24: a node file is its parameters, its ROS wiring and main()


def test_modules_and_node_files_are_small():
    big = {str(path.relative_to(REPO)): n for path in SOURCE.rglob("*.py")
           if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES}
    assert not big, f"modules above {MAX_MODULE_LINES} lines: {big}"
    nodes = {str(path.relative_to(REPO)): n for path in (SOURCE / "nodes").glob("*.py")
             if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_NODE_LINES}
    assert not nodes, f"node files above {MAX_NODE_LINES} lines: {nodes}"


def test_models_state_their_capabilities_and_implement_them():
    from contwrench_ros.models import CAPABILITIES, require_capability

    for model in MODELS.values():
        assert model.capabilities <= set(CAPABILITIES), model.name
        for capability, (protocol, _) in CAPABILITIES.items():
            assert model.provides(capability) == (capability in model.capabilities)
            if capability in model.capabilities:
                assert isinstance(model, protocol)
    assert require_capability("constant_curvature", "configuration", "x") is MODELS["constant_curvature"]
    with pytest.raises(ValueError, match="configuration_source: joint_positions with model 'cosserat': "
                                         "model 'cosserat' does not provide the configuration psi"):
        require_capability("cosserat", "configuration", "configuration_source: joint_positions")
    with pytest.raises(ValueError, match="unknown model 'nosuch'"):
        require_capability("nosuch", "forward", "x")


def _repository_text_files():
    listed = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    for name in listed.stdout.splitlines():
        path = REPO / name
        if path.suffix in {".py", ".md", ".rst", ".yaml", ".yml", ".txt", ".cfg", ".xml", ".sh", ""} \
                and path.is_file() and name != "test/package/test_seam_layout.py":
            yield name, path


def test_nothing_refers_to_files_outside_the_repository():
    hits = []
    for name, path in _repository_text_files():
        if name in OWNED_ELSEWHERE:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            hits += [f"{name}:{lineno}: {ref}" for ref in OUTSIDE if ref in line]
    assert not hits, "\n".join(hits)


def test_readme_is_a_first_read():
    readme = (REPO / "README.md").read_bytes()
    assert len(readme) <= 12 * 1024
    text = readme.decode()
    for doc in ("docs/conventions.md", "docs/performance.md", "CHANGELOG.rst"):
        assert doc in text and (REPO / doc).is_file()
    assert "~/tare_offset" in text


# --------------------------------------------------------------------------- registry and interface

def test_models_lists_constant_curvature_by_default():
    assert "constant_curvature" in MODELS and DEFAULT_MODEL == "constant_curvature"
    assert isinstance(MODELS["constant_curvature"], Model) and MODELS["constant_curvature"].name == "constant_curvature"
    assert get_model() is get_model("constant_curvature") is MODELS["constant_curvature"]


def test_unknown_model_is_a_clear_error_listing_the_models():
    with pytest.raises(ValueError) as info:
        get_model("nosuch")
    message = str(info.value)
    assert "nosuch" in message and all(name in message for name in MODELS)
    with pytest.raises(ValueError, match="nosuch"):
        estimate_wrench(load_preset(), np.full(6, 1.0), np.zeros(9), model="nosuch")


def test_estimate_reports_its_model_and_the_robot_chooses_it():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -0.4, 0.9, 2.0])
    for est in (estimate_wrench(robot, psi, np.zeros(9)), estimate_wrench(robot, psi[None], np.zeros((1, 9)))):
        assert est.model == "constant_curvature"


def test_a_missing_model_method_says_which_model_and_what():
    with pytest.raises(NotImplementedError, match="'cosserat'.*joint values"):
        MODELS["cosserat"].joint_values(load_preset(), np.zeros(6))
    with pytest.raises(NotImplementedError, match="'bare' does not provide forward statics"):
        type("Bare", (Model,), {"name": "bare"})().forward(load_preset(), np.zeros(9))


@pytest.mark.parametrize("robot", [load_preset(), simple_robot([0.05, 0.04, 0.03])], ids=["table2", "simple"])
def test_fast_path_equals_general_path(robot):
    """The constant-curvature one-sample LU path against the general (batch) path of the same sample."""
    rng = np.random.default_rng(12)
    model = MODELS["constant_curvature"]
    checked = 0
    for _ in range(200):
        psi = np.empty(6)
        psi[0::2] = THETA_0 - rng.uniform(0.2, 1.5, 3)
        psi[1::2] = rng.uniform(-np.pi, np.pi, 3)
        tau = rng.normal(0.0, 0.5, 9)
        tool = None if rng.random() < 0.5 else (0.0, 0.0, 0.025)
        reason, fast = model.solve_one(robot, psi.tolist(), tau.tolist(), tool, 1e-6, True)
        assert reason == ""
        if fast is None:
            continue
        W, chi, cond, residual, Y, X, YYt = fast
        assert np.sqrt(np.vdot(Y, Y)) == chi  # chi (23) is ||X J_nq^T||_F of the returned Y
        assert np.abs(YYt - Y @ Y.T).max() <= 1e-14 * chi * chi  # the covariance's Y Y^T, rounding only
        # the general path: the model's linear system through the estimator's solver (N = 2 avoids the fast path)
        general = _estimate_flat(np.stack([psi, psi]), np.stack([tau, tau]), model, robot, "min_norm",
                                 NoOptions(), tool, 1e-6, True)
        gW, gchi, grank, gcond = general[0][0], general[1][0], general[2][0], general[3][0]
        assert grank == 6
        assert np.abs(W - gW).max() <= 1e-15 * cond * max(np.abs(gW).max(), 1e-300) + 1e-300
        assert chi == pytest.approx(gchi, rel=1e-12 * cond)
        assert cond == pytest.approx(gcond, rel=1e-9)
        checked += 1
    assert checked > 150


def test_priors_are_registered_functions_with_typed_options():
    assert set(REGISTRY) == {"min_norm", "force", "direction"}
    for prior in REGISTRY.values():
        assert callable(prior.solve) and isinstance(prior.options, type) and prior.summary


def test_package_exports_models():
    assert (SOURCE / "models" / "base.py").is_file() and contwrench_ros.__name__ == "contwrench_ros"
