"""Damped-least-squares IK on tool position + probe direction."""
import numpy as np

from contwrench_ros.models.constant_curvature.inverse_kinematics import canonical_configuration, solve_ik
from contwrench_ros.models.constant_curvature.kinematics import forward_kinematics
from contwrench_ros.core.robot import load_preset

PROBE = [0.0, 0.0, 0.025]


def _random_poses(rng, count):
    psi = np.empty((count, 6))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(0.1, 1.2, (count, 3))
    psi[:, 1::2] = rng.uniform(-3.0, 3.0, (count, 3))
    return psi


def test_reaches_poses_of_the_robot():
    robot = load_preset()
    psi = _random_poses(np.random.default_rng(3), 60)
    p, R = forward_kinematics(robot, psi, PROBE)
    res = solve_ik(robot, p, R[:, :, 2], tool_offset=PROBE)
    assert res.converged.mean() >= 0.95
    ok = res.converged
    p2, R2 = forward_kinematics(robot, res.psi[ok], PROBE)
    assert np.abs(p2 - p[ok]).max() < 1e-6
    assert np.all(np.einsum("ni,ni->n", R2[:, :, 2], R[ok, :, 2]) > 1 - 1e-9)


def test_position_only():
    robot = load_preset()
    res = solve_ik(robot, [[0.02, -0.01, 0.10]])
    p, _ = forward_kinematics(robot, res.psi)
    assert res.converged[0] and np.linalg.norm(p[0] - [0.02, -0.01, 0.10]) < 1e-6


def test_unreachable_target_is_reported():
    res = solve_ik(load_preset(), [[0.0, 0.0, 0.5]], [[0.0, 0.0, 1.0]], tool_offset=PROBE, restarts=1)
    assert not res.converged[0] and res.position_error[0] > 0.3


def test_canonical_configuration_keeps_the_shape():
    robot = load_preset()
    psi = np.array([[np.pi / 2 + 0.3, 0.4, 1.0, -2.0, np.pi / 2 + 0.1, 3.5]])
    c = canonical_configuration(psi)
    assert np.all(np.pi / 2 - c[:, 0::2] >= 0) and np.all(np.abs(c[:, 1::2]) <= np.pi)
    pa, Ra = forward_kinematics(robot, psi)
    pb, Rb = forward_kinematics(robot, c)
    assert np.allclose(pa, pb, atol=1e-12) and np.allclose(Ra, Rb, atol=1e-12)
