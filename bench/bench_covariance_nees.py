#!/usr/bin/env python3
"""Consistency of the reported wrench covariance: Monte-Carlo NEES on poses of the Table II robot.

Data: for each of ``--poses`` random bent poses (bending angles 0.3 to 1.2
rad, either sign, any direction) a random tip wrench (force 0.2 N, moment
5 mN m per component, 1-sigma) and the joint forces that hold it
(constant-curvature forward statics (13), 1 N preload); Gaussian noise of
known std is added to tau (per load cell, 0.02 to 0.1 N) and, in the other
cases, to tau (``--joint-force-std``, default 0.005 N, and a fifth of it) and
psi (``--configuration-std``, default 5e-4 rad per entry, and twice it): the
configuration part then dominates P (2 to 200 times the joint-force part).  The
constant-curvature estimator then estimates from the noisy inputs and
reports its covariance P; NEES = e^T P^-1 e with e the estimate minus the
wrench that made the data.  The same model makes and estimates the data:
this checks the propagation of noise (a consistent P gives NEES ~
chi-square(6): mean 6, 95 % of the samples below 12.59), not the model's
accuracy.  Poses where J_nx^T is singular (rank 5: about 0.1 % of them)
are counted apart: there the estimate is the minimum-norm part of the
wrench, and its covariance is judged on rank-deficient robots in
``test/estimation/test_covariance_nees.py``.

Run: ``python bench/bench_covariance_nees.py [--poses 1500] [--joint-force-std 0.005]
[--configuration-std 5e-4] [--seed 15]``.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy.stats import chi2

from contwrench_ros.estimation.covariance import estimate_with_covariance, nees
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench


def draws(robot, count: int, rng: np.random.Generator):
    """Poses psi (count, 2n), true wrenches (count, 6) and noise-free joint forces (count, 3n)."""
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.3, 1.2, size=(count, n)) * rng.choice([-1.0, 1.0], size=(count, n))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    wrench = rng.normal(size=(count, 6)) * [0.2, 0.2, 0.2, 0.005, 0.005, 0.005]
    return psi, wrench, joint_forces_for_wrench(robot, psi, wrench, preload=1.0)


def run_case(robot, psi, wrench, tau, tau_std, psi_std, rng):
    """NEES (count,) and its dof for one noise case (psi_std 0: joint-force noise only)."""
    tau_meas = tau + rng.normal(size=tau.shape) * tau_std
    psi_meas = psi + rng.normal(size=psi.shape) * psi_std
    est, cov = estimate_with_covariance(robot, psi_meas, tau_meas, joint_force_std=tau_std,
                                        configuration_std=psi_std if psi_std else None)
    ok = est.valid & cov.valid
    value, dof = nees(est.wrench[ok] - wrench[ok], cov.covariance[ok])
    full = dof == 6  # a singular pose (rank 5) estimates the min-norm part only: judged apart
    return value[full], dof[full], int((~ok).sum()) + int((~full).sum())


def summary(value: np.ndarray, dof: np.ndarray) -> tuple[float, float]:
    return float(value.mean()), float(np.mean(value <= chi2.ppf(0.95, dof)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=1500)
    parser.add_argument("--configuration-std", type=float, default=5e-4, help="rad, per psi entry")
    parser.add_argument("--joint-force-std", type=float, default=0.005,
                        help="N, per load cell, with configuration noise (small: the configuration part dominates)")
    parser.add_argument("--seed", type=int, default=15)
    args = parser.parse_args(argv)
    robot = load_preset()
    rng = np.random.default_rng(args.seed)
    psi, wrench, tau = draws(robot, args.poses, rng)
    tau_std = np.linspace(0.02, 0.1, robot.n_joints)
    print(f"NEES of the reported covariance, Table II robot, {args.poses} poses "
          f"(data and estimate: constant curvature; tau std {tau_std[0]:g}..{tau_std[-1]:g} N)")
    cases = [("joint-force noise only", tau_std, 0.0)]
    cases += [(f"joint-force {t:g} N + configuration noise {s:g} rad", t, s)
              for t, s in ((args.joint_force_std, args.configuration_std),
                           (args.joint_force_std, 2 * args.configuration_std),
                           (args.joint_force_std / 5, args.configuration_std))]
    for label, t, s in cases:
        value, dof, dropped = run_case(robot, psi, wrench, tau, t, s, rng)
        mean, inside = summary(value, dof)
        print(f"  {label}: mean NEES {mean:.3f} (chi-square(6): 6), inside the 95 % bound {inside * 100:.1f} %"
              f" ({dropped} samples singular or without covariance)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
