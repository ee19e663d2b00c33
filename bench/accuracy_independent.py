#!/usr/bin/env python3
"""Issue 27's figure on data from an independent physics: the discrete rod (``sim/discrete_rod``).

Data: the Table II robot (kappa = 1, theta_c = 0) with issue 27's lab
effects without friction and compliance (``sim.rod_lab.RodLabEffects()``:
secret per-segment modulus factors uniform in +-6 %, the truth's Poisson
ratio 0.33 against the description's 0.3, load-cell bias 30 mN std, gain
1 % std, 3 mN noise, tracker 0.3 deg per end disk, encoders 5 um, held
joints; values drawn with ``--seed``), made by

* ``discrete``: the variational discrete rod (``--elements`` per segment,
  exact SE(3) exponentials, tau as the multipliers of the held q): a
  formulation and code apart from the estimator's rod;
* ``rod`` (the reference, ``--reference``): the package rod itself
  (``models.cosserat`` at 128 RK4 steps; the estimator uses 64), the same
  seed, the same draws.

An unloaded calibration sweep (``--poses`` poses, ``--hold`` samples each)
and ``--loaded`` held-out loaded poses (0.05-0.45 N in a random direction,
<= 3 mN m, the joints held, one sample each) are written as bags and JSON
lines, then through the CLI (each step a subprocess):

1. ``contwrench calibrate UNLOADED --wrench zero --robot nominal.yaml --model cosserat --out cal.yaml``;
2. ``contwrench estimate --model cosserat --robot cal.yaml --configuration-source joint_positions``
   (one line ``{"q", "tau"}`` per held sample, each started cold);
   and the same with the exact description (the true sections and load
   cells: what the calibration could reach at best);
3. constant curvature beside: the nominal description with nested stiffness,
   ``calibrate`` (kappa, theta_c, bias, and kappa, bias; a fit whose parameter
   runs against its bound is reported as stopped) from the tracker's psi,
   then ``estimate`` from psi and from q.

Force and moment error median, p90, p99 over the loaded lines (a rejected
line counts against "answered").  ``--exact N``: first N loaded poses of
exact data (no effects, the true sections) from the discrete rod, estimated
in-process by the package rod with the true description from q and from
psi (each cold): how far the two physics are apart where nothing else is.
``--convergence P``: the discrete rod at 8-64 elements against the package
rod at 128 RK4 steps on P loaded poses (tip position, q, held tau).  The data are cached (npz under
``--cache``, default /tmp/accuracy_independent), so a rerun costs the CLI
only.

    python -P bench/accuracy_independent.py [--poses 100 --hold 5 --loaded 300 --seed 1 --elements 32]
                                            [--reference] [--convergence P] [--exact N] [--skip-cli] [--work DIR]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from contwrench_ros.core.robot import load_preset, save_robot
from contwrench_ros.io.bags import write_bag
from contwrench_ros.research.rod_calibration import error_percentiles
from contwrench_ros.sim.rod_lab import RodLabEffects, effects_used, rod_lab_recording, rod_lab_truth
from contwrench_ros.sim.simulation import ScenarioSamples, scenario_series

FIELDS = ("time", "psi", "wrench", "tau_true", "tau", "q", "tool_offset")


def _run(argv: list[str], log: Path, stdin: Path | None = None, check: bool = True) -> tuple[int, float]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    t = time.perf_counter()
    with open(log, "w", encoding="utf-8") as f, open(stdin or os.devnull, "rb") as inp:
        done = subprocess.run([sys.executable, "-P", "-m", *argv], stdin=inp, stdout=f, stderr=subprocess.STDOUT,
                              env=env)
    if check and done.returncode != 0:
        raise SystemExit(f"failed (exit {done.returncode}): {' '.join(argv)}; see {log}")
    return done.returncode, time.perf_counter() - t


def _data(physics: str, args, cache: Path):
    """(nominal, truth, cells, factor, sweep, test) of one physics, cached."""
    nominal = load_preset()
    nominal = nominal.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in nominal.segments),
                              load_cell_offsets=np.zeros(nominal.n_joints), load_cell_gains=None, model="cosserat")
    effects = RodLabEffects(physics=physics, discrete_elements=args.elements)
    truth, cells, factor = rod_lab_truth(nominal, effects, args.seed)
    tag = (f"{physics}_seed{args.seed}_p{args.poses}x{args.hold}_l{args.loaded}"
           + (f"_M{args.elements}" if physics == "discrete" else ""))
    path = cache / f"{tag}.npz"
    if path.exists():
        z = np.load(path)
        sets = [ScenarioSamples(f"rod_lab_{k}", *(z[f"{k}_{f}"] for f in FIELDS)) for k in ("unloaded", "loaded")]
        return nominal, truth, cells, factor, effects, *sets, 0.0
    t = time.perf_counter()
    sweep = rod_lab_recording(truth, cells, poses=args.poses, samples_per_pose=args.hold, effects=effects,
                              seed=args.seed + 1)
    test = rod_lab_recording(truth, cells, poses=args.loaded, samples_per_pose=1, loaded=True, effects=effects,
                             seed=args.seed + 100)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{f"{k}_{f}": getattr(s, f) for k, s in (("unloaded", sweep), ("loaded", test)) for f in FIELDS})
    return nominal, truth, cells, factor, effects, sweep, test, time.perf_counter() - t


def _lines(samples: ScenarioSamples, key: str, path: Path) -> Path:
    with open(path, "w", encoding="utf-8") as f:
        for x, tau in zip(getattr(samples, key), samples.tau):
            f.write(json.dumps({key: x.tolist(), "tau": tau.tolist()}) + "\n")
    return path


def _errors(out: Path, truth: np.ndarray) -> dict:
    rows = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    ok = np.array([r.get("ok", False) for r in rows])
    est = np.array([r["force"] + r["torque"] if r.get("ok") else [0.0] * 6 for r in rows])
    f = np.linalg.norm(est[ok, :3] - truth[ok, :3], axis=1)
    m = np.linalg.norm(est[ok, 3:] - truth[ok, 3:], axis=1)
    row = {"answered": int(ok.sum()), "judged": len(rows), **error_percentiles(f, m)}
    return row


def _table(rows) -> str:
    lines = ["| data | estimator | force median [mN] | p90 | p99 | moment median [mN m] | p90 | p99 | answered |",
             "|---|---|---|---|---|---|---|---|---|"]
    for data, name, r in rows:
        lines.append(f"| {data} | {name} | {1e3 * r['force_median']:.1f} | {1e3 * r['force_p90']:.1f} | "
                     f"{1e3 * r['force_p99']:.1f} | {1e3 * r['moment_median']:.3f} | {1e3 * r['moment_p90']:.3f} | "
                     f"{1e3 * r['moment_p99']:.3f} | {r['answered']}/{r['judged']} |")
    return "\n".join(lines)


def _one(physics: str, args, work: Path, cache: Path, rows: list) -> None:
    nominal, truth, cells, factor, effects, sweep, test, sec = _data(physics, args, cache)
    made = (f"discrete rod (sim.discrete_rod, {args.elements} elements per segment)" if physics == "discrete"
            else "package rod (models.cosserat, 128 RK4 steps)")
    print(f"data [{physics}]: {made}; modulus factors {np.round(factor, 4).tolist()}, effects "
          f"{', '.join(effects_used(effects))}; {args.poses} unloaded poses x {args.hold}, {args.loaded} loaded "
          f"poses (held joints)  [{sec:.0f} s{' (cached)' if sec == 0.0 else ''}]", flush=True)
    d = work / physics
    d.mkdir(parents=True, exist_ok=True)
    save_robot(nominal, d / "nominal.yaml", header="bench/accuracy_independent.py: nominal (model cosserat)")
    save_robot(truth.replace(load_cell_offsets=cells.bias, load_cell_gains=cells.gain), d / "truth.yaml",
               header=f"bench/accuracy_independent.py: truth of the {physics} data, seed {args.seed}")
    write_bag(str(d / "unloaded"), scenario_series(sweep, nominal, 1_700_000_000_000_000_000), overwrite=True)
    q_lines, psi_lines = _lines(test, "q", d / "loaded_q.jsonl"), _lines(test, "psi", d / "loaded_psi.jsonl")
    label = {"discrete": "discrete rod", "rod": "package rod (reference)"}[physics]
    _, sec = _run(["contwrench_ros", "calibrate", str(d / "unloaded"), "--wrench", "zero", "--robot",
                   str(d / "nominal.yaml"), "--model", "cosserat", "--out", str(d / "cal.yaml")], d / "calibrate.log")
    print(f"  calibrate --model cosserat  [{sec:.0f} s]", flush=True)
    _, sec = _run(["contwrench_ros", "estimate", "--model", "cosserat", "--robot", str(d / "cal.yaml"),
                   "--configuration-source", "joint_positions", "--output", str(d / "rod_q.jsonl")],
                  d / "estimate_rod.log", stdin=q_lines)
    rows.append((label, "rod after `calibrate --model cosserat`, from q", _errors(d / "rod_q.jsonl", test.wrench)))
    print(f"  rod from q: {1e3 * rows[-1][2]['force_median']:.1f} mN  [{sec:.0f} s]", flush=True)
    exact = truth.replace(load_cell_offsets=cells.bias, load_cell_gains=cells.gain)
    save_robot(exact, d / "exact.yaml", header="bench/accuracy_independent.py: the true sections and load cells")
    _run(["contwrench_ros", "estimate", "--model", "cosserat", "--robot", str(d / "exact.yaml"),
          "--configuration-source", "joint_positions", "--output", str(d / "exact_q.jsonl")],
         d / "estimate_exact.log", stdin=q_lines)
    rows.append((label, "exact model (true sections and load cells), from q",
                 _errors(d / "exact_q.jsonl", test.wrench)))
    cc = d / "cc_nested.yaml"
    save_robot(nominal.replace(model="constant_curvature", nested_backbone_energy=True), cc,
               header="bench/accuracy_independent.py: nominal for constant curvature, nested stiffness")
    for fit in ("kappa,theta_c,bias", "kappa,bias"):
        cal = d / f"cc_cal_{fit.replace(',', '_')}.yaml"
        code, sec = _run(["contwrench_ros", "calibrate", str(d / "unloaded"), "--wrench", "zero", "--robot", str(cc),
                          "--fit", fit, "--out", str(cal)], d / "calibrate_cc.log", check=False)
        if code != 0:
            print(f"  CC calibrate ({fit}) stopped (exit {code}): "
                  f"{(d / 'calibrate_cc.log').read_text().strip().splitlines()[-1]}", flush=True)
            continue
        for source, lines in (("psi", psi_lines), ("joint_positions", q_lines)):
            out = d / f"cc_{fit.replace(',', '_')}_{source}.jsonl"
            _run(["contwrench_ros", "estimate", "--model", "constant_curvature", "--robot", str(cal),
                  "--configuration-source", source, "--output", str(out)], d / f"estimate_cc_{source}.log",
                 stdin=lines)
            where = "the tracker psi" if source == "psi" else "q"
            rows.append((label, f"CC nested, `calibrate` ({fit}), from {where}", _errors(out, test.wrench)))


def _convergence(args) -> None:
    """The discrete rod against the package rod (128 RK4 steps) on loaded poses of the Table II preset."""
    from contwrench_ros.models.cosserat import MODEL
    from contwrench_ros.sim import discrete_rod
    from contwrench_ros.sim.rod_lab import held_forces, pose_forces

    robot = load_preset()
    rng = np.random.default_rng(args.seed)
    tau0 = pose_forces(robot, rng, args.convergence, np.radians(60.0), 1.0)
    d = rng.normal(size=(args.convergence, 3))
    W = np.concatenate([0.45 * d / np.linalg.norm(d, axis=1, keepdims=True),
                        rng.normal(0.0, 1e-3, (args.convergence, 3))], axis=1)
    ref = MODEL.forward(robot, tau0, W, steps=128)
    zero = MODEL.forward(robot, tau0, steps=128)
    tau_held, ok = held_forces(robot, tau0, zero.q, W, 128)
    ok &= ref.converged
    print(f"convergence: Table II preset, {int(ok.sum())} loaded poses (0.45 N, ~1.7 mN m, up to 60 deg per "
          f"segment), the discrete rod against the package rod at 128 RK4 steps (largest over poses and entries)")
    print("| elements per segment | tip position [um] | q [um] | held tau [mN] | end-disk R "
          "| s per pose (forward + held) |")
    print("|---|---|---|---|---|---|")
    for M in (8, 16, 32, 64):
        t = time.perf_counter()
        f = discrete_rod.forward(robot, tau0[ok], W[ok], elements=M)
        h = discrete_rod.held(robot, tau0[ok], W[ok], elements=M)
        sec = (time.perf_counter() - t) / max(int(ok.sum()), 1)
        print(f"| {M} | {1e6 * np.abs(f.tip_position - ref.tip_position[ok]).max():.3f} | "
              f"{1e6 * np.abs(f.q - ref.q[ok]).max():.4f} | {1e3 * np.abs(h.tau - tau_held[ok]).max():.4f} | "
              f"{np.abs(f.disk_rotations - ref.disk_rotations[ok]).max():.2e} | {sec:.2f} |", flush=True)


def _exact(args) -> None:
    from contwrench_ros.research.rod_calibration import summaries, summary, wrench_errors
    from contwrench_ros.sim.rod_lab import NO_EFFECTS, measure_poses, rod_lab_poses

    nominal = load_preset()
    nominal = nominal.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in nominal.segments))
    effects = dataclasses.replace(NO_EFFECTS, physics="discrete", discrete_elements=args.elements)
    truth, cells, _ = rod_lab_truth(nominal, effects, args.seed)
    t = time.perf_counter()
    held = rod_lab_poses(truth, poses=args.exact, loaded=True, seed=args.seed + 100, physics="discrete",
                         elements=args.elements)
    test = measure_poses(held, cells, effects=effects, seed=args.seed + 101)
    names = ["rod, true sections, from q (exact discrete-rod data)", "rod, true sections, from psi (the same)"]
    rows = [summary(wrench_errors(truth, test.tau, test.wrench, q=test.q)),
            summary(wrench_errors(truth, test.tau, test.wrench, psi=test.psi))]
    print(f"exact data: discrete rod ({args.elements} elements per segment), no effects, {args.exact} loaded poses "
          f"(held joints); the package rod (64 RK4 steps) with the true description  [{time.perf_counter() - t:.0f} s]")
    print(summaries(names, rows), flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=100, help="unloaded calibration poses (default 100)")
    p.add_argument("--hold", type=int, default=5, help="samples per unloaded pose (default 5)")
    p.add_argument("--loaded", type=int, default=300, help="held-out loaded poses (default 300)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--elements", type=int, default=32, help="discrete rod: elements per segment (default 32)")
    p.add_argument("--reference", action="store_true", help="also the package rod's data of the same seed")
    p.add_argument("--exact", type=int, default=0, metavar="N",
                   help="also N exact loaded poses of the discrete rod estimated by the rod with the true description")
    p.add_argument("--convergence", type=int, default=0, metavar="P",
                   help="also the discrete rod against the package rod on P loaded poses, 8-64 elements")
    p.add_argument("--skip-cli", action="store_true", help="only the --convergence and --exact parts")
    p.add_argument("--cache", default="/tmp/accuracy_independent", help="directory of the cached data (npz)")
    p.add_argument("--work", default=None, help="directory for the bags and outputs (default: a temporary one)")
    args = p.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="accuracy_independent_"))
    t0 = time.perf_counter()
    rows: list = []
    if args.convergence > 0:
        _convergence(args)
    if args.exact > 0:
        _exact(args)
    if args.skip_cli:
        return 0
    for physics in ("discrete", "rod") if args.reference else ("discrete",):
        _one(physics, args, work, Path(args.cache), rows)
    print(f"work: {work}; total {time.perf_counter() - t0:.0f} s")
    print(_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
