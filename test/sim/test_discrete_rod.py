"""The independent physics of issue 27: the discrete variational rod (contwrench_ros.sim.discrete_rod).

Cross-validated against the package rod (models/cosserat, shooting + RK4 at
128 steps): both are formulations of the same continuum, so the discrete
rod must converge to the package rod at its own order (h^2), and its error
at M elements is the discretization error that the difference of M and M/2
predicts (Richardson: ``(X_M - X_{M/2}) / 3``).
"""
import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.core.robot import RodSection, load_preset
from contwrench_ros.models.cosserat import MODEL, section_table
from contwrench_ros.sim import discrete_rod as dr
from contwrench_ros.sim.discrete_rod.description import discrete_rod_data
from contwrench_ros.sim.discrete_rod.equilibrium import assemble, kinematics, path_changes
from contwrench_ros.sim.discrete_rod.linear import newton_step
from contwrench_ros.sim.discrete_rod.solver import FLOOR
from contwrench_ros.sim.rod_lab import (NO_EFFECTS, held_forces, pose_forces, rod_lab_poses, rod_lab_recording,
                                        rod_lab_truth, RodLabEffects)

ROBOT = load_preset()
STEPS = 128
PACKAGE = Path(dr.__file__).resolve().parent


def _poses(count=2, seed=3):
    rng = np.random.default_rng(seed)
    tau0 = pose_forces(ROBOT, rng, count, np.radians(60.0), 1.0)
    W = np.array([[0.3, -0.2, 0.1, 2e-3, -1e-3, 1e-3], [0.2, 0.2, 0.2, 0.0, 0.0, 2e-3]])[:count]
    return tau0, W


@pytest.fixture(scope="module")
def ladder():
    """Forward (tau, W) and held solves at M = 4, 8, 16 elements per segment, and the package rod's."""
    tau0, W = _poses()
    out = {M: (dr.forward(ROBOT, tau0, W, elements=M), dr.held(ROBOT, tau0, W, elements=M)) for M in (4, 8, 16)}
    ref = MODEL.forward(ROBOT, tau0, W, steps=STEPS)
    zero = MODEL.forward(ROBOT, tau0, steps=STEPS)
    tau_held, ok = held_forces(ROBOT, tau0, zero.q, W, STEPS)
    assert ref.converged.all() and ok.all()
    for f, h in out.values():
        assert f.converged.all() and h.converged.all()
    return out, ref, tau_held


def test_converges_at_second_order_in_the_elements(ladder):
    out, _, _ = ladder
    for attr, which in (("tip_position", 0), ("q", 0), ("tau", 1)):
        d1 = np.abs(getattr(out[8][which], attr) - getattr(out[4][which], attr)).max(axis=1)
        d2 = np.abs(getattr(out[16][which], attr) - getattr(out[8][which], attr)).max(axis=1)
        ratio = d1 / d2
        assert np.all((ratio > 3.5) & (ratio < 4.5)), (attr, ratio)   # h^2: 4 per halving


def test_agrees_with_the_package_rod_to_its_discretization_error(ladder):
    """|X_16 - X_rod| is the discretization error (X_16 - X_8)/3 to 2 %, and the extrapolated
    (4 X_16 - X_8)/3 is within 2 % of that error of the rod (both h^2 terms cancel)."""
    out, ref, tau_held = ladder
    for attr, which, truth in (("tip_position", 0, ref.tip_position), ("q", 0, ref.q), ("tau", 1, tau_held)):
        x16, x8 = getattr(out[16][which], attr), getattr(out[8][which], attr)
        predicted = np.abs(x16 - x8).max(axis=1) / 3.0
        error = np.abs(x16 - truth).max(axis=1)
        assert np.all(np.abs(error / predicted - 1.0) < 0.02), (attr, error, predicted)
        extrapolated = np.abs((4.0 * x16 - x8) / 3.0 - truth).max(axis=1)
        assert np.all(extrapolated < 0.02 * predicted), (attr, extrapolated, predicted)
    # the rotations of the end disks too (the psi a tracker would read)
    R16, R8 = out[16][0].disk_rotations, out[8][0].disk_rotations
    predicted = np.abs(R16 - R8).max(axis=(1, 2, 3)) / 3.0
    assert np.all(np.abs(R16 - ref.disk_rotations).max(axis=(1, 2, 3)) < 1.05 * predicted)


def test_gravity_lumped_on_the_nodes_agrees_with_the_package_rod():
    """Gravity (0.5 kg/m, 10 m/s^2 sideways and down: it moves the tip by about 2 cm) as the package rod's
    distributed load: the discrete rod's error is again its predicted discretization error."""
    robot = ROBOT.replace(gravity=np.array([0.0, -9.81, -2.0]),
                          segments=tuple(dataclasses.replace(s, mass_per_length=0.5) for s in ROBOT.segments))
    tau0, W = _poses(1)
    ref = MODEL.forward(robot, tau0, W, steps=STEPS)
    plain = MODEL.forward(ROBOT, tau0, W, steps=STEPS)
    assert ref.converged.all() and np.abs(ref.tip_position - plain.tip_position).max() > 5e-3
    x8, x16 = (dr.forward(robot, tau0, W, elements=M).tip_position for M in (8, 16))
    predicted = np.abs(x16 - x8).max() / 3.0
    assert abs(np.abs(x16 - ref.tip_position).max() / predicted - 1.0) < 0.02
    assert np.abs((4.0 * x16 - x8) / 3.0 - ref.tip_position).max() < 0.02 * predicted


def test_the_held_problem_holds_q_and_its_multipliers_are_the_energy_slope():
    """tau of the held problem are the Lagrange multipliers: dE*/dq_held = tau (W = 0, E* the elastic
    energy at the held solution), by central differences; and the loaded held rod keeps q."""
    tau0, W = _poses(1)
    M = 6
    data = discrete_rod_data(ROBOT, M)
    held = dr.held(ROBOT, tau0, W, elements=M)
    free = dr.forward(ROBOT, tau0, elements=M)
    assert np.abs(held.q - free.q).max() < 1e-12 and np.abs(held.tau - tau0).max() > 1e-3

    def energy(sol):
        xi = sol.strains[0]
        e = xi - np.array([0, 0, 1.0, 0, 0, 0])
        return 0.5 * float((data.h[:, None] * data.stiffness * e * e).sum())

    dq = 2e-7
    for j in (0, 4, 8):
        step = np.zeros(9)
        step[j] = dq
        plus = dr.held(ROBOT, tau0, np.zeros(6), elements=M, q_held=free.q + step)
        minus = dr.held(ROBOT, tau0, np.zeros(6), elements=M, q_held=free.q - step)
        slope = (energy(plus) - energy(minus)) / (2 * dq)
        # central difference: error ~ dq^2 E''' ; the scale of tau is newtons, of the slope's rounding 1e-8
        assert abs(slope - free.tau[0, j]) < 1e-5 * max(1.0, abs(free.tau[0, j])), (j, slope, free.tau[0, j])


def test_stationarity_is_virtual_work_of_the_tip_wrench():
    """At an equilibrium, for any change of the strains, the change of the potential (elastic + the
    actuators' T q) equals the virtual work f . dp + m . dtheta of the tip wrench, the tip's motion taken
    by finite differences of the frames (independent of the right Jacobian the solver uses)."""
    tau0, W = _poses(1)
    M = 6
    data = discrete_rod_data(ROBOT, M)
    sol = dr.forward(ROBOT, tau0, W, elements=M)
    xi = sol.strains[0]
    T = -sol.tau[0]

    def potential(x):
        e = x - np.array([0, 0, 1.0, 0, 0, 0])
        return 0.5 * float((data.h[:, None] * data.stiffness * e * e).sum()) + float(T @ path_changes(data, x))

    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(3):
        d = rng.normal(size=xi.shape) * np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0])
        dpot = (potential(xi + eps * d) - potential(xi - eps * d)) / (2 * eps)
        kp, km = kinematics(data, xi + eps * d, False), kinematics(data, xi - eps * d, False)
        dp = (kp.p[-1] - km.p[-1]) / (2 * eps)
        dR = (kp.R[-1] - km.R[-1]) / (2 * eps) @ sol.tip_rotation[0].T
        dtheta = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
        work = W[0, :3] @ dp + W[0, 3:] @ dtheta
        scale = abs(dpot) + abs(work) + 1e-3
        assert abs(dpot - work) < 1e-6 * scale, (dpot, work)


def test_the_analytic_jacobian_matches_central_differences_and_the_sparse_step_the_dense_one():
    robot = ROBOT.replace(gravity=np.array([0.0, -9.81, -3.0]),
                          segments=tuple(dataclasses.replace(s, mass_per_length=0.05) for s in ROBOT.segments))
    data = discrete_rod_data(robot, 3)
    rng = np.random.default_rng(0)
    xi = np.array([0, 0, 1.0, 0, 0, 0]) + rng.normal(0, [1e-3, 1e-3, 1e-3, 5, 5, 2], (data.K, 6))
    tau, q_held = rng.normal(0, 2, 9), rng.normal(0, 1e-4, 9)
    W = np.array([0.3, -0.2, 0.1, 2e-3, -1e-3, 1e-3])
    r, parts, _ = assemble(data, xi, tau, W, q_held, compliance=np.full(9, 4e-5))
    J = parts.dense()
    x = np.concatenate([xi.ravel(), tau])
    step = np.where((np.arange(x.size) < 6 * data.K) & (np.arange(x.size) % 6 < 3), 1e-9, 1e-6)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = step[i]
        fp, fm = (assemble(data, (x + s_ * e)[:-9].reshape(-1, 6), (x + s_ * e)[-9:], W, q_held, jacobian=False,
                           compliance=np.full(9, 4e-5))[0] for s_ in (1.0, -1.0))
        column = (fp - fm) / (2 * step[i])
        # central differences: truncation ~ step^2, rounding ~ 1e-16 |F| / step; 1e-5 of the column's size
        assert np.abs(J[:, i] - column).max() < 1e-5 * np.abs(column).max() + 1e-9, i
    dense = np.linalg.solve(J, -r)
    assert np.abs(newton_step(parts, r) - dense).max() < 1e-9 * np.abs(dense).max()


def test_sections_are_derived_as_the_package_rod_derives_them_and_rod_overrides_win():
    assert np.allclose(dr.section_stiffness(ROBOT), section_table(ROBOT), rtol=1e-12, atol=0)
    robot = ROBOT.with_segment_changes(2, rod=RodSection(1e-3, 2e-3, 3e3, 4e3))
    assert dr.section_stiffness(robot)[2].tolist() == [1e-3, 2e-3, 3e3, 4e3]
    assert np.allclose(dr.section_stiffness(robot)[:2], section_table(ROBOT)[:2], rtol=1e-12, atol=0)


def test_bad_input_is_named_and_never_nan():
    with pytest.raises(ValueError, match="tau"):
        dr.forward(ROBOT, np.zeros(5))
    with pytest.raises(ValueError, match="elements"):
        dr.forward(ROBOT, np.zeros(9), elements=0)
    with pytest.raises(ValueError, match="friction_coefficient"):
        dr.forward(ROBOT.replace(friction_coefficient=0.05), np.zeros(9))
    sol = dr.forward(ROBOT, np.array([[np.nan] + [0.0] * 8, [0.0] * 9]), elements=4)
    assert sol.converged.tolist() == [False, True] and "not finite" in sol.reason[0]
    assert np.isfinite(sol.q).all() and np.isfinite(sol.disk_rotations).all()
    assert np.abs(sol.tip_position[1] - [0, 0, ROBOT.lengths.sum()]).max() < 1e-12
    # a load far beyond the robot's range (5.9 N at the tip, more than 100 rad/m of bending) is reported
    tau = np.array([0.64, -18.48, 20.75, -0.23, 0.48, -1.79, -2.23, 0.36, 1.8])
    far = dr.forward(ROBOT, tau, [-5.263, -0.498, -2.838, -1.42e-2, 2.58e-3, -5.69e-3], elements=8)
    assert np.isfinite(far.strains).all() and np.isfinite(far.residual).all() and np.isfinite(far.q).all()
    if far.converged[0]:    # a solver that reaches it must meet its tolerance
        assert far.residual[0] < FLOOR and far.reason[0] == ""
    else:                   # measured: "continuation at 0.25 of the load: line search failed"
        assert far.reason[0] and np.all(far.q == 0.0) and np.all(far.wrench == 0.0)


def test_imports_nothing_of_the_package_mechanics():
    """The discrete rod is independent code: it imports core (the description), numpy, scipy, the standard
    library and itself, never models/, estimation/ or any other part of the package."""
    allowed_third_party = {"numpy", "scipy", "__future__", "math", "dataclasses", "typing"}
    bad = []
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                names = ["." * node.level + (node.module or "")]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name.startswith("."):
                    continue  # relative: inside sim/discrete_rod
                top = name.split(".")[0]
                inside = name.startswith("contwrench_ros.core.") or name.startswith("contwrench_ros.sim.discrete_rod")
                if (top == "contwrench_ros" and not inside) or (top != "contwrench_ros"
                                                                and top not in allowed_third_party):
                    bad.append(f"{path.name}: {name}")
    assert not bad, bad
    assert len(list(PACKAGE.glob("*.py"))) >= 4


# ------------------------------------------------------------------ the lab hook (sim/rod_lab.py)

NOMINAL = ROBOT.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in ROBOT.segments))


def test_lab_recordings_from_the_discrete_physics_hold_the_joints_and_match_the_rod():
    effects = dataclasses.replace(NO_EFFECTS, physics="discrete", discrete_elements=16, bias_std=0.03)
    truth, cells, _ = rod_lab_truth(NOMINAL, effects, seed=1)
    rec = rod_lab_recording(truth, cells, poses=2, samples_per_pose=1, loaded=True, effects=effects, seed=4)
    assert np.allclose(rec.tau, rec.tau_true / cells.gain + cells.bias, rtol=0, atol=1e-12)
    # held joints: the loaded discrete rod at tau_true has the recorded q, the unloaded one at tau0 too
    loaded = dr.forward(truth, rec.tau_true, rec.wrench, elements=16)
    assert np.abs(loaded.q - rec.q).max() < 1e-10
    # the same seed through the package rod: the same draws (a pose whose package-rod hold does not
    # converge is replaced by the next draw there), the same physics to the discretization error
    rod = rod_lab_poses(truth, poses=2, loaded=True, seed=4)
    same = np.flatnonzero((rod.wrench == rec.wrench).all(axis=1))
    assert same.size >= 1
    coarse = rod_lab_poses(truth, poses=2, loaded=True, seed=4, physics="discrete", elements=8)
    predicted = np.abs(rec.tau_true - coarse.tau)[same].max() / 3.0
    assert np.abs(rec.tau_true - rod.tau)[same].max() < 1.1 * predicted
    assert np.abs(rec.q - rod.q)[same].max() < 1.1 * np.abs(rec.q - coarse.q)[same].max() / 3.0 + 1e-10


def test_the_discrete_physics_refuses_friction_and_unknown_physics():
    with pytest.raises(ValueError, match="physics: 'discrete' models no friction"):
        RodLabEffects(physics="discrete", friction_coefficient=0.08)
    with pytest.raises(ValueError, match="physics: expected one of rod, discrete"):
        RodLabEffects(physics="ode")
    truth, _, _ = rod_lab_truth(NOMINAL, NO_EFFECTS, seed=1)
    with pytest.raises(ValueError, match="no friction"):
        rod_lab_poses(truth.replace(friction_coefficient=0.1), poses=1, physics="discrete")
