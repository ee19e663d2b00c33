"""Figures for the research commands: a PNG and the CSV behind it, always both.

Plots are drawn on a :class:`matplotlib.figure.Figure` with the Agg canvas
directly (no pyplot, no global backend state, no display needed).  Each
``save_*`` function writes ``<stem>.csv`` with exactly the numbers that are
drawn, then ``<stem>.png``; both are written to a temporary name in the same
directory and renamed, so a reader never sees a half-written file.

Used by ``contwrench map`` (Figs. 3 and 4 of Xu & Simaan 2010),
``contwrench palpation`` (Fig. 6(b)) and ``contwrench experiment1``.
"""
from __future__ import annotations

import csv
import os
import secrets
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

__all__ = ["write_csv", "save_grid_map", "save_curves", "save_point_map", "save_bars", "save_scatter"]


def _named(stem: Path, suffix: str) -> Path:
    """``stem`` plus ``suffix`` (a stem may contain dots, e.g. ``robot.residuals``)."""
    return stem.with_name(stem.name + suffix)


def _create_sibling(path: Path) -> str:
    """Create an empty, unique hidden sibling of ``path`` and return its name.

    It is opened with mode 0o666, so the user's umask applies (0644 under
    umask 022), as for any file ``open(..., "w")`` creates.
    ``tempfile.mkstemp`` would give 0600, which the rename would keep.
    """
    for _ in range(100):
        tmp = str(path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"))
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free temporary name next to it")


def _replace_atomically(path: Path, write) -> None:
    """Call ``write(tmp)`` on a hidden sibling of ``path``, then rename it to ``path``.

    The one atomic-write helper of the research outputs (CSV and PNG); the
    result has the mode a plain ``open`` would give (it follows the umask).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_sibling(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_csv(path: str | os.PathLike[str], columns: Mapping[str, Sequence[float]],
              fmt: str = "%.9g") -> Path:
    """Write equal-length columns (header row first) atomically; returns the path."""
    path = Path(path)
    names = list(columns)
    data = [np.asarray(columns[k]).ravel() for k in names]
    if len({d.size for d in data}) > 1:
        raise ValueError(f"{path}: columns have different lengths "
                         f"{dict(zip(names, [d.size for d in data]))}")

    def write(tmp: str) -> None:
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            for row in zip(*data):
                writer.writerow([v if isinstance(v, str) else fmt % v for v in row])

    _replace_atomically(path, write)
    return path


def _figure(width: float = 6.4, height: float = 4.8):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save_png(fig, path: Path) -> Path:
    fig.tight_layout()
    _replace_atomically(path, lambda tmp: fig.savefig(tmp, format="png"))
    return path


def save_grid_map(stem: str | os.PathLike[str], x: np.ndarray, y: np.ndarray, z: np.ndarray, *,
                  xlabel: str, ylabel: str, zlabel: str, title: str,
                  names: tuple[str, str, str] = ("x", "y", "z")) -> tuple[Path, Path]:
    """Colour map of ``z[i, j]`` over the grid ``x[j]``, ``y[i]``; CSV in long form."""
    stem = Path(stem)
    X, Y = np.meshgrid(x, y)
    csv_path = write_csv(_named(stem, ".csv"), {names[0]: X, names[1]: Y, names[2]: z})
    fig = _figure()
    ax = fig.add_subplot()
    mesh = ax.pcolormesh(x, y, z, shading="auto", cmap="viridis")
    levels = ax.contour(x, y, z, colors="white", linewidths=0.6)
    ax.clabel(levels, fontsize=7, fmt="%.2f")
    fig.colorbar(mesh, ax=ax, label=zlabel)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return _save_png(fig, _named(stem, ".png")), csv_path


def _xy_plot(stem: Path, x: np.ndarray, groups: Mapping[str, np.ndarray], x_name: str, draw, *,
             xlabel: str, ylabel: str, title: str, logx: bool, logy: bool) -> tuple[Path, Path]:
    """Shared body of the x-y charts: CSV, one ``draw(ax, x, y, label)`` per group, axes, PNG."""
    csv_path = write_csv(_named(stem, ".csv"), {x_name: x, **groups})
    fig = _figure()
    ax = fig.add_subplot()
    for label, values in groups.items():
        draw(ax, x, values, label)
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save_png(fig, _named(stem, ".png")), csv_path


def save_curves(stem: str | os.PathLike[str], x: np.ndarray, curves: Mapping[str, np.ndarray], *,
                xlabel: str, ylabel: str, title: str, x_name: str = "x",
                logy: bool = False) -> tuple[Path, Path]:
    """Line plot of several curves over a common ``x``; CSV has one column per curve."""
    return _xy_plot(Path(stem), x, curves, x_name, lambda ax, u, v, label: ax.plot(u, v, label=label),
                    xlabel=xlabel, ylabel=ylabel, title=title, logx=False, logy=logy)


def save_point_map(stem: str | os.PathLike[str], columns: Mapping[str, np.ndarray], *,
                   x: str, y: str, value: str, xlabel: str, ylabel: str, zlabel: str, title: str,
                   scale: float = 1.0, marker: tuple[float, float] | None = None,
                   clip: float | None = None) -> tuple[Path, Path]:
    """Scattered values coloured over the plane (``x``, ``y`` columns, times ``scale`` on the axes).

    ``marker`` (in the scaled axis units) draws a cross, e.g. at a known nodule;
    ``clip`` caps the colour scale (the CSV keeps the raw values).
    """
    stem = Path(stem)
    csv_path = write_csv(_named(stem, ".csv"), columns)
    xs = np.asarray(columns[x]) * scale
    ys = np.asarray(columns[y]) * scale
    vs = np.asarray(columns[value], float)
    if clip is not None:
        vs = np.minimum(vs, clip)
    fig = _figure()
    ax = fig.add_subplot()
    if xs.size >= 3 and np.ptp(xs) > 0 and np.ptp(ys) > 0:
        try:
            filled = ax.tricontourf(xs, ys, vs, levels=14, cmap="magma")
            fig.colorbar(filled, ax=ax, label=zlabel)
        except (ValueError, RuntimeError):  # degenerate triangulation: points only
            filled = None
    ax.scatter(xs, ys, c="white", s=6, edgecolors="black", linewidths=0.3)
    if marker is not None:
        ax.plot([marker[0]], [marker[1]], "c+", markersize=14, mew=2, label="nodule (truth)")
        ax.legend(fontsize=8, loc="upper left")
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return _save_png(fig, _named(stem, ".png")), csv_path


def save_bars(stem: str | os.PathLike[str], labels: Sequence[str], series: Mapping[str, np.ndarray], *,
              ylabel: str, title: str, compare: Mapping[str, np.ndarray] | None = None,
              compare_title: str = "") -> tuple[Path, Path]:
    """Grouped bars (one group per label, one bar per series); CSV has one column per series.

    ``compare`` (same keys) adds a second panel below with the same layout,
    e.g. the paper's numbers; its columns go to the CSV with a ``ref `` prefix.
    """
    stem = Path(stem)
    columns: dict = {"label": np.asarray(labels, dtype=object), **series}
    if compare is not None:
        columns.update({f"ref {k}": v for k, v in compare.items()})
    csv_path = write_csv(_named(stem, ".csv"), columns)
    panels = [(series, title)] + ([(compare, compare_title)] if compare is not None else [])
    fig = _figure(7.5, 4.2 * len(panels))
    pos = np.arange(len(labels))
    width = 0.8 / max(len(series), 1)
    axes = [fig.add_subplot(len(panels), 1, i + 1) for i in range(len(panels))]
    for ax, (data, head) in zip(axes, panels):
        for k, (name, values) in enumerate(data.items()):
            ax.bar(pos + (k - (len(data) - 1) / 2) * width, values, width, label=name)
        ax.set_xticks(pos)
        ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=7)
        ax.axhline(0.0, color="black", linewidth=0.5)
        ax.set_ylabel(ylabel)
        ax.set_title(head)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    if len(axes) > 1:
        lo = min(ax.get_ylim()[0] for ax in axes)
        hi = max(ax.get_ylim()[1] for ax in axes)
        for ax in axes:
            ax.set_ylim(lo, hi)
    return _save_png(fig, _named(stem, ".png")), csv_path


def save_scatter(stem: str | os.PathLike[str], x: np.ndarray, groups: Mapping[str, np.ndarray], *,
                 xlabel: str, ylabel: str, title: str, x_name: str = "x", logx: bool = False,
                 logy: bool = False) -> tuple[Path, Path]:
    """Scatter of several y groups over a common ``x``; CSV has one column per group."""
    return _xy_plot(Path(stem), x, groups, x_name,
                    lambda ax, u, v, label: ax.scatter(u, v, s=6, alpha=0.6, label=label),
                    xlabel=xlabel, ylabel=ylabel, title=title, logx=logx, logy=logy)
