"""``contwrench plot BAG --out DIR`` on the installed sample bags: readable, non-blank PNGs."""
from __future__ import annotations

import os
import pty
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.io.bags import WrenchSeries, ScalarSeries, read_bag, write_bag
from contwrench_ros.cli import main
from contwrench_ros.commands.plot import OUTPUTS

matplotlib_image = pytest.importorskip("matplotlib.image")


@pytest.fixture(scope="module")
def sample_bags(install_prefix):
    root = install_prefix / "share" / "contwrench_ros" / "bags"
    assert (root / "table3" / "metadata.yaml").is_file(), f"sample bags not installed under {root}"
    return root


def _check_png(path, min_colours=20):
    image = matplotlib_image.imread(str(path))
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 300, image.shape
    rgb = image[..., :3].reshape(-1, 3)
    assert rgb.std() > 0.05  # not blank
    assert len(np.unique((rgb * 255).round().astype(np.uint8), axis=0)) >= min_colours  # lines, text, colours
    return image


def test_plot_offline_estimate_of_a_sample_bag(sample_bags, tmp_path, capsys):
    out = tmp_path / "pictures"
    assert main(["plot", str(sample_bags / "table3"), "--out", str(out)]) == 0
    printed = capsys.readouterr()
    for name in OUTPUTS:
        assert str(out / name) in printed.out
        _check_png(out / name)
    assert "offline estimate" in printed.out and "1200 estimates" in printed.out
    assert "0 joint-force samples without one" in printed.out
    assert printed.err == ""  # not a terminal: no progress bar
    # outputs are not replaced silently
    assert main(["plot", str(sample_bags / "table3"), "--out", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["plot", str(sample_bags / "sweep"), "--out", str(out), "--overwrite", "--snapshots", "2"]) == 0
    assert "2 shape snapshots" in capsys.readouterr().out


def test_plot_recorded_wrench_counts_the_samples_without_one(sample_bags, tmp_path, capsys):
    """A bag with /wrench (as recorded live): drawn as recorded; missing estimates are counted."""
    processed = tmp_path / "processed"
    assert main(["process", str(sample_bags / "sweep"), "--out", str(processed)]) == 0
    source = read_bag(sample_bags / "sweep")
    est = read_bag(processed)
    w, chi = est.wrench, est.performance_index
    keep = np.ones(len(w), bool)
    keep[100:137] = False  # 37 estimates lost
    bag = tmp_path / "live"
    write_bag(bag, {
        "/joint_forces": source.joint_forces, "/configuration": source.configuration,
        "/wrench_truth": source.wrench_truth,
        "/wrench": WrenchSeries(stamp_ns=w.stamp_ns[keep], force=w.force[keep], torque=w.torque[keep],
                                frame_id=w.frame_id),
        "/performance_index": ScalarSeries(stamp_ns=chi.stamp_ns[keep], value=chi.value[keep]),
    })
    capsys.readouterr()
    out = tmp_path / "pictures"
    assert main(["plot", str(bag), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "recorded /wrench" in printed
    assert f"{keep.sum()} estimates, 37 joint-force samples without one" in printed
    for name in OUTPUTS:
        _check_png(out / name)
    # the same bag estimated offline: every sample has an estimate again
    assert main(["plot", str(bag), "--out", str(tmp_path / "offline"), "--source", "offline"]) == 0
    assert f"{len(w)} estimates, 0 joint-force" in capsys.readouterr().out


def test_plot_without_configuration_draws_no_shape(sample_bags, tmp_path, capsys):
    processed = tmp_path / "processed"
    assert main(["process", str(sample_bags / "table3"), "--out", str(processed)]) == 0
    capsys.readouterr()
    out = tmp_path / "pictures"
    assert main(["plot", str(processed), "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "recorded /wrench" in printed.out and "shape.png not drawn" in printed.err
    _check_png(out / "wrench.png")
    _check_png(out / "quality.png")
    assert not (out / "shape.png").exists()
    assert main(["plot", str(processed), "--out", str(out), "--overwrite", "--source", "offline"]) == 2
    assert "neither /wrench nor usable /joint_forces" in capsys.readouterr().err


def test_plot_bad_input(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "no such bag" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["plot", str(tmp_path / "missing"), "--out", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err


def _run_on_terminal(args, tmp_path):
    """Run ``python -m contwrench_ros`` with standard error on a pseudo-terminal; its stderr text."""
    leader, follower = pty.openpty()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "contwrench_ros", *args], stdout=subprocess.PIPE,
                                stderr=follower, cwd=tmp_path)
        os.close(follower)
        chunks = []
        while True:
            try:
                data = os.read(leader, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=120)
        assert proc.returncode == 0
        return b"".join(chunks).decode(errors="replace")
    finally:
        os.close(leader)


def test_progress_bar_only_on_a_terminal(sample_bags, tmp_path):
    bag = str(sample_bags / "table3")
    shown = _run_on_terminal(["plot", bag, "--out", str(tmp_path / "a")], tmp_path)
    assert "100%" in shown and "[" in shown and "shape.png" in shown
    hidden = _run_on_terminal(["plot", bag, "--out", str(tmp_path / "b"), "--no-progress"], tmp_path)
    assert "%" not in hidden
    piped = subprocess.run([sys.executable, "-m", "contwrench_ros", "plot", bag, "--out", str(tmp_path / "c")],
                           capture_output=True, text=True, timeout=120)
    assert piped.returncode == 0 and piped.stderr == ""


def test_lines_keep_spikes_and_break_at_gaps():
    from contwrench_ros.commands.plot import MAX_LINE_POINTS, _thin

    t = np.arange(200_000, dtype=float) * 1e-3
    y = np.sin(t)
    y[123_457] = 50.0
    u, v = _thin(t, y)
    assert u.size <= MAX_LINE_POINTS + 2 and np.nanmax(v) == 50.0 and not np.isnan(v).any()
    assert np.all(np.diff(u) > 0)
    gap = np.delete(np.arange(1000, dtype=float), np.arange(400, 450))
    u, v = _thin(gap, gap)
    assert np.isnan(v).sum() == 1 and u.size == gap.size + 1
    assert np.nanmax(u[:400]) == 399.0 and np.isnan(u[400]) and u[401] == 450.0
