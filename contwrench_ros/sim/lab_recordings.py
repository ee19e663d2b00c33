"""Recordings as a lab makes them, for testing calibration and palpation (simulation floor).

The scenarios of :mod:`contwrench_ros.sim.scenarios` are made by the same model
and parameters that then estimate.  A lab's recordings differ in ways that
matter to the research tools, and this module makes such recordings from a
*truth robot that is not the one being fitted or used*:

Calibration (:func:`lab_truth`, :func:`lab_calibration_recording`)
    The truth robot is the nominal description with its own corrections
    kappa_t (25) uniform in ``kappa_range`` and theta_tc in ``theta_c_range``;
    every load cell has its own bias (Gaussian, ``bias_std``, tens of mN);
    the actuation's internal preload is a common-mode force per segment
    that changes from pose to pose (uniform in +-``preload_max`` N, not
    controlled); noise is Gaussian (``noise_std``, a few mN).  A pose is held
    while ``samples_per_pose`` samples are recorded (the same preload for
    all of them).  Unloaded recordings have a zero wrench; loaded ones a
    known force at the probe tip (a weight on a string in a random
    direction), the truth written as /wrench_truth about the end disk.

Palpation (:func:`lab_palpation_recording`)
    Three forms of the same raster over a phantom: ``"approach"`` (move,
    press along the normal, hold, release: what the scenario of
    :mod:`contwrench_ros.research.palpation` makes), ``"pressed"`` (only the pressed
    samples are kept, ``samples_per_point`` per point, back to back, so the
    force never drops between points) and ``"sliding"`` (the probe stays
    pressed at ``depth`` while it slides along the raster rows, a sample
    every ``step`` metres).  The phantom is passed in (any object with the
    :class:`~contwrench_ros.research.palpation.Phantom` surface methods), so this
    module imports nothing from the research modules.

Every function returns a :class:`~contwrench_ros.sim.scenarios.ScenarioSamples`
(:func:`~contwrench_ros.sim.simulation.scenario_series` turns it into bag series).
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from contwrench_ros.models.constant_curvature.kinematics import evaluate
from contwrench_ros.core.robot import Robot
from contwrench_ros.sim.simulation import scenario_series
from contwrench_ros.sim.scenarios import PROBE_OFFSET, LoadCellModel, ScenarioError, ScenarioSamples, probe_tip_wrench, \
    samples_from_truth

__all__ = ["lab_truth", "lab_calibration_recording", "lab_palpation_recording", "PALPATION_FORMS"]

PALPATION_FORMS = ("approach", "pressed", "sliding")
START_NS = 1_700_000_000_000_000_000  # the written sets' first stamp


def lab_truth(nominal: Robot, seed: int = 0, *, kappa_range: tuple[float, float] = (1.03, 1.15),
              theta_c_range: tuple[float, float] = (0.05, 0.25), bias_std: float = 0.03,
              stiffness_scale: float = 1.0) -> tuple[Robot, np.ndarray]:
    """A truth robot (nominal with drawn kappa_t, theta_tc) and its load-cell biases (3n,) [N].

    ``stiffness_scale`` multiplies every backbone's bending stiffness of the
    truth (1: the nominal stiffness is right).  The truth robot's own
    ``load_cell_offsets`` are zero; the biases are a load-cell property.
    """
    rng = np.random.default_rng(seed)
    n = nominal.n_segments
    kappa = rng.uniform(*kappa_range, n)
    theta_c = rng.uniform(*theta_c_range, n)
    segments = []
    for t, seg in enumerate(nominal.segments):
        changes = dict(kappa=float(kappa[t]), theta_c=float(theta_c[t]))
        if stiffness_scale != 1.0:
            changes["primary"] = dataclasses.replace(
                seg.primary, bending_stiffness=seg.primary.bending_stiffness * stiffness_scale)
            changes["secondary"] = dataclasses.replace(
                seg.secondary, bending_stiffness=seg.secondary.bending_stiffness * stiffness_scale)
        segments.append(dataclasses.replace(seg, **changes))
    truth = nominal.replace(name=nominal.name + "_lab_truth", segments=tuple(segments),
                            load_cell_offsets=np.zeros(3 * n))
    return truth, rng.normal(0.0, bias_std, 3 * n)


def _random_poses(rng: np.random.Generator, count: int, n: int, bending_range) -> np.ndarray:
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(*bending_range, size=(count, n))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    return psi


def lab_calibration_recording(truth: Robot, bias: Sequence[float], *, poses: int = 60, samples_per_pose: int = 5,
                              loaded: bool = False, noise_std: float = 0.003, preload_max: float = 1.0,
                              force_range: tuple[float, float] = (0.1, 0.5), resolution: float = 0.0,
                              bending_range: tuple[float, float] = (0.2, 1.2), rate: float = 10.0,
                              probe_offset: Sequence[float] = PROBE_OFFSET, seed: int = 0) -> ScenarioSamples:
    """Static poses held for ``samples_per_pose`` samples each, measured by biased noisy load cells.

    Preload: per pose and segment uniform in +-``preload_max`` [N] on each of
    the segment's backbones.  ``loaded``: a force of magnitude uniform in
    ``force_range`` [N], random direction, at ``probe_offset`` (end-disk
    frame); the truth wrench is about the end disk.  Samples are ``1/rate``
    s apart.
    """
    if poses < 1 or samples_per_pose < 1:
        raise ScenarioError(f"poses, samples_per_pose: need >= 1, got {poses}, {samples_per_pose}")
    rng = np.random.default_rng(seed)
    n = truth.n_segments
    pose_psi = _random_poses(rng, poses, n, bending_range)
    preload = rng.uniform(-preload_max, preload_max, (poses, n))
    if loaded:
        d = rng.normal(size=(poses, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        force = d * rng.uniform(*force_range, (poses, 1))
        pose_wrench = probe_tip_wrench(truth, pose_psi, force, probe_offset=probe_offset)
    else:
        pose_wrench = np.zeros((poses, 6))
    rep = np.repeat(np.arange(poses), samples_per_pose)
    time = np.arange(rep.size) / rate
    cell = LoadCellModel(noise_std=noise_std, resolution=resolution, bias=tuple(np.asarray(bias, float)))
    return samples_from_truth("lab_calibration_" + ("loaded" if loaded else "unloaded"), truth, time,
                              pose_psi[rep], pose_wrench[rep], load_cell=cell, seed=seed + 1,
                              preload=preload[rep])


def _ik_chain(robot: Robot, points: np.ndarray, normals: np.ndarray, probe_offset) -> np.ndarray:
    """psi (M, 2n) with the probe tip at ``points`` along ``normals``, each solve started from the previous
    (so that neighbours share the IK branch)."""
    from contwrench_ros.models.constant_curvature.inverse_kinematics import solve_ik

    rows = []
    for k in range(points.shape[0]):
        res = solve_ik(robot, points[k:k + 1], normals[k:k + 1], tool_offset=probe_offset,
                       psi0=None if not rows else rows[-1])
        if not res.converged[0] and rows:
            res = solve_ik(robot, points[k:k + 1], normals[k:k + 1], tool_offset=probe_offset)
        if not res.converged[0]:
            raise ScenarioError(f"lab palpation: point {points[k, :2]} is out of reach with the probe "
                                f"along the normal")
        rows.append(res.psi)
    return np.concatenate(rows)


def _lifted(robot: Robot, points, normals, probe_offset, pressed: np.ndarray) -> np.ndarray:
    """Lifted keyframes solved from the pressed ones, so that pressing and lifting stay on one IK branch."""
    from contwrench_ros.models.constant_curvature.inverse_kinematics import solve_ik

    res = solve_ik(robot, points, normals, tool_offset=probe_offset, psi0=pressed)
    if not res.converged.all():
        raise ScenarioError(f"lab palpation: {int((~res.converged).sum())} lifted keyframes are out of reach")
    return res.psi


def _raster(phantom, grid: tuple[int, int], step: float | None) -> np.ndarray:
    """x, y (M, 2) of the raster; with ``step`` the rows are sampled every ``step`` m (boustrophedon)."""
    xy = phantom.scan_points(grid)
    if step is None:
        return xy
    nx, ny = grid
    rows = []
    for j in range(ny):
        a, b = xy[j * nx], xy[j * nx + nx - 1]
        count = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1) + 1
        rows.append(a + np.linspace(0.0, 1.0, count)[:, None] * (b - a))
    return np.concatenate(rows)


def lab_palpation_recording(robot: Robot, phantom, form: str = "pressed", *, grid: tuple[int, int] = (11, 9),
                            depth: float = 0.5e-3, samples_per_point: int = 1, step: float = 0.5e-3,
                            clearance: float = 2e-3, samples_per_phase: int = 5, noise_std: float = 0.005,
                            resolution: float = 0.0, rate: float = 200.0,
                            probe_offset: Sequence[float] = PROBE_OFFSET, seed: int = 0) -> ScenarioSamples:
    """A palpation recording of ``phantom`` in one of :data:`PALPATION_FORMS` (see the module docstring).

    ``robot`` makes the data (forward statics (13) of the tissue's reaction at
    the probe tip).  ``"approach"``: ``samples_per_phase`` samples in each of
    move / press / hold / release per raster point; ``"pressed"``:
    ``samples_per_point`` samples at each pressed point; ``"sliding"``: one
    sample every ``step`` [m] along the rows at ``depth``, the probe lifted
    to ``clearance`` and put down again between rows.
    """
    if form not in PALPATION_FORMS:
        raise ScenarioError(f"form: {form!r} is not one of {', '.join(PALPATION_FORMS)}")
    probe = np.asarray(probe_offset, float)
    xy = _raster(phantom, grid, step if form == "sliding" else None)
    z = phantom.surface_z(xy[:, 0], xy[:, 1])
    surface = np.column_stack([xy, z])
    normal = phantom.inward_normal(xy[:, 0], xy[:, 1])
    pressed = _ik_chain(robot, surface + depth * normal, normal, probe)
    if form == "pressed":
        psi = np.repeat(pressed, samples_per_point, axis=0)
    elif form == "sliding":
        nx, ny = grid
        row = np.repeat(np.arange(ny), [len(r) for r in np.array_split(np.arange(xy.shape[0]), ny)])
        lifted = _lifted(robot, surface - clearance * normal, normal, probe, pressed)
        parts = []
        for j in range(ny):
            idx = np.flatnonzero(row == j)
            a, b = idx[0], idx[-1]
            s = np.linspace(0.0, 1.0, samples_per_phase)[:, None]
            parts += [lifted[a] + s * (pressed[a] - lifted[a]), pressed[idx],
                      pressed[b] + s * (lifted[b] - pressed[b])]
        psi = np.concatenate(parts)
    else:  # approach, press, hold, release
        lifted = _lifted(robot, surface - clearance * normal, normal, probe, pressed)
        s = np.linspace(0.0, 1.0, samples_per_phase, endpoint=False)[:, None]
        ramp = s * s * (3.0 - 2.0 * s)
        parts = []
        for k in range(xy.shape[0]):
            prev = lifted[max(k - 1, 0)]
            parts += [prev + ramp * (lifted[k] - prev), lifted[k] + ramp * (pressed[k] - lifted[k]),
                      np.repeat(pressed[k:k + 1], samples_per_phase, axis=0),
                      pressed[k] + ramp * (lifted[k] - pressed[k])]
        psi = np.concatenate(parts)
    state = evaluate(robot, psi, probe)
    tip = state.reference_point
    pen = phantom.penetration(tip)
    force = -(phantom.stiffness(tip[:, 0], tip[:, 1]) * pen)[:, None] * phantom.inward_normal(tip[:, 0], tip[:, 1])
    wrench = probe_tip_wrench(robot, psi, force, probe_offset=probe)
    time = np.arange(psi.shape[0]) / rate
    cell = LoadCellModel(noise_std=noise_std, resolution=resolution)
    return samples_from_truth("lab_palpation_" + form, robot, time, psi, wrench, load_cell=cell, seed=seed)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m contwrench_ros.sim.lab_recordings calibration --out DIR``: write a lab-like calibration set.

    calibration: DIR/nominal.yaml (the robot given, kappa = 1 and theta_c = 0),
    DIR/truth.yaml (drawn corrections; its header lists the load-cell biases),
    DIR/unloaded (zero wrench, per-pose preload) and DIR/loaded (held-out
    poses with /wrench_truth).  (Palpation recordings need a phantom object:
    call :func:`lab_palpation_recording`.)

    rod: the same set made by the Cosserat rod (:mod:`contwrench_ros.sim.rod_lab`:
    secret modulus factors, nu 0.33, load-cell bias and gain, tracker and
    encoder noise, held joints): DIR/nominal.yaml (model cosserat), truth.yaml
    (rod sections, offsets = biases, gains), DIR/unloaded (``--poses`` poses
    of ``--samples-per-pose``) and DIR/loaded (``--loaded-poses``, held joints).

    rod_trajectory (issue 28): the rod with friction (mu 0.08) and actuation
    compliance besides (:data:`contwrench_ros.sim.rod_lab.LAB_EFFECTS`), as
    100 Hz trajectories (:mod:`contwrench_ros.sim.rod_trajectory`):
    DIR/unloaded moves back and forth through ``--poses`` targets,
    DIR/loaded through ``--loaded-poses`` poses held under loads;
    ``--hold-time`` s per hold.  truth.yaml carries mu and the compliance.
    ``contwrench calibrate DIR/unloaded --wrench zero --robot DIR/nominal.yaml
    --model cosserat --fit-friction --fit-compliance --out CAL.yaml`` and
    ``contwrench process DIR/loaded --robot CAL.yaml --configuration-source
    joint_positions --out OUT`` read them (``bench/accuracy_process.py``).
    An existing set is replaced only with ``--overwrite``.
    """
    import argparse
    from pathlib import Path

    from contwrench_ros.io.bags import write_bag
    from contwrench_ros.core.robot import load_preset, load_robot, save_robot

    p = argparse.ArgumentParser(prog="python -m contwrench_ros.sim.lab_recordings", description=main.__doc__)
    p.add_argument("kind", choices=("calibration", "rod", "rod_trajectory"))
    p.add_argument("--out", required=True, help="directory to create")
    p.add_argument("--robot", default=None, help="robot description (default: the Table II preset)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--poses", type=int, default=400, help="calibration: unloaded poses (default 400)")
    p.add_argument("--samples-per-pose", type=int, default=10, help="calibration: samples per pose (default 10)")
    p.add_argument("--loaded-poses", type=int, default=200, help="calibration: held-out loaded poses (default 200)")
    p.add_argument("--noise-std", type=float, default=0.003, help="load-cell noise [N] (default 0.003)")
    p.add_argument("--hold-time", type=float, default=0.1, help="rod_trajectory: hold length [s] (default 0.1)")
    p.add_argument("--overwrite", action="store_true", help="replace the files and bags of an existing set")
    args = p.parse_args(argv)
    out = Path(args.out)
    existing = [str(out / name) for name in ("nominal.yaml", "truth.yaml", "unloaded", "loaded")
                if (out / name).exists()]
    if existing and not args.overwrite:
        p.error(f"{', '.join(existing)}: exist already; not overwriting (pass --overwrite)")
    if args.kind == "rod_trajectory" and not (args.poses >= 1 and args.loaded_poses >= 1 and args.hold_time > 0):
        p.error(f"rod_trajectory: --poses and --loaded-poses >= 1 and --hold-time > 0 s, got {args.poses}, "
                f"{args.loaded_poses}, {args.hold_time}")
    out.mkdir(parents=True, exist_ok=True)
    base = load_preset() if args.robot is None else load_robot(args.robot)
    if args.kind in ("rod", "rod_trajectory"):
        try:
            return _write_rod_set(base, out, args)
        except ValueError as exc:  # a waypoint whose rod does not converge: another --seed
            p.error(f"{args.kind}: {exc} (try another --seed)")
    if args.kind == "calibration":
        nominal = base.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in base.segments),
                               load_cell_offsets=np.zeros(base.n_joints))
        truth, bias = lab_truth(nominal, args.seed)
        noise = args.noise_std
        save_robot(nominal, out / "nominal.yaml", header="Nominal robot of a lab calibration recording "
                   "(kappa = 1, theta_c = 0, no load-cell offsets).")
        save_robot(truth.replace(load_cell_offsets=bias), out / "truth.yaml",
                   header=f"Truth of the lab calibration recording (seed {args.seed}): drawn kappa and "
                          f"theta_c; load_cell_offsets = the load cells' biases. Not used by the fit.")
        cal = lab_calibration_recording(truth, bias, poses=args.poses, samples_per_pose=args.samples_per_pose,
                                        noise_std=noise, seed=args.seed)
        val = lab_calibration_recording(truth, bias, poses=args.loaded_poses, samples_per_pose=1, loaded=True,
                                        noise_std=noise, seed=args.seed + 100)
        write_bag(str(out / "unloaded"), scenario_series(cal, truth, START_NS), overwrite=args.overwrite)
        write_bag(str(out / "loaded"), scenario_series(val, truth, START_NS), overwrite=args.overwrite)
        print(f"wrote {out}/nominal.yaml, truth.yaml, unloaded ({len(cal)} samples, {args.poses} poses), "
              f"loaded ({len(val)} samples)")
    return 0


def _write_rod_set(base: Robot, out, args) -> int:
    """``rod``: the rod's unloaded sweep and held-out loaded poses (see :func:`main`)."""
    from contwrench_ros.io.bags import write_bag
    from contwrench_ros.core.robot import save_robot
    from contwrench_ros.sim.rod_lab import LAB_EFFECTS, RodLabEffects, effects_used, rod_lab_recording, rod_lab_truth
    from contwrench_ros.sim.rod_trajectory import rod_lab_trajectory

    nominal = base.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in base.segments),
                           load_cell_offsets=np.zeros(base.n_joints), load_cell_gains=None, model="cosserat")
    moving = args.kind == "rod_trajectory"
    effects = dataclasses.replace(LAB_EFFECTS if moving else RodLabEffects(), load_cell_noise=args.noise_std)
    truth, cells, factor = rod_lab_truth(nominal, effects, args.seed)
    save_robot(nominal, out / "nominal.yaml", header="Nominal robot of a rod lab recording (model cosserat).")
    save_robot(truth.replace(load_cell_offsets=cells.bias, load_cell_gains=cells.gain), out / "truth.yaml",
               header=f"Truth of the rod lab recording (seed {args.seed}): modulus factors "
                      f"{', '.join(f'{f:.4f}' for f in factor)}; effects {', '.join(effects_used(effects))}. "
                      f"Not used by the fit.")
    if moving:
        cal = rod_lab_trajectory(truth, cells, effects=effects, poses=args.poses, hold_time=args.hold_time,
                                 seed=args.seed + 1).samples
        val = rod_lab_trajectory(truth, cells, effects=effects, poses=args.loaded_poses, loaded=True,
                                 back_and_forth=False, hold_time=args.hold_time, seed=args.seed + 100).samples
    else:
        cal = rod_lab_recording(truth, cells, poses=args.poses, samples_per_pose=args.samples_per_pose,
                                effects=effects, seed=args.seed + 1)
        val = rod_lab_recording(truth, cells, poses=args.loaded_poses, samples_per_pose=1, loaded=True,
                                effects=effects, seed=args.seed + 100)
    write_bag(str(out / "unloaded"), scenario_series(cal, truth, START_NS), overwrite=args.overwrite)
    write_bag(str(out / "loaded"), scenario_series(val, truth, START_NS), overwrite=args.overwrite)
    print(f"wrote {out}/nominal.yaml, truth.yaml, unloaded ({len(cal)} samples, {args.poses} poses), "
          f"loaded ({len(val)} samples, held joints)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
