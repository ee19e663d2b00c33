"""``contwrench index``: the performance index chi (23) of one configuration.

``chi = || (J_nx^T)^+ J_nq^T ||_F`` in SI units (smaller senses better); it
bounds the wrench error caused by joint-force error, ``||dW|| <= chi ||d tau||``.
Prints chi as one number, or with ``--json`` an object
``{"chi": x, "rank": k, "cond": c}`` (rank and condition number of J_nx^T).
"""
from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, parse_vector
from contwrench_ros.commands.estimate import add_model_arguments, model_options

NAME = "index"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench index``."""
    p = subparsers.add_parser(
        NAME,
        help="print the performance index chi (23) of a configuration",
        description="Print the performance index chi = ||(J_nx^T)^+ J_nq^T||_F (Xu & Simaan 2010, "
                    "eq. (23), SI units; smaller senses better) of the configuration --psi.",
    )
    add_robot_argument(p)
    p.add_argument("--psi", metavar="A,B,...", required=True,
                   help="configuration [theta_1L, delta_1, theta_2L, delta_2, ...] in rad "
                        "(theta = pi/2 is straight); write --psi=-0.1,... if it starts with '-'")
    add_model_arguments(p)
    p.add_argument("--json", action="store_true", help="print {\"chi\", \"rank\", \"cond\"} as JSON")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Print chi (or the JSON object) for ``--psi``."""
    from contwrench_ros.estimation.estimator import check_samples, estimate_wrench, performance_index

    options = model_options(args)
    robot = load_robot_argument(args)
    psi = np.array(parse_vector(args.psi, robot.n_config,
                                f"--psi (a {robot.n_segments}-segment robot: "
                                f"{', '.join(robot.configuration_names)})"))
    reason = check_samples(robot, psi[None, :])[0]
    if reason:
        raise CommandError(f"--psi: {reason}")
    chi = float(performance_index(robot, psi, **options))
    if not math.isfinite(chi):
        raise CommandError("--psi: the performance index is not finite at this configuration", 1)
    if args.json:
        est = estimate_wrench(robot, psi, np.zeros(robot.n_joints), **options)
        print(json.dumps({"chi": chi, "rank": int(est.rank), "cond": float(est.cond)}))
    else:
        print(repr(chi))
    return 0
