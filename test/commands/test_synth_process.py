"""``contwrench synth`` and ``contwrench process``: round trips, statistics, bad bags (no DDS)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.io.bags import JointStateSeries, read_bag, write_bag
from contwrench_ros.cli import main as cli_main
from contwrench_ros.online.pairing import pair_nearest
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import LoadCellModel, build_scenario

ROBOT = load_preset("xu_simaan_2010")
T0 = 1_700_000_000 * 10**9


def synth(tmp_path: Path, name: str, *extra: str, scenario: str = "table3") -> Path:
    out = tmp_path / name
    assert cli_main(["synth", "--scenario", scenario, "--out", str(out), *extra]) == 0
    return out


def process(bag: Path, out: Path, *extra: str) -> int:
    return cli_main(["process", str(bag), "--out", str(out), *extra])


def summary_of(out: Path) -> dict:
    return json.loads(out.with_name(out.name + ".summary.json").read_text())


def outputs_of(out: Path) -> list[Path]:
    return [p for p in out.parent.iterdir() if p.name.startswith(out.name)]


# ------------------------------------------------------------------ synth
def test_synth_writes_the_same_numbers_as_the_scenario(tmp_path):
    bag = synth(tmp_path, "s", "--rate", "200", "--noise-std", "0.01", "--seed", "3",
                "--friction", "0.02", scenario="sweep")
    samples = build_scenario("sweep", ROBOT, rate=200.0, seed=3,
                             load_cell=LoadCellModel(noise_std=0.01, friction=0.02))
    data = read_bag(bag)
    assert set(data.topics) == {"/joint_forces", "/configuration", "/wrench_truth"}
    jf, cfg, truth = data.joint_forces, data.configuration, data.wrench_truth
    assert list(jf.names) == ROBOT.joint_names and list(cfg.names) == ROBOT.configuration_names
    assert np.array_equal(jf.effort, samples.tau) and np.array_equal(jf.position, samples.q)
    assert np.array_equal(cfg.position, samples.psi)
    assert np.array_equal(np.hstack([truth.force, truth.torque]), samples.wrench)
    assert np.array_equal(jf.stamp_ns, T0 + np.round(samples.time * 1e9).astype(np.int64))
    assert np.array_equal(cfg.stamp_ns, jf.stamp_ns) and truth.frame_id == "b1"


def test_synth_refuses_bad_arguments_with_one_line(tmp_path, capsys):
    assert cli_main(["synth", "--scenario", "table3", "--rate", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("contwrench synth: error: --rate") and "\n" not in err
    assert cli_main(["synth", "--scenario", "table3", "--tool-offset", "1,2",
                     "--out", str(tmp_path / "x")]) == 2
    assert "--tool-offset" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    bag = synth(tmp_path, "y", "--rate", "10")
    assert cli_main(["synth", "--scenario", "table3", "--out", str(bag)]) == 2
    assert "--overwrite" in capsys.readouterr().err


# ------------------------------------------------------------------ process
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_noise_free_round_trip_recovers_the_truth(tmp_path, storage, capsys):
    bag = synth(tmp_path, "in", "--rate", "100", "--storage", storage, "--preload", "2.0")
    out = tmp_path / "est"
    assert process(bag, out, "--csv", "--storage", storage) == 0
    printed = capsys.readouterr().out
    assert "inputs read 1200 = outputs written 1200 + inputs rejected 0" in printed
    result, source = read_bag(out), read_bag(bag)
    w, t = result.wrench, source.wrench_truth
    assert np.array_equal(w.stamp_ns, source.joint_forces.stamp_ns)
    assert np.abs(np.hstack([w.force - t.force, w.torque - t.torque])).max() < 1e-9
    chi = result.performance_index.value
    assert chi.shape == (1200,) and np.all((chi > 0.2) & (chi < 1.0))
    s = summary_of(out)
    assert s["inputs_read"] == 1200 and s["outputs_written"] == 1200 and s["balanced"]
    assert max(s["error"]["rms"]) < 1e-9 and s["error"]["count"] == 1200
    rows = list(csv.reader(out.with_name("est.csv").open()))
    assert rows[0][:7] == ["stamp_ns", "fx", "fy", "fz", "mx", "my", "mz"] and len(rows) == 1201
    assert int(rows[1][0]) == T0


def test_noise_gives_errors_consistent_with_chi_times_noise(tmp_path):
    sigma = 0.01
    bag = synth(tmp_path, "in", "--rate", "300", "--noise-std", str(sigma), "--seed", "11",
                scenario="sweep")
    out = tmp_path / "est"
    assert process(bag, out) == 0
    result, source = read_bag(out), read_bag(bag)
    err = np.hstack([result.wrench.force - source.wrench_truth.force,
                     result.wrench.torque - source.wrench_truth.torque])
    chi = result.performance_index.value
    # white noise of std sigma on every channel: E||dW||^2 = sigma^2 chi^2 (chi of (23) is a Frobenius norm)
    measured = np.sqrt(np.mean(np.sum(err ** 2, axis=1)))
    predicted = sigma * np.sqrt(np.mean(chi ** 2))
    assert measured == pytest.approx(predicted, rel=0.08)
    assert np.abs(err.mean(axis=0)).max() < 5 * measured / np.sqrt(len(chi))
    s = summary_of(out)
    assert s["error"]["force_rms"] == pytest.approx(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, 1))))


def test_configuration_from_joint_positions_needs_no_configuration_topic(tmp_path):
    bag = synth(tmp_path, "in", "--rate", "20")
    data = read_bag(bag)
    only = tmp_path / "only_jf"
    write_bag(only, {"/joint_forces": data.joint_forces, "/wrench_truth": data.wrench_truth})
    out = tmp_path / "est"
    assert process(only, out, "--configuration-source", "joint_positions") == 0
    assert summary_of(out)["error"]["rms"][0] < 1e-9


def test_joint_positions_with_the_rod_and_a_stride_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    bag = synth(tmp_path, "in", "--rate", "20")
    out = tmp_path / "est"
    assert process(bag, out, "--model", "cosserat", "--configuration-source", "joint_positions",
                   "--stride", "2") == 2
    err = capsys.readouterr().err
    assert "--stride 2" in err and "joint_positions" in err and "Traceback" not in err
    assert not outputs_of(out)
    assert process(bag, out, "--model", "cosserat", "--configuration-source", "joint_positions",
                   "--joint-force-std", "0.01") == 2
    assert "no covariance with the rod from joint positions" in capsys.readouterr().err
    assert not outputs_of(out)


def test_rejections_are_counted_and_balance(tmp_path, capsys):
    samples = build_scenario("table3", ROBOT, rate=50.0)
    n = len(samples)
    stamp = T0 + np.arange(n, dtype=np.int64) * 20_000_000
    tau = samples.tau.copy()
    tau[5] = np.nan
    tau[7, 2] = np.inf
    keep = np.ones(n, bool)
    keep[100:110] = False  # ten joint-force samples lose their configuration
    bag = tmp_path / "in"
    write_bag(bag, {
        "/joint_forces": JointStateSeries(stamp_ns=stamp, names=tuple(ROBOT.joint_names), effort=tau),
        "/configuration": JointStateSeries(stamp_ns=stamp[keep], names=tuple(ROBOT.configuration_names),
                                           position=samples.psi[keep]),
    })
    out = tmp_path / "est"
    assert process(bag, out, "--max-time-difference", "0.005") == 0
    s = summary_of(out)
    assert s["inputs_read"] == n and s["outputs_written"] == n - 12 and s["inputs_rejected"] == 12
    assert s["rejected_by_reason"]["no configuration within max_time_difference"] == 10
    assert sum(v for k, v in s["rejected_by_reason"].items() if k.startswith("estimate")) == 2
    assert "error" not in s
    assert f"inputs read {n} = outputs written {n - 12} + inputs rejected 12" in capsys.readouterr().out
    w = read_bag(out).wrench
    assert np.all(np.isfinite(w.force)) and len(w) == n - 12


def test_pair_nearest_picks_the_closest_stamp_within_the_window():
    ref = np.array([30, 10, 20, 50], dtype=np.int64)
    index, found = pair_nearest(np.array([9, 14, 16, 26, 41, 70]), ref, 5)
    assert list(ref[index[found]]) == [10, 10, 20, 30, 50][: found.sum()]
    assert list(found) == [True, True, True, True, False, False]
    index, found = pair_nearest(np.array([1, 2]), np.array([], dtype=np.int64), 5)
    assert not found.any()


# ------------------------------------------------------------------ bad bags
def _bad_case(tmp_path, kind):
    if kind == "missing path":
        return tmp_path / "nope", "no such bag"
    if kind == "not a bag":
        (tmp_path / "plain").mkdir()
        return tmp_path / "plain", "not a rosbag2 bag"
    data = read_bag(synth(tmp_path, "src", "--rate", "10"))
    bag = tmp_path / kind.replace(" ", "_")
    if kind == "no configuration":
        write_bag(bag, {"/joint_forces": data.joint_forces})
        return bag, "/configuration"
    if kind == "no joint forces":
        write_bag(bag, {"/configuration": data.configuration})
        return bag, "/joint_forces"
    if kind == "unknown joint names":
        jf = data.joint_forces
        names = ("a", "b", "c", "d", "e", "f", "g", "h", "i")
        write_bag(bag, {"/joint_forces": JointStateSeries(stamp_ns=jf.stamp_ns, names=names, effort=jf.effort),
                        "/configuration": data.configuration})
        return bag, "unknown"
    if kind == "wrong width":
        jf = data.joint_forces
        write_bag(bag, {"/joint_forces": JointStateSeries(stamp_ns=jf.stamp_ns, effort=jf.effort[:, :4]),
                        "/configuration": data.configuration})
        return bag, "4 values"
    if kind == "no effort":
        jf = data.joint_forces
        write_bag(bag, {"/joint_forces": JointStateSeries(stamp_ns=jf.stamp_ns, names=jf.names,
                                                          position=jf.position),
                        "/configuration": data.configuration})
        return bag, "effort"
    if kind == "all samples unusable":
        jf = data.joint_forces
        write_bag(bag, {"/joint_forces": JointStateSeries(stamp_ns=jf.stamp_ns, names=jf.names,
                                                          effort=np.full_like(jf.effort, np.nan)),
                        "/configuration": data.configuration})
        return bag, "no sample could be estimated"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing path", "not a bag", "no configuration", "no joint forces",
                                  "unknown joint names", "wrong width", "no effort",
                                  "all samples unusable"])
def test_unusable_bag_gives_one_line_error_nonzero_exit_and_no_output(tmp_path, capsys, kind):
    bag, words = _bad_case(tmp_path, kind)
    capsys.readouterr()
    out = tmp_path / "result"
    code = process(bag, out, "--csv")
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert err.startswith("contwrench process: error: ") and "\n" not in err
    assert words in err
    assert outputs_of(out) == []
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".result")]


def test_existing_output_is_refused_without_overwrite(tmp_path, capsys):
    bag = synth(tmp_path, "in", "--rate", "10")
    out = tmp_path / "est"
    assert process(bag, out) == 0
    first = summary_of(out)
    assert process(bag, out) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert process(bag, out, "--overwrite", "--prior", "force") == 0
    assert summary_of(out)["prior"] == "force" and first["prior"] == "min_norm"
