"""``contwrench process BAG_OR_DIR... --out DIR``: many recordings, on local workers or a Dask cluster.

Extends the ``process`` command (:mod:`contwrench_ros.commands.process`,
whose single-bag path ``process BAG --out OUT`` is unchanged): with several
inputs, a folder of bags (every rosbag2 bag below it, as a folder of bags is
read by rosbag tools) or any of ``--workers``/``--scheduler``/``--resume``,
each recording ``NAME`` gets the files ``process BAG --out DIR/NAME`` writes
(the bag ``DIR/NAME``, ``DIR/NAME.summary.json``, ``DIR/NAME.csv`` with
``--csv``), with the same content, and the run a table across them
(``DIR/summary.csv`` and ``DIR/summary.json``, also printed).

* This process reads each bag, pairs its samples and writes its outputs
  (several recordings at once, in threads); the estimate itself is cut into
  chunks along time (:mod:`contwrench_ros.estimation.chunks`: the rod's
  chunks overlap, so each starts warm) that run on ``--workers N`` child
  processes (default the usable CPUs) or on the Dask cluster at
  ``--scheduler ADDRESS`` (:class:`contwrench_ros.core.pool.ChildPool`).
  The workers need no access to the files: rows go to them and come back.
* A worker that dies loses nothing: its task runs again (a new local pool,
  or Dask's own rescheduling).  A recording that fails is named in the table
  with its error and does not stop the others; the exit code is then 1.
* Every output is written atomically (the bag by ``write_bag``, the rest
  under temporary names renamed after it, the summary last); ``--resume``
  skips a recording whose summary is complete and whose bag holds as many
  ``/wrench`` messages as the summary says, and redoes the others.
* A progress bar (samples estimated, rate, time left; tqdm) on a terminal;
  none with ``--quiet``, when stderr is not a terminal or without tqdm.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import csv
import io
import json
import os
import sys
import threading
from pathlib import Path
from typing import Any

import yaml

from contwrench_ros.cli import CommandError, load_robot_argument
from contwrench_ros.commands import process

NAME = "archive"  # not a subcommand of its own: it extends ``process``
SUMMARY_COLUMNS = ("name", "input", "status", "inputs_read", "outputs_written", "inputs_rejected",
                   "chi_median", "force_rms", "torque_rms", "error")


def add_parser(subparsers) -> None:
    """Add the options of many recordings to the ``process`` parser (registered before this)."""
    p = subparsers.choices[process.NAME]
    group = p.add_argument_group("many recordings (several inputs or a folder of bags: --out is a folder)")
    where = group.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", default=None,
                       help="local worker processes (default: the usable CPUs)")
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run the estimates on this Dask cluster (tcp://host:8786; needs dask[distributed])")
    group.add_argument("--resume", action="store_true",
                       help="skip recordings whose outputs are complete and valid; redo the others")
    group.add_argument("--quiet", action="store_true", help="no progress bar")
    group.add_argument("--chunk", type=int, metavar="K", default=None,
                       help="samples per task (default 1024 for the rod, 131072 for constant curvature)")
    p.set_defaults(run=run)


def is_archive_run(args: argparse.Namespace) -> bool:
    """Many recordings: several inputs, a folder of bags, or one of the options of many.

    One path that is neither a bag nor a folder with bags below it goes to
    ``process`` as before, which says what is wrong with it.
    """
    inputs = list(args.bag)
    folder = Path(inputs[0])
    return (len(inputs) > 1 or args.workers is not None or args.scheduler is not None or args.resume
            or (not _is_bag(folder) and folder.is_dir() and any(folder.rglob("metadata.yaml"))))


def run(args: argparse.Namespace) -> int:
    """``process`` with one bag (as before) or many (this module); the exit code."""
    if not is_archive_run(args):
        return process.run(argparse.Namespace(**{**vars(args), "bag": args.bag[0]}))
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers: expected a whole number >= 1, got {args.workers}")
    if args.chunk is not None and args.chunk < 1:
        raise CommandError(f"--chunk: expected a whole number >= 1, got {args.chunk}")
    load_robot_argument(args)  # a bad --robot or --model is one error, not one per recording
    recordings = discover(args.bag)
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise CommandError(f"{out_dir}: exists and is not a folder; --out of many recordings is a folder")
    if _is_bag(out_dir):
        raise CommandError(f"{out_dir}: is a bag; --out of many recordings is a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    todo, done = [], []
    for name, bag in recordings:
        out = out_dir / name
        if args.resume and complete(out, args.csv):
            done.append((name, bag))
        elif _outputs(out, args.csv) and not (args.resume or args.overwrite):
            raise CommandError(f"{_outputs(out, args.csv)[0]}: exists already; pass --resume to keep "
                               "complete outputs, or --overwrite")
        else:
            todo.append((name, bag))
    from contwrench_ros.core.pool import ChildPool, SchedulerError

    try:
        pool = ChildPool(args.workers, scheduler=args.scheduler)
    except SchedulerError as exc:
        raise CommandError(str(exc), exit_code=1) from None
    failures: dict[str, str] = {}
    with _progress(args.quiet) as bar, pool:
        failures = _run_all(args, todo, out_dir, pool, bar)
    rows = [_summary_row(name, bag, out_dir / name, failures.get(name), name in dict(done))
            for name, bag in recordings]
    _write_table(out_dir, rows)
    _print_table(rows, out_dir, pool)
    return 1 if failures else 0


def discover(inputs) -> list[tuple[str, Path]]:
    """(name, bag) of every input: a bag itself, or every bag below a folder (names unique)."""
    found: list[tuple[str, Path]] = []
    for text in inputs:
        path = Path(text)
        if _is_bag(path):
            found.append((path.name, path))
        elif path.is_dir():
            below = sorted(p.parent for p in path.rglob("metadata.yaml") if not _inside_bag(p.parent, path))
            if not below:
                raise CommandError(f"{path}: holds no rosbag2 bag (no metadata.yaml below it)")
            found.extend(("__".join(b.relative_to(path).parts), b) for b in below)
        else:
            raise CommandError(f"{path}: no such bag or folder")
    names: dict[str, Path] = {}
    for name, bag in found:
        if name in names and names[name].resolve() != bag.resolve():
            raise CommandError(f"{names[name]} and {bag}: two recordings named {name!r}; "
                               "pass their folders instead, or rename one")
        names[name] = bag
    return list(names.items())


def _is_bag(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


def _inside_bag(bag: Path, root: Path) -> bool:
    """A bag below another bag's folder (a bag's own files are not recordings)."""
    return any(_is_bag(p) for p in bag.parents if p != root and root in p.parents)


def _outputs(out: Path, with_csv: bool) -> list[Path]:
    paths = [out, out.with_name(out.name + ".summary.json")] + ([out.with_name(out.name + ".csv")]
                                                                 if with_csv else [])
    return [p for p in paths if p.exists()]


def complete(out: Path, with_csv: bool) -> bool:
    """The outputs of one recording are all there and agree (for ``--resume``).

    The summary is renamed into place last, so it is the mark of a finished
    recording; its ``outputs_written`` must be the ``/wrench`` count of the
    bag's metadata (a bag replaced or cut short afterwards does not pass).
    """
    summary = out.with_name(out.name + ".summary.json")
    try:
        written = json.loads(summary.read_text(encoding="utf-8"))["outputs_written"]
        meta = yaml.safe_load((out / "metadata.yaml").read_text(encoding="utf-8"))
        topics = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
        count = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in topics}
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError):
        return False
    return (isinstance(written, int) and count.get("/wrench") == written
            and (not with_csv or out.with_name(out.name + ".csv").is_file()))


def _run_all(args, todo, out_dir: Path, pool, bar) -> dict[str, str]:
    """Process the recordings, a few at a time; {name: error} of those that failed."""
    failures: dict[str, str] = {}
    stop = threading.Event()
    at_once = max(1, min(len(todo), pool.workers + 1))  # reading the next while the workers compute
    with cf.ThreadPoolExecutor(at_once, thread_name_prefix="recording") as threads:
        jobs = {threads.submit(_one, args, bag, out_dir / name, pool, bar, stop): name for name, bag in todo}
        try:
            pending = set(jobs)
            while pending:  # a timeout, so that Ctrl-C reaches this thread
                finished, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
                for job in finished:
                    error = job.exception()
                    if error is not None:
                        failures[jobs[job]] = _error_text(error)
        except KeyboardInterrupt:  # recordings not written yet are dropped (nothing half-written stays)
            stop.set()
            for job in jobs:
                job.cancel()
            pool.shutdown(cancel=True)
            raise
    return failures


def _error_text(error: BaseException) -> str:
    if isinstance(error, CommandError):
        return str(error)
    return f"{type(error).__name__}: {error}"


_printing = threading.Lock()


class Interrupted(Exception):
    """The run was interrupted before this recording's estimate was complete."""


def _one(args, bag: Path, out: Path, pool, bar, stop: threading.Event) -> None:
    """One recording: ``process.run`` with its estimate cut into chunks on the pool."""
    one = argparse.Namespace(**{**vars(args), "bag": str(bag), "out": str(out),
                                "overwrite": args.overwrite or args.resume})
    if args.resume:
        _remove_leftovers(out)
    text = io.StringIO()
    with _thread_stdout(text):
        process.run(one, estimate=_chunked(pool, bar, args.chunk, stop))


def _remove_leftovers(out: Path) -> None:
    """Temporary files an interrupted run left beside ``out`` (they are never outputs)."""
    for tmp in out.parent.glob(f".{out.name}.*"):
        if ".tmp" in tmp.name or tmp.name.endswith(".partial"):
            if tmp.is_dir():
                import shutil

                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)


def _chunked(pool, bar, size: int | None, stop: threading.Event):
    """An ``estimate`` for ``process.run`` that runs the rows in chunks on ``pool`` (progress on ``bar``)."""
    from contwrench_ros.estimation.chunks import chunk_plan, concatenate, estimate_chunk, longest_first, probe_cost

    def estimate(robot, psi, tau, noise, **options):
        plan = chunk_plan(robot, psi.shape[0], size, pool.workers)
        if stop.is_set():
            raise Interrupted("interrupted")
        if bar is not None:
            with _printing:
                bar.total = (bar.total or 0) + psi.shape[0]
                bar.refresh()
        sliding = options.pop("sliding", None)  # per row (issue 28): cut with the rows

        def rows(a, b):
            return options if sliding is None else {**options, "sliding": sliding[a:b]}
        order = range(len(plan))
        if robot.model == "cosserat" and len(plan) > pool.workers:  # the costliest chunks first (chunks.py)
            mid = [(a + b - 1) // 2 for a, b, _ in plan]
            probes = [pool.submit(probe_cost, robot, psi[m:m + 1], tau[m:m + 1], rows(m, m + 1)) for m in mid]
            order = longest_first([f.result() for f in probes])
        futures = {pool.submit(estimate_chunk, robot, psi[a - h:b], tau[a - h:b], h, noise, rows(a - h, b)): i
                   for i, (a, b, h) in ((i, plan[i]) for i in order)}
        pieces: list[Any] = [None] * len(plan)
        try:
            for future in cf.as_completed(futures):
                i = futures[future]
                pieces[i] = future.result()
                if stop.is_set():
                    raise Interrupted("interrupted")
                if bar is not None:
                    with _printing:
                        bar.update(plan[i][1] - plan[i][0])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
        est = concatenate([p[0] for p in pieces])
        cov = None if noise is None else concatenate([p[1] for p in pieces])
        return est, cov

    return estimate


class _RoutedStdout(io.TextIOBase):
    """sys.stdout that sends the writes of registered threads elsewhere (the others go through)."""

    def __init__(self, real) -> None:
        self.real, self.routes = real, {}

    def write(self, text: str) -> int:
        return self.routes.get(threading.get_ident(), self.real).write(text)

    def flush(self) -> None:
        self.real.flush()


_route_lock = threading.Lock()


@contextlib.contextmanager
def _thread_stdout(sink):
    """What this thread prints goes to ``sink`` (``process.run``'s per-bag lines; the table says it all)."""
    with _route_lock:
        if not isinstance(sys.stdout, _RoutedStdout):
            sys.stdout = _RoutedStdout(sys.stdout)
        routed = sys.stdout
        routed.routes[threading.get_ident()] = sink
    try:
        yield
    finally:
        with _route_lock:
            routed.routes.pop(threading.get_ident(), None)
            if not routed.routes and sys.stdout is routed:
                sys.stdout = routed.real


@contextlib.contextmanager
def _progress(quiet: bool):
    """A tqdm bar of samples on a terminal's stderr, else None."""
    bar = None
    if not quiet and sys.stderr.isatty():
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None:
            bar = tqdm(total=0, unit=" samples", unit_scale=True, desc="contwrench process",
                       file=sys.stderr, dynamic_ncols=True)
    try:
        yield bar
    finally:
        if bar is not None:
            bar.close()


def _summary_row(name: str, bag: Path, out: Path, error: str | None, skipped: bool) -> dict:
    row = {"name": name, "input": str(bag), "status": "failed" if error else ("kept" if skipped else "done"),
           "error": error or ""}
    if error is None:
        try:
            summary = json.loads(out.with_name(out.name + ".summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            return {**row, "status": "failed", "error": f"summary unreadable: {exc}"}
        err = summary.get("error") or {}
        row.update(inputs_read=summary["inputs_read"], outputs_written=summary["outputs_written"],
                   inputs_rejected=summary["inputs_rejected"], chi_median=summary["chi"]["median"],
                   force_rms=err.get("force_rms"), torque_rms=err.get("torque_rms"))
    return row


def _write_table(out_dir: Path, rows: list[dict]) -> None:
    """DIR/summary.csv and DIR/summary.json, each written atomically."""
    from contwrench_ros.research.plots import _replace_atomically

    def write_csv(tmp):
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, SUMMARY_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS} for r in rows)

    _replace_atomically(out_dir / "summary.csv", write_csv)
    text = json.dumps({"recordings": rows, "failed": sum(r["status"] == "failed" for r in rows)}, indent=2)
    _replace_atomically(out_dir / "summary.json", lambda tmp: Path(tmp).write_text(text + "\n", encoding="utf-8"))


def _print_table(rows: list[dict], out_dir: Path, pool) -> None:
    where = pool.scheduler or f"{pool.workers} local workers"
    print(f"contwrench process: {len(rows)} recordings -> {out_dir} ({where})")
    print(f"  {'recording':<28} {'status':<7} {'read':>9} {'written':>9} {'rejected':>9} "
          f"{'chi med':>9} {'|f| RMS mN':>11}")
    for r in rows:
        if r["status"] == "failed":
            print(f"  {r['name']:<28} failed  {r['error']}")
            continue
        f_rms = "" if r.get("force_rms") is None else f"{1e3 * r['force_rms']:.4f}"
        print(f"  {r['name']:<28} {r['status']:<7} {r['inputs_read']:>9} {r['outputs_written']:>9} "
              f"{r['inputs_rejected']:>9} {r['chi_median']:>9.4g} {f_rms:>11}")
    failed = sum(r["status"] == "failed" for r in rows)
    print(f"  {len(rows) - failed} ok, {failed} failed; table: {out_dir / 'summary.csv'}")
