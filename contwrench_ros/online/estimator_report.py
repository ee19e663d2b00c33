"""The ``wrench_estimator`` node's diagnostics from plain numbers (no rclpy).

:func:`estimator_level` decides OK / WARN / ERROR / STALE (the
diagnostic_msgs/DiagnosticStatus level bytes); :func:`estimator_report`
gathers the level, the message and every value the node publishes on
``diagnostics`` (docs/wrench_estimator.md, *Diagnostics*) from its
:class:`~contwrench_ros.online.estimator_core.EstimatorCore`.
"""
from __future__ import annotations

from typing import Any, Mapping

# The levels of diagnostic_msgs/DiagnosticStatus (a byte each in rclpy).
OK, WARN, ERROR, STALE = b"\x00", b"\x01", b"\x02", b"\x03"
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def estimator_level(*, joint_forces_age: float | None, joint_forces_timeout: float,
                    needs_configuration: bool, configuration_age: float | None,
                    configuration_timeout: float, last_chi: float | None,
                    chi_warning_threshold: float, last_rank: int | None, full_rank: int,
                    new_rejections: int) -> tuple[int, str]:
    """(level, message) of the estimator's status; the first matching rule wins.

    STALE: no joint forces within ``joint_forces_timeout``. ERROR: the
    configuration is missing or stale while joint forces arrive. WARN: chi
    above the threshold, a rank-deficient J_nx^T, or inputs rejected since
    the previous report. OK otherwise.
    """
    if joint_forces_age is None:
        return STALE, "no joint forces received yet"
    if joint_forces_age > joint_forces_timeout:
        return STALE, f"no joint forces for {joint_forces_age:.3g} s"
    if needs_configuration:
        if configuration_age is None:
            return ERROR, "no configuration received: no wrench published"
        if configuration_age > configuration_timeout:
            return (ERROR,
                    f"configuration stale ({configuration_age:.3g} s old): no wrench published")
    if last_chi is not None and last_chi > chi_warning_threshold:
        return (WARN,
                f"performance index chi {last_chi:.3g} above {chi_warning_threshold:g}")
    if last_rank is not None and last_rank < full_rank:
        return (WARN,
                f"J_nx^T rank {last_rank} < {full_rank} (singular configuration): "
                "wrench from the prior in the null space")
    if new_rejections:
        return WARN, f"{new_rejections} inputs rejected since last report"
    return OK, "estimating"


def estimator_report(core, now: int, extra: Mapping[str, Any]) -> tuple[bytes, str, dict[str, Any]]:
    """(level, message, values) of the estimator's status at node time ``now``.

    ``core`` is the node's :class:`~contwrench_ros.online.estimator_core.EstimatorCore`;
    ``extra`` holds the values of the node's publishers (markers, covariance, rod),
    inserted after the core's counts. Reading resets the rates and duration statistics.
    """
    s, m = core.settings, core.meters
    jf_age = m.joint_forces.age(now)
    config_age = None if s.from_joint_positions else core.pairing.configuration_age(now)
    new_rejections = core.rejections.total - core.rejected_at_last_report
    core.rejected_at_last_report = core.rejections.total
    full_rank = min(6, core.robot.n_config)
    level, message = estimator_level(
        joint_forces_age=jf_age, joint_forces_timeout=s.joint_forces_timeout,
        needs_configuration=not s.from_joint_positions, configuration_age=config_age,
        configuration_timeout=s.configuration_timeout, last_chi=core.last_chi,
        chi_warning_threshold=s.chi_warning_threshold, last_rank=core.last_rank,
        full_rank=full_rank, new_rejections=new_rejections)
    count, needed = core.tare.progress
    mean_us, max_us = m.callback_time.read()
    age_mean_us, age_max_us = m.output_age.read()
    values: dict[str, Any] = {
        'level': LEVEL_NAMES[level],
        'joint_forces_received': m.joint_forces.total,
        'configurations_received': m.configurations.total,
        'joint_forces_rate_hz': m.joint_forces.rate(now),
        'configuration_rate_hz': m.configurations.rate(now),
        'wrench_rate_hz': m.wrenches.rate(now),
        'joint_forces_age_s': jf_age,
        'configuration_age_s': config_age,
        'configuration_source': s.configuration_source,
        'rank': core.last_rank,
        'full_rank': full_rank,
        'chi': core.last_chi,
        'cond': core.last_cond,
        'residual': core.last_residual,
        'published': core.published,
        'time_jumps': core.pairing.time_jumps,
        'tare': f'collecting {count}/{needed}' if needed else 'idle',
        'tare_offset': ' '.join(f'{v:.6g}' for v in core.tare.offset),
        'rejected_total': core.rejections.total,
        'markers_paused': core.markers_paused,
        'joint_forces_input_rate_hz': core.input_rate_hz,
        **extra,
        'joint_forces_callback_mean_us': mean_us,
        'joint_forces_callback_max_us': max_us,
    }
    if core.robot.friction_coefficient > 0.0:  # issue 28: friction matters
        values['friction_coefficient'] = core.robot.friction_coefficient
        values['sliding_unknown'] = core.sliding_unknown  # samples with a backbone of unknown direction
        if core.friction_note:
            values['friction'] = core.friction_note  # this model ignores it
    for reason, n in core.rejections.items():
        values[f'rejected/{reason}'] = n
    values['max_output_age_s'] = s.max_age_ns / 1e9
    values['skipped_total'] = core.skips.total
    for reason in ('backlog', 'behind', 'expired'):
        values[f'skipped/{reason}'] = core.skips[reason]
    values['configurations_skipped'] = core.configurations_skipped
    values['batched_estimates'] = core.batched_estimates
    values['sample_cost_us'] = core.sample_cost.single_ns / 1e3
    values['batched_sample_cost_us'] = core.sample_cost.batched_ns / 1e3
    values['overloaded'] = core.load.overloaded
    values['overloads'] = core.load.overloads
    values['largest_batch'] = core.largest_batch
    values['output_age_mean_us'] = age_mean_us
    values['output_age_max_us'] = age_max_us
    return level, message, values
