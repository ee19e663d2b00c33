"""Reading recordings for the commands: bag topics as arrays in the robot's order, paired by stamp.

Shared by ``contwrench process``, ``palpation`` and ``calibrate``.  Errors are
:class:`~contwrench_ros.cli.CommandError` naming the bag and topic.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from contwrench_ros.cli import CommandError

__all__ = ["bag_columns", "BagSamples", "load_bag_samples"]


def bag_columns(series, field: str, names: list[str], what: str) -> np.ndarray:
    """``series.<field>`` with columns in ``names`` order; CommandError when impossible."""
    from contwrench_ros.io.bags import reorder

    values = getattr(series, field)
    if values is None:
        raise CommandError(f"{what}: has no '{field}' values")
    if not series.names:
        if values.shape[1] != len(names):
            raise CommandError(f"{what}: '{field}' has {values.shape[1]} values without names, "
                               f"the robot needs {len(names)}")
        return values
    try:
        return values[:, reorder(series.names, names)]
    except ValueError as exc:
        raise CommandError(f"{what}: {exc}") from None



@dataclass(eq=False)
class BagSamples:
    """Joint-force samples of a bag paired with configurations (and truth wrenches, if any)."""

    stamp_ns: np.ndarray
    psi: np.ndarray
    tau: np.ndarray
    wrench_truth: np.ndarray | None
    read: int
    rejected: Counter
    q: np.ndarray | None = None   # joint values of /joint_forces (position), when every message has them


def load_bag_samples(bag: str, robot, *, max_time_difference: float = 0.005,
                     need_truth: bool = False) -> BagSamples:
    """Read /joint_forces, /configuration (and /wrench_truth) and pair them by stamp.

    Counts every joint-force message that cannot be used, by reason, so that
    ``read == used + sum(rejected)``.
    """
    from contwrench_ros.io.bags import BagError, read_bag
    from contwrench_ros.online.pairing import pair_nearest

    topics = ["/joint_forces", "/configuration"] + (["/wrench_truth"] if need_truth else [])
    try:
        data = read_bag(bag, topics=topics, require=topics)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    rejected: Counter = Counter()
    for item in data.rejected:
        if item.topic == "/joint_forces":
            rejected[f"bag: {item.reason}"] += 1
    jf, cfg = data.joint_forces, data.configuration
    read = len(jf) + sum(rejected.values())
    if len(jf) == 0 or len(cfg) == 0:
        raise CommandError(f"{bag}: /joint_forces or /configuration holds no usable message")
    tau = bag_columns(jf, "effort", robot.joint_names, f"{bag}: /joint_forces")
    psi_all = bag_columns(cfg, "position", robot.configuration_names, f"{bag}: /configuration")
    max_ns = int(round(max_time_difference * 1e9))
    index, found = pair_nearest(jf.stamp_ns, cfg.stamp_ns, max_ns)
    rejected["no configuration within max_time_difference"] += int((~found).sum())
    keep = found.copy()
    truth = None
    if need_truth:
        wt = data.wrench_truth
        if wt is None or len(wt) == 0:
            raise CommandError(f"{bag}: /wrench_truth holds no usable message")
        w_index, w_found = pair_nearest(jf.stamp_ns, wt.stamp_ns, max_ns)
        rejected["no /wrench_truth within max_time_difference"] += int((found & ~w_found).sum())
        keep &= w_found
        truth = np.concatenate([wt.force, wt.torque], axis=1)[w_index][keep]
    order = np.argsort(jf.stamp_ns[keep], kind="stable")
    out_truth = None if truth is None else truth[order]
    q = None
    if jf.position is not None and np.asarray(jf.position).shape == tau.shape:
        q = bag_columns(jf, "position", robot.joint_names, f"{bag}: /joint_forces")[keep][order]
    return BagSamples(jf.stamp_ns[keep][order], psi_all[index][keep][order], tau[keep][order], out_truth,
                      read, rejected, q)
