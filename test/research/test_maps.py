"""The performance index as design charts: the paper's statements about chi (Section III-D, E)."""
import dataclasses
import subprocess
import sys

import numpy as np

from contwrench_ros.commands.map import one_segment_grid, palpation_index, ratio_curves, scale_lengths
from contwrench_ros.estimation.estimator import performance_index
from contwrench_ros.core.robot import load_preset


def test_chi_proportional_to_r_at_fixed_geometry_and_pose():
    robot = load_preset()
    psi = np.radians([[50, 90, 75, 30, 10, 60], [60, -150, 60, 45, 10, 60]])
    double = robot.replace(segments=tuple(dataclasses.replace(s, pitch_radius=2 * s.pitch_radius)
                                          for s in robot.segments))
    assert np.allclose(performance_index(double, psi), 2 * performance_index(robot, psi), rtol=1e-9)


def test_one_segment_chi_depends_on_theta_not_delta():
    theta, delta, chi = one_segment_grid(load_preset(), 31)
    along_delta = np.ptp(chi, axis=0) / chi.mean(axis=0)
    along_theta = np.ptp(chi, axis=1) / chi.mean(axis=1)
    assert along_delta.max() < 0.01 and along_theta.min() > 0.2


def test_larger_length_to_radius_ratio_gives_smaller_chi_in_mm():
    theta, curves = ratio_curves(scale_lengths(load_preset(), 1000.0), [5, 10, 20, 30], 9)
    stacked = np.stack([curves[k] for k in (5, 10, 20, 30)])
    assert np.all(np.diff(stacked, axis=0) < 0)
    # chi ~ r / L: doubling L/r halves chi within 10 %
    assert np.allclose(curves[20] / curves[10], 0.5, rtol=0.1)


def test_in_si_units_one_segment_chi_hardly_depends_on_length():
    theta, curves = ratio_curves(load_preset(), [5, 30], 9)
    assert np.allclose(curves[5], curves[30], rtol=0.05)


def test_table_ii_robot_over_palpation_poses_near_paper_span():
    pts, chi, ok = palpation_index(load_preset(), (11, 9), [0, 0, 0.025])
    assert ok.all()
    c = chi[ok]
    assert 0.21 <= np.median(c) <= 0.76
    assert np.mean((c >= 0.21) & (c <= 0.76)) > 0.5
    assert c.min() > 0.05  # some poses are better than the paper's 0.21, none is perfect


def test_map_command_writes_pngs_and_csvs(tmp_path):
    out = subprocess.run([sys.executable, "-m", "contwrench_ros", "map", "--out", str(tmp_path),
                          "--resolution", "11", "--scan-grid", "5,4"], capture_output=True, text=True,
                         check=True).stdout
    for stem in ("chi_one_segment", "chi_ratio", "chi_palpation"):
        assert (tmp_path / f"{stem}.png").stat().st_size > 1000
        assert (tmp_path / f"{stem}.csv").read_text().count("\n") > 5
    assert "20 of 20 scan points reachable" in out
    csv = np.genfromtxt(tmp_path / "chi_one_segment.csv", delimiter=",", names=True)
    assert csv.size == 121 and np.all(csv["chi"] > 0)


def test_map_command_rejects_bad_ratio(tmp_path):
    p = subprocess.run([sys.executable, "-m", "contwrench_ros", "map", "--out", str(tmp_path),
                        "--ratios", "0,5"], capture_output=True, text=True)
    assert p.returncode == 2 and "--ratios" in p.stderr


def test_map_in_mm_does_not_compare_with_the_papers_si_span(tmp_path):
    out = subprocess.run([sys.executable, "-m", "contwrench_ros", "map", "--out", str(tmp_path),
                          "--resolution", "5", "--scan-grid", "3,2", "--ik-solutions", "1", "--length-unit", "mm"],
                         capture_output=True, text=True, check=True).stdout
    assert "not compared with the paper's 0.21 .. 0.76" in out and "% within" not in out


def test_contour_labels_have_enough_decimals_to_differ():
    from contwrench_ros.research.plots import _contour_format

    for levels in ([0.0040, 0.0042, 0.0044], [0.16, 0.17, 0.18], [10.0, 20.0], [0.5, 1.0]):
        labels = [_contour_format(levels) % v for v in levels]
        assert len(set(labels)) == len(levels), labels
    assert _contour_format([0.0040, 0.0042]) == "%.4f"


def test_log_axis_only_for_data_spanning_more_than_a_factor_of_20():
    from contwrench_ros.research.plots import _wants_log

    theta, curves = ratio_curves(load_preset(), [5, 30], 9)  # SI: chi 0.004 .. 0.006
    assert not _wants_log(list(curves.values()))
    assert _wants_log([np.array([1.0, 300.0])]) and not _wants_log([np.array([-1.0, 300.0])])


def test_bar_panels_hold_one_unit_each_with_a_legend():
    from contwrench_ros.research.plots import bars_figure

    series = {"fx [g]": np.ones(3), "fy [g]": -np.ones(3), "mx [mN m]": 2 * np.ones(3)}
    fig = bars_figure(["c1 15g", "c1 25g", "c2 15g"], series, ylabel="sensed - actual", title="sim",
                      compare={k: v / 2 for k, v in series.items()}, compare_title="paper", xlabel="case")
    assert len(fig.axes) == 4  # rows g and mN m, columns simulated and paper
    for ax in fig.axes:
        unit = ax.get_ylabel().rsplit("[", 1)[1].rstrip("]")
        names = [t.get_text() for t in ax.get_legend().get_texts()]
        assert names and all(n.endswith(f"[{unit}]") for n in names), (ax.get_ylabel(), names)
    assert {ax.get_ylabel() for ax in fig.axes} == {"sensed - actual [g]", "sensed - actual [mN m]"}
