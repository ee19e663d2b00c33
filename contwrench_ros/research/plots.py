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


def _contour_format(levels: np.ndarray) -> str:
    """A ``%.Nf`` format with enough decimals to tell neighbouring contour levels apart."""
    levels = np.asarray(levels, float)
    step = np.min(np.diff(levels)) if levels.size > 1 else abs(levels[0]) if levels.size else 1.0
    if not (np.isfinite(step) and step > 0):
        return "%.3g"
    return f"%.{max(0, int(np.ceil(-np.log10(step) + 1e-9)))}f"


def _line_legend_handle(**style):
    from matplotlib.lines import Line2D

    return Line2D([], [], **style)


def save_grid_map(stem: str | os.PathLike[str], x: np.ndarray, y: np.ndarray, z: np.ndarray, *,
                  xlabel: str, ylabel: str, zlabel: str, title: str,
                  names: tuple[str, str, str] = ("x", "y", "z")) -> tuple[Path, Path]:
    """Colour map of ``z[i, j]`` over the grid ``x[j]``, ``y[i]``; CSV in long form.

    White contour lines are labelled with as many decimals as their spacing
    needs (a 0.004 .. 0.006 range gets 0.0042, 0.0044, ..., not 0.00).
    """
    stem = Path(stem)
    X, Y = np.meshgrid(x, y)
    csv_path = write_csv(_named(stem, ".csv"), {names[0]: X, names[1]: Y, names[2]: z})
    fig = _figure()
    ax = fig.add_subplot()
    mesh = ax.pcolormesh(x, y, z, shading="auto", cmap="viridis")
    if np.ptp(z) > 0:
        levels = ax.contour(x, y, z, colors="white", linewidths=0.6)
        ax.clabel(levels, fontsize=7, fmt=_contour_format(levels.levels))
        ax.legend(handles=[_line_legend_handle(color="white", linewidth=0.6, label="contours of the colour scale")],
                  fontsize=7, loc="upper left", facecolor="0.6", framealpha=0.8)
    fig.colorbar(mesh, ax=ax, label=zlabel)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    return _save_png(fig, _named(stem, ".png")), csv_path


_STYLES = [dict(linestyle="-", marker="o"), dict(linestyle="--", marker="s"), dict(linestyle=":", marker="^"),
           dict(linestyle="-.", marker="v"), dict(linestyle=(0, (5, 1, 1, 1)), marker="D"),
           dict(linestyle=(0, (1, 2)), marker="x")]


def _wants_log(values: Sequence[np.ndarray]) -> bool:
    """A log axis only when the positive values span more than a factor of 20."""
    v = np.concatenate([np.asarray(a, float).ravel() for a in values]) if len(values) else np.empty(0)
    v = v[np.isfinite(v)]
    return bool(v.size and v.min() > 0 and v.max() / v.min() > 20.0)


def _log_axis(axis) -> None:
    """Log scale with labels at 1, 2 and 5 of each decade (never a bare two-label axis)."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator

    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
    axis.set_minor_locator(LogLocator(base=10.0, subs=np.arange(1, 10)))


def _xy_plot(stem: Path, x: np.ndarray, groups: Mapping[str, np.ndarray], x_name: str, draw, *,
             xlabel: str, ylabel: str, title: str, logx: bool | None, logy: bool | None,
             note: str = "", reference: tuple[float, str] | None = None) -> tuple[Path, Path]:
    """Shared body of the x-y charts: CSV, one ``draw(ax, x, y, label, style)`` per group, axes, PNG.

    ``logx``/``logy`` None choose a log axis when the data span more than a
    factor of 20; ``reference`` (value, label) draws a horizontal line;
    ``note`` is a line of text in the panel.
    """
    csv_path = write_csv(_named(stem, ".csv"), {x_name: x, **groups})
    fig = _figure()
    ax = fig.add_subplot()
    for k, (label, values) in enumerate(groups.items()):
        draw(ax, x, values, label, _STYLES[k % len(_STYLES)])
    if reference is not None:
        ax.axhline(reference[0], color="black", linewidth=1.0, linestyle="--", label=reference[1])
    if logx if logx is not None else _wants_log([x]):
        ax.set_xscale("log")
        _log_axis(ax.xaxis)
    if logy if logy is not None else _wants_log(list(groups.values())):
        ax.set_yscale("log")
        _log_axis(ax.yaxis)
    if note:
        ax.text(0.02, 0.02, note, transform=ax.transAxes, fontsize=7, va="bottom", ha="left",
                bbox=dict(facecolor="white", alpha=0.8, edgecolor="0.8"))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    return _save_png(fig, _named(stem, ".png")), csv_path


def save_curves(stem: str | os.PathLike[str], x: np.ndarray, curves: Mapping[str, np.ndarray], *,
                xlabel: str, ylabel: str, title: str, x_name: str = "x",
                logy: bool | None = None, note: str = "") -> tuple[Path, Path]:
    """Line plot of several curves over a common ``x``; CSV has one column per curve.

    Each curve has its own line style and markers, so curves that coincide
    stay visible one above the other.
    """
    n = max(len(curves), 1)
    every = max(len(np.asarray(x)) // 8, 1)

    def draw(ax, u, v, label, style):
        k = list(curves).index(label)
        ax.plot(u, v, label=label, markevery=(k * every // n, every), markersize=5, fillstyle="none", **style)

    return _xy_plot(Path(stem), x, curves, x_name, draw, xlabel=xlabel, ylabel=ylabel, title=title,
                    logx=False, logy=logy, note=note)


def save_point_map(stem: str | os.PathLike[str], columns: Mapping[str, np.ndarray], *,
                   x: str, y: str, value: str, xlabel: str, ylabel: str, zlabel: str, title: str,
                   scale: float = 1.0, marker: tuple[float, float] | None = None,
                   clip: float | None = None, points_label: str = "sample point") -> tuple[Path, Path]:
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
    ax.scatter(xs, ys, c="white", s=6, edgecolors="black", linewidths=0.3, label=points_label)
    if marker is not None:
        ax.plot([marker[0]], [marker[1]], "c+", markersize=14, mew=2, label="nodule (truth)")
    ax.legend(fontsize=7, loc="upper left", framealpha=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    return _save_png(fig, _named(stem, ".png")), csv_path


def _unit_of(name: str) -> str:
    """The unit in the trailing brackets of a series name (``"fx [g]"`` -> ``"g"``), or ``""``."""
    name = name.strip()
    if name.endswith("]") and "[" in name:
        return name[name.rindex("[") + 1:-1]
    return ""


def save_bars(stem: str | os.PathLike[str], labels: Sequence[str], series: Mapping[str, np.ndarray], *,
              ylabel: str, title: str, compare: Mapping[str, np.ndarray] | None = None,
              compare_title: str = "", xlabel: str = "") -> tuple[Path, Path]:
    """Grouped bars (one group per label, one bar per series); CSV has one column per series.

    Series are split by the unit in their names' brackets (``"fx [g]"``,
    ``"mx [mN m]"``): one row of panels per unit, so no axis mixes units;
    each panel has its own legend and its y label ends with the unit.
    ``compare`` (same keys) adds a column of panels on the right with the same
    layout and y range per row, e.g. the paper's numbers; its columns go to
    the CSV with a ``ref `` prefix.
    """
    stem = Path(stem)
    columns: dict = {"label": np.asarray(labels, dtype=object), **series}
    if compare is not None:
        columns.update({f"ref {k}": v for k, v in compare.items()})
    csv_path = write_csv(_named(stem, ".csv"), columns)
    fig = bars_figure(labels, series, ylabel=ylabel, title=title, compare=compare, compare_title=compare_title,
                      xlabel=xlabel)
    return _save_png(fig, _named(stem, ".png")), csv_path


def bars_figure(labels: Sequence[str], series: Mapping[str, np.ndarray], *, ylabel: str, title: str,
                compare: Mapping[str, np.ndarray] | None = None, compare_title: str = "", xlabel: str = ""):
    """The figure of :func:`save_bars` (one row of panels per unit, one column per data set)."""
    units = list(dict.fromkeys(_unit_of(k) for k in series))
    panels = [(series, title)] + ([(compare, compare_title)] if compare is not None else [])
    fig = _figure(6.5 * len(panels), 3.6 * len(units))
    pos = np.arange(len(labels))
    for row, unit in enumerate(units):
        keys = [k for k in series if _unit_of(k) == unit]
        width = 0.8 / max(len(keys), 1)
        row_axes = []
        for col, (data, head) in enumerate(panels):
            ax = fig.add_subplot(len(units), len(panels), row * len(panels) + col + 1)
            row_axes.append(ax)
            for k, name in enumerate(keys):
                ax.bar(pos + (k - (len(keys) - 1) / 2) * width, data[name], width, label=name,
                       color=f"C{list(series).index(name)}")
            ax.set_xticks(pos)
            ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=7)
            ax.axhline(0.0, color="black", linewidth=0.5)
            ax.set_ylabel(f"{ylabel} [{unit}]" if unit else ylabel)
            if xlabel and row == len(units) - 1:
                ax.set_xlabel(xlabel, fontsize=8)
            ax.set_title(head, fontsize=10)
            ax.grid(True, axis="y", alpha=0.3)
            ax.legend(fontsize=7, ncol=len(keys), loc="upper left")
        lo = min(ax.get_ylim()[0] for ax in row_axes)
        hi = max(ax.get_ylim()[1] for ax in row_axes)
        for ax in row_axes:
            ax.set_ylim(lo, hi + 0.15 * (hi - lo))  # room for the legend
    return fig


def save_scatter(stem: str | os.PathLike[str], x: np.ndarray, groups: Mapping[str, np.ndarray], *,
                 xlabel: str, ylabel: str, title: str, x_name: str = "x", logx: bool | None = False,
                 logy: bool | None = False, reference: tuple[float, str] | None = None,
                 note: str = "") -> tuple[Path, Path]:
    """Scatter of several y groups over a common ``x``; CSV has one column per group.

    ``reference`` (value, label) draws a dashed horizontal line, e.g. the
    noise model's 1; ``note`` is a line of text in the panel.
    """
    markers = "o^sv"

    def draw(ax, u, v, label, style):
        k = list(groups).index(label)
        ax.scatter(u, v, s=6, alpha=0.6, label=label, marker=markers[k % len(markers)])

    return _xy_plot(Path(stem), x, groups, x_name, draw, xlabel=xlabel, ylabel=ylabel, title=title,
                    logx=logx, logy=logy, note=note, reference=reference)
