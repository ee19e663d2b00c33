"""The one-sample float path of (15) against the component path it mirrors."""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.models.constant_curvature.model import _system_components
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.core.robot import load_preset, simple_robot
from contwrench_ros.models.constant_curvature._one_sample import system_one


def _poses(rng, n, count):
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(-0.3, 2.5, (count, n))
    psi[:, 0::2][::7] = THETA_0 - rng.uniform(-0.04, 0.04, (len(psi[::7]), n))  # series branch
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (count, n))
    psi[::11, 0] = THETA_0  # straight
    return psi


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("nested", [False, True])
def test_float_system_equals_component_path_bit_for_bit(n, nested):
    rng = np.random.default_rng(n + 10 * nested)
    lengths = [0.05, 0.04, 0.03, 0.02][:n]
    robot = simple_robot(lengths, kappas=[1.07] * n, theta_cs=[0.12] * n).replace(nested_backbone_energy=nested)
    for k, (psi, tau) in enumerate(zip(_poses(rng, n, 60), rng.normal(0.0, 3.0, (60, 3 * n)))):
        tool = None if k % 3 == 0 else rng.normal(0.0, 0.01, 3).tolist()
        p, t = psi.tolist(), tau.tolist()
        assert system_one(robot, p, t, tool) == _system_components(robot, p, t, tool, vector=False)


def test_table2_preset_and_gravity_fallback():
    rng = np.random.default_rng(3)
    robot = load_preset()
    p, t = _poses(rng, 3, 1)[0].tolist(), rng.normal(0.0, 1.0, 9).tolist()
    assert system_one(robot, p, t) == _system_components(robot, p, t, None, vector=False)
    heavy = simple_robot([0.05, 0.04, 0.03], mass_per_length=0.01, gravity=(0.0, 0.0, -9.81))
    assert heavy.has_gravity and system_one(heavy, p, t) is None
