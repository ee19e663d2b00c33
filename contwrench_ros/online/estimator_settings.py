"""The ``wrench_estimator`` node's parameters checked and converted, without rclpy.

:func:`estimator_settings` turns the values declared from
:mod:`contwrench_ros.online.estimator_parameters` into an
:class:`EstimatorSettings`, or raises ValueError naming the parameter (the
node then stops with exit code 2).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from contwrench_ros.core.robot import Robot
from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.estimation.priors import PRIORS
from contwrench_ros.models import require_capability
from contwrench_ros.online.estimator_parameters import CONFIGURATION_SOURCES, OUTPUT_AGE_REFERENCES



def vector_parameter(value, size: int, name: str) -> np.ndarray:
    """``value`` as ``size`` finite floats; ValueError naming ``name`` otherwise."""
    arr = np.asarray(list(value), dtype=float)
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise ValueError(f'{name}: expected {size} finite numbers, got {list(value)}')
    return arr


@dataclass
class EstimatorSettings:
    """What the estimator's input loop works with (times in integer ns)."""

    frame_id: str
    prior: str
    direction: np.ndarray
    tool_offset: np.ndarray | None  # None: the end disk
    rcond: float
    max_chi: float
    joint_names: list[str]
    configuration_names: list[str]
    configuration_source: str
    from_joint_positions: bool
    rod_from_q: bool  # the rod fits its own q(tau, W) to the joint positions (issue 27)
    tare_samples: int
    max_force: float
    max_torque: float
    chi_warning_threshold: float
    filter_cutoff: float
    joint_forces_timeout: float
    configuration_timeout: float
    max_time_difference: float
    time_jump_threshold: float
    max_age_ns: int
    age_from_stamp: bool
    hold_ns: int
    marker_max_input_rate: float
    diagnostics_period: float
    sliding_threshold: float = 2e-5  # m: the encoder's dead band (estimation/sliding.py)
    sliding_path_threshold: float = 1e-5  # m: a path change beyond this turns a backbone's sliding direction

    @property
    def estimate_options(self) -> dict[str, Any]:
        """Keyword arguments of ``estimate_wrench`` (prior, tool offset, direction, rcond, max_chi)."""
        return dict(prior=self.prior, tool_offset=self.tool_offset, direction=self.direction,
                    rcond=self.rcond, max_chi=self.max_chi)


def _choice(p: Mapping[str, Any], name: str, choices, what: str = '') -> str:
    value = p[name]
    if value not in choices:
        raise ValueError(f"{name}: {what}{value!r}; choose one of {', '.join(choices)}")
    return value


def estimator_settings(p: Mapping[str, Any], robot: Robot) -> EstimatorSettings:
    """Check the declared parameter values ``p`` against ``robot``; ValueError naming the bad one."""
    prior = _choice(p, 'prior', PRIORS, 'unknown prior ')
    _choice(p, 'output_age_reference', OUTPUT_AGE_REFERENCES)
    source = _choice(p, 'configuration_source', CONFIGURATION_SOURCES)
    tool = vector_parameter(p['tool_offset'], 3, 'tool_offset')
    direction = vector_parameter(p['force_direction'], 3, 'force_direction')
    if prior == 'direction' and not np.linalg.norm(direction) > 0:
        raise ValueError('force_direction: must be nonzero for prior direction')
    if len(p['joint_names']) != robot.n_joints:
        raise ValueError(f"joint_names: {len(p['joint_names'])} names, the robot has "
                         f'{robot.n_joints} backbones')
    if len(p['configuration_names']) != robot.n_config:
        raise ValueError(f"configuration_names: {len(p['configuration_names'])} names, "
                         f'the robot has {robot.n_config} configuration variables')
    from_joint_positions = source == 'joint_positions'
    # the rod fits its own q(tau, W) to the joint positions (issue 27); another model maps q to psi
    rod_from_q = from_joint_positions and robot.model == 'cosserat'
    if from_joint_positions and not rod_from_q:
        require_capability(robot.model, 'configuration', 'configuration_source: joint_positions')
    return EstimatorSettings(
        frame_id=p['frame_id'], prior=prior, direction=direction,
        tool_offset=None if not tool.any() else tool, rcond=p['rcond'], max_chi=p['max_chi'],
        joint_names=list(p['joint_names']), configuration_names=list(p['configuration_names']),
        configuration_source=source, from_joint_positions=from_joint_positions, rod_from_q=rod_from_q,
        tare_samples=p['tare_samples'], max_force=p['max_wrench_force'],
        max_torque=p['max_wrench_torque'], chi_warning_threshold=p['chi_warning_threshold'],
        filter_cutoff=p['filter_cutoff'], joint_forces_timeout=p['joint_forces_timeout'],
        configuration_timeout=p['configuration_timeout'],
        max_time_difference=p['max_time_difference'], time_jump_threshold=p['time_jump_threshold'],
        max_age_ns=int(round(p['max_output_age'] * NS_PER_S)),
        age_from_stamp=p['output_age_reference'] == 'stamp',
        hold_ns=int(p['max_time_difference'] * 1e9),
        marker_max_input_rate=p['marker_max_input_rate'],
        diagnostics_period=p['diagnostics_period'], sliding_threshold=p['sliding_threshold'],
        sliding_path_threshold=p['sliding_path_threshold'])
