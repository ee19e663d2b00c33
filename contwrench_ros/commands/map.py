"""``contwrench map --out DIR``: the performance index chi (23) as design charts.

Writes, each as PNG plus the CSV behind it (Xu & Simaan 2010, Figs. 3, 4):

* ``chi_one_segment`` (Fig. 4(a)): chi over theta_1L and delta_1 for the
  first segment of ``--robot`` alone;
* ``chi_ratio`` (Fig. 4(b)): chi against theta_1L (delta_1 = 0) for several
  L_1/r ratios (pitch radius r of ``--robot``'s first segment, L_1 = ratio r);
* ``chi_palpation`` (Fig. 3): chi over the surface points of a 50 x 40 mm
  palpation scan of the default phantom (:class:`~contwrench_ros.research.palpation.Phantom`,
  placed at a distance scaled to the robot's length), with the probe tip on
  the surface and along its normal (IK; of ``--ik-solutions`` solutions per
  point the one with the smallest chi is kept).

Each chart is one vectorized ``performance_index`` call over its grid.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector

NAME = "map"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench map``."""
    p = subparsers.add_parser(
        NAME,
        help="performance-index charts (Figs. 3, 4): chi over configurations, L/r ratios, a palpation scan",
        description="Draw the performance index chi = ||(J_nx^T)^+ J_nq^T||_F (23) as design charts, each a "
                    "PNG with the CSV behind it: chi_one_segment (Fig. 4a, chi over theta_1L and delta_1 for "
                    "the first segment of --robot), chi_ratio (Fig. 4b, chi against theta_1L for several "
                    "L_1/r), chi_palpation (Fig. 3, chi over the probe-tip points of a 50 x 40 mm palpation "
                    "scan with the probe along the surface normal).",
    )
    add_robot_argument(p)
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--ratios", default="5,10,15,20,30", metavar="R1,R2,...",
                   help="L_1/r ratios of chi_ratio (default 5,10,15,20,30)")
    p.add_argument("--resolution", type=int, default=61,
                   help="grid points per axis of chi_one_segment and chi_ratio (default 61)")
    p.add_argument("--scan-grid", default="21,17", metavar="NX,NY",
                   help="points of the palpation scan along x and y (default 21,17)")
    p.add_argument("--probe-offset", default="0,0,0.025", metavar="X,Y,Z",
                   help="probe tip in the end-disk frame [m] (default the paper's 25 mm probe)")
    p.add_argument("--index-point", choices=("end_disk", "probe"), default="end_disk",
                   help="reference point of J_nx for chi_palpation (default end_disk, as (23))")
    p.add_argument("--length-unit", choices=("m", "mm"), default="m",
                   help="length unit in which chi is evaluated (default m, SI). chi is not unit-free: in "
                        "m the moment rows dominate a one-segment robot's J_1x and chi does not depend on "
                        "L_1/r; in mm the force rows dominate and the paper's Fig. 4(b) trend appears")
    p.add_argument("--ik-solutions", type=int, default=4, metavar="K",
                   help="IK solutions tried per scan point; the one with the smallest chi is kept "
                        "(default 4; 1 = the first solution found)")
    p.add_argument("--skip-palpation", action="store_true", help="do not draw chi_palpation")
    p.set_defaults(run=run)
    return p


def scale_lengths(robot, factor: float):
    """The same robot with every length (segment lengths, pitch radii) multiplied by ``factor``."""
    import dataclasses

    return robot.replace(segments=tuple(dataclasses.replace(s, length=s.length * factor,
                                                            pitch_radius=s.pitch_radius * factor)
                                        for s in robot.segments))


def one_segment_grid(robot, resolution: int):
    """theta_1L (rad), delta_1 (rad) axes and chi (delta x theta) of ``robot``'s first segment alone."""
    from contwrench_ros.estimation.estimator import performance_index

    single = robot.replace(segments=robot.segments[:1], load_cell_offsets=None, load_cell_gains=None)
    theta = np.radians(np.linspace(5.0, 85.0, resolution))
    delta = np.radians(np.linspace(-180.0, 180.0, resolution))
    T, D = np.meshgrid(theta, delta)
    chi = performance_index(single, np.stack([T, D], axis=-1))
    return theta, delta, chi


def ratio_curves(robot, ratios, resolution: int):
    """theta_1L axis (rad) and {ratio: chi(theta)} for one segment with L = ratio * r, delta = 0."""
    from contwrench_ros.estimation.estimator import performance_index

    seg = robot.segments[0]
    theta = np.radians(np.linspace(5.0, 85.0, resolution))
    psi = np.stack([theta, np.zeros_like(theta)], axis=-1)
    curves = {}
    for ratio in ratios:
        single = robot.replace(segments=(type(seg)(**{**seg.__dict__, "length": ratio * seg.pitch_radius}),),
                               load_cell_offsets=None)
        curves[ratio] = performance_index(single, psi)
    return theta, curves


def palpation_index(robot, grid: tuple[int, int], probe, index_point: str = "end_disk", unit: float = 1.0,
                    solutions: int = 4):
    """Surface points (M, 3), chi (M,) and reachable mask for a palpation scan of the default phantom.

    A 6-DoF robot keeps one redundant freedom (the roll about the probe) when
    the probe tip and direction are given; ``solutions`` IK solves from
    different seed sets give different solutions, and the one with the
    smallest chi is kept per point (the redundancy used for sensing).
    ``unit`` is the number of length units per metre in which chi is
    evaluated (1 = SI, 1000 = mm).
    """
    from contwrench_ros.estimation.estimator import performance_index
    from contwrench_ros.research.palpation import Phantom
    from contwrench_ros.models.constant_curvature.inverse_kinematics import solve_ik

    reach = float(np.sum(robot.lengths)) + float(np.asarray(probe)[2])
    phantom = Phantom(apex_z=Phantom().apex_z * reach / 0.145)
    xy = phantom.scan_points(grid)
    pts = np.column_stack([xy, phantom.surface_z(xy[:, 0], xy[:, 1])])
    normals = phantom.inward_normal(xy[:, 0], xy[:, 1])
    scaled = scale_lengths(robot, unit)
    tool = np.asarray(probe) * unit if index_point == "probe" else None
    best = np.full(pts.shape[0], np.inf)
    for k in range(max(int(solutions), 1)):
        ik = solve_ik(robot, pts, normals, tool_offset=probe, seed=100 * k)
        chi = performance_index(scaled, ik.psi, tool_offset=tool)
        best = np.where(ik.converged & (chi < best), chi, best)
    ok = np.isfinite(best)
    return pts, np.where(ok, best, 0.0), ok


def _paper_span(chi: np.ndarray, length_unit: str) -> str:
    """How many scan points lie within the paper's Fig. 3 span 0.21 .. 0.76 (an SI number)."""
    if length_unit != "m":
        return (f"not compared with the paper's 0.21 .. 0.76 (that span is chi in SI units; "
                f"this chart is in {length_unit})")
    return f"{np.mean((chi >= 0.21) & (chi <= 0.76)):.0%} within the paper's 0.21 .. 0.76"


def run(args: argparse.Namespace) -> int:
    """Compute and draw the charts."""
    from contwrench_ros.research.plots import save_curves, save_grid_map, save_point_map

    robot = load_robot_argument(args)
    out = output_path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out: {out} exists and is not a directory")
    if args.resolution < 2:
        raise CommandError(f"--resolution: needs at least 2 points, got {args.resolution}")
    ratios = parse_vector(args.ratios, None, "--ratios")
    if not ratios or min(ratios) <= 0:
        raise CommandError(f"--ratios: needs positive L/r values, got {args.ratios!r}")
    grid = parse_vector(args.scan_grid, 2, "--scan-grid")
    if min(grid) < 1 or any(g != int(g) for g in grid):
        raise CommandError(f"--scan-grid: needs two positive integers, got {args.scan_grid!r}")
    probe = parse_vector(args.probe_offset, 3, "--probe-offset")
    if args.ik_solutions < 1:
        raise CommandError(f"--ik-solutions: must be >= 1, got {args.ik_solutions}")

    unit = 1000.0 if args.length_unit == "mm" else 1.0
    # chi mixes force rows (no unit) and moment rows (a length): it is a number that depends on the length unit
    chi_label = f"chi, lengths in {args.length_unit}"
    theta, delta, chi = one_segment_grid(scale_lengths(robot, unit), args.resolution)
    save_grid_map(out / "chi_one_segment", np.degrees(theta), np.degrees(delta), chi,
                  xlabel="theta_1L [deg] (90 = straight)", ylabel="delta_1 [deg]", zlabel=chi_label,
                  title=f"chi, one segment (L = {robot.lengths[0] * 1e3:g} mm, "
                        f"r = {robot.radii[0] * 1e3:g} mm)",
                  names=("theta_1L_deg", "delta_1_deg", "chi"))
    spread = (chi.max(axis=0) - chi.min(axis=0)) / chi.mean(axis=0)
    print(f"chi_one_segment: chi {chi.min():.3f} .. {chi.max():.3f}; largest relative change over delta_1 "
          f"at fixed theta_1L {spread.max():.2%}")
    theta, curves = ratio_curves(scale_lengths(robot, unit), ratios, args.resolution)
    stacked = np.stack(list(curves.values()))
    coincide = float(np.max(np.ptp(stacked, axis=0) / np.mean(stacked, axis=0)))
    note = (f"all {len(curves)} curves coincide within {coincide:.1%}: with lengths in {args.length_unit}\n"
            f"the moment rows of J_1x dominate (see --length-unit mm)" if coincide < 0.01 else "")
    save_curves(out / "chi_ratio", np.degrees(theta), {f"L/r = {k:g}": v for k, v in curves.items()},
                xlabel="theta_1L [deg] (delta_1 = 0; 90 = straight)", ylabel=chi_label, x_name="theta_1L_deg",
                title=f"chi for one segment as L_1/r varies (r = {robot.radii[0] * 1e3:g} mm)", note=note)
    mid = len(theta) // 2
    print("chi_ratio: chi at theta_1L = %.0f deg: " % np.degrees(theta[mid])
          + ", ".join(f"L/r {k:g}: {v[mid]:.3f}" for k, v in curves.items()))
    if not args.skip_palpation:
        pts, chi_p, ok = palpation_index(robot, (int(grid[0]), int(grid[1])), probe, args.index_point, unit,
                                         args.ik_solutions)
        if not ok.any():
            print(f"chi_palpation: no scan point reachable with the probe along the normal by robot "
                  f"{robot.name!r}; chart skipped")
        else:
            cols = {"x": pts[ok, 0], "y": pts[ok, 1], "z": pts[ok, 2], "chi": chi_p[ok]}
            p95 = float(np.percentile(chi_p[ok], 95))
            clip = p95 if chi_p[ok].max() > 3.0 * p95 else None  # a few near-singular poses
            save_point_map(out / "chi_palpation", cols, x="x", y="y", value="chi", scale=1e3,
                           xlabel="x in {b1} [mm]", ylabel="y in {b1} [mm]",
                           zlabel=chi_label + ("" if clip is None else ", colours clipped at the 95th percentile"),
                           title=f"chi, 50 x 40 mm palpation scan ({args.index_point}, "
                                 f"best of {args.ik_solutions} IK)",
                           clip=clip, points_label="scan point (probe tip on the surface)")
            c = chi_p[ok]
            q = np.percentile(c, [5, 25, 50, 75, 95])
            print(f"chi_palpation: {int(ok.sum())} of {ok.size} scan points reachable; chi min {c.min():.3f}, "
                  f"percentiles 5/25/50/75/95: {' / '.join(f'{v:.3f}' for v in q)}, max {c.max():.3g}; "
                  + _paper_span(c, args.length_unit))
    print(f"wrote charts to {out}")
    return 0
