"""The ``contwrench estimate`` and ``contwrench index`` subcommands, run as real processes."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import contwrench_ros
from contwrench_ros.estimation.estimator import estimate_wrench, performance_index
from contwrench_ros.core.robot import load_preset, preset_path, robot_to_dict
from contwrench_ros.models.constant_curvature.kinematics import jacobian_q, jacobian_x
from contwrench_ros.models.constant_curvature.statics import energy_gradient, joint_forces_for_wrench

IMPORT_ROOT = Path(contwrench_ros.__file__).resolve().parents[1]
SUMMARY = re.compile(r"read (\d+) lines: (\d+) estimated, (\d+) rejected")
PSI = [1.0, 0.3, 1.2, -1.0, 1.1, 2.0]


def contwrench(*args, stdin: bytes | str = b"", cwd=None) -> subprocess.CompletedProcess:
    """``python -m contwrench_ros ARGS`` with the package importable, output captured."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(IMPORT_ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    if isinstance(stdin, str):
        stdin = stdin.encode()
    return subprocess.run([sys.executable, "-m", "contwrench_ros", *map(str, args)], input=stdin,
                          capture_output=True, env=env, cwd=cwd, timeout=300)


def good_samples(robot, count, seed=0):
    rng = np.random.default_rng(seed)
    psi = np.empty((count, robot.n_config))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(0.2, 1.2, (count, robot.n_segments))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (count, robot.n_segments))
    W = rng.normal(0.0, [0.3, 0.3, 0.3, 0.005, 0.005, 0.005], (count, 6))
    tau = joint_forces_for_wrench(robot, psi, W, preload=2.0)
    return psi, tau


def jsonl(psi, tau):
    return "".join(json.dumps({"psi": list(map(float, p)), "tau": list(map(float, t))}) + "\n"
                   for p, t in zip(psi, tau))


def parse_output(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines()]


# (line text, fragments the error must contain); None means a valid line
def mixed_lines(psi, tau):
    p, t = list(map(float, psi[0])), list(map(float, tau[0]))
    return [
        (json.dumps({"psi": p, "tau": t}), None),
        ('{"psi": [1.0, 0.3,', ["malformed JSON"]),
        (json.dumps({"psi": p[:5], "tau": t}), ["psi", "expected 6", "got 5"]),
        (json.dumps({"psi": p, "tau": t + [0.0]}), ["tau", "expected 9", "got 10"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(t[3]), "NaN", 1), ["NaN", "non-finite"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(p[1]), "Infinity", 1), ["Infinity", "non-finite"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(p[2]), "-Infinity", 1), ["Infinity", "non-finite"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(t[0]), "1e999", 1), ["tau[0]", "non-finite"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(t[1]), "1" + "0" * 400, 1), ["tau[1]", "non-finite"]),
        (json.dumps({"psi": p, "tau": t}).replace(str(t[2]), "7" * 5000, 1), ["malformed JSON"]),
        ("[" * 100000, ["malformed JSON"]),
        (json.dumps({"tau": t}), ["missing key", "psi"]),
        (json.dumps({"psi": p}), ["missing key", "tau"]),
        (json.dumps([p, t]), ["JSON object", "list"]),
        ("42", ["JSON object", "int"]),
        ('"psi"', ["JSON object", "str"]),
        (json.dumps({"psi": p[:1] + ["1.2"] + p[2:], "tau": t}), ["psi[1]", "number", "str"]),
        (json.dumps({"psi": p, "tau": t[:4] + [True] + t[5:]}), ["tau[4]", "number", "bool"]),
        (json.dumps({"psi": p, "tau": t[:4] + [None] + t[5:]}), ["tau[4]", "number"]),
        (json.dumps({"psi": "1,2,3", "tau": t}), ["psi", "list"]),
        ("", ["blank line"]),
        ("   \t", ["blank line"]),
        (json.dumps({"psi": [np.pi / 2 - 3.5] + p[1:], "tau": t}), ["out of model range", "segment 1"]),
        (json.dumps({"psi": list(map(float, psi[1])), "tau": list(map(float, tau[1])), "id": 7}), None),
    ]


def test_mixed_good_and_bad_lines(tmp_path):
    robot = load_preset()
    psi, tau = good_samples(robot, 2)
    lines = mixed_lines(psi, tau)
    text = "\n".join(line for line, _ in lines) + "\n"
    proc = contwrench("estimate", "--batch-size", "4", stdin=text)
    assert proc.returncode == 0, proc.stderr
    out = parse_output(proc.stdout.decode())
    assert len(out) == len(lines)
    expected = estimate_wrench(robot, psi, tau)
    good_rows = iter(range(2))
    for number, ((line, fragments), record) in enumerate(zip(lines, out), start=1):
        if fragments is None:
            assert record["ok"] is True, (number, record)
            i = next(good_rows)
            assert set(record) >= {"ok", "force", "torque", "chi", "rank", "cond", "residual"}
            np.testing.assert_allclose(record["force"], expected.force[i], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(record["torque"], expected.torque[i], rtol=1e-12, atol=1e-15)
            assert record["chi"] == pytest.approx(float(expected.chi[i]), rel=1e-12)
            assert record["rank"] == int(expected.rank[i]) == 6
            assert record["cond"] == pytest.approx(float(expected.cond[i]), rel=1e-12)
        else:
            assert record["ok"] is False and set(record) == {"ok", "error"}, (number, record)
            assert record["error"].startswith(f"line {number}: "), record
            for fragment in fragments:
                assert fragment in record["error"], (number, fragment, record["error"])
    n_bad = sum(1 for _, f in lines if f is not None)
    summary = SUMMARY.search(proc.stderr.decode())
    assert summary, proc.stderr
    assert tuple(map(int, summary.groups())) == (len(lines), len(lines) - n_bad, n_bad)


def test_strict_exit_code_and_clean_runs():
    robot = load_preset()
    psi, tau = good_samples(robot, 3)
    clean = contwrench("estimate", "--strict", stdin=jsonl(psi, tau))
    assert clean.returncode == 0 and len(parse_output(clean.stdout.decode())) == 3
    dirty = contwrench("estimate", "--strict", stdin=jsonl(psi, tau) + "{oops\n")
    assert dirty.returncode == 3
    assert len(parse_output(dirty.stdout.decode())) == 4
    assert "4 lines: 3 estimated, 1 rejected" in dirty.stderr.decode()


def test_non_utf8_line_is_reported_not_fatal():
    robot = load_preset()
    psi, tau = good_samples(robot, 1)
    data = b'{"psi": [\xff]}\n' + jsonl(psi, tau).encode()
    proc = contwrench("estimate", stdin=data)
    assert proc.returncode == 0
    out = parse_output(proc.stdout.decode())
    assert [r["ok"] for r in out] == [False, True]
    assert "UTF-8" in out[0]["error"]


def test_last_line_without_newline_and_empty_input():
    robot = load_preset()
    psi, tau = good_samples(robot, 2)
    proc = contwrench("estimate", stdin=jsonl(psi, tau).rstrip("\n"))
    assert [r["ok"] for r in parse_output(proc.stdout.decode())] == [True, True]
    empty = contwrench("estimate", stdin=b"")
    assert empty.returncode == 0 and empty.stdout == b""
    assert "read 0 lines: 0 estimated, 0 rejected" in empty.stderr.decode()


@pytest.mark.parametrize("batch_size", [1, 7, 4096])
def test_many_lines_in_order_match_core(tmp_path, batch_size):
    robot = load_preset()
    psi, tau = good_samples(robot, 50, seed=3)
    source = tmp_path / "in.jsonl"
    source.write_text(jsonl(psi, tau))
    target = tmp_path / "out.jsonl"
    proc = contwrench("estimate", "--input", source, "--output", target, "--batch-size", batch_size)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == b""
    out = parse_output(target.read_text())
    expected = estimate_wrench(robot, psi, tau)
    # the CLI's batches and the core's may take different LU paths: both round b = grad E - J_nq^T tau (15),
    # computed from far larger terms, and that reaches the wrench through ||(J_nx^T)^-1||
    terms = (np.linalg.norm(energy_gradient(robot, psi), axis=1)
             + np.linalg.norm(np.einsum("nji,nj->ni", jacobian_q(robot, psi), tau), axis=1))
    inverse = np.linalg.norm(np.linalg.inv(np.swapaxes(jacobian_x(robot, psi), 1, 2)), axis=(1, 2))
    bound = 50 * np.finfo(float).eps * (inverse * terms + np.linalg.norm(expected.wrench, axis=1))
    got = np.array([r["force"] + r["torque"] for r in out])
    assert (np.abs(got - expected.wrench).max(axis=1) <= bound).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.jsonl", "out.jsonl"]  # no temporary left


def test_options_reach_the_core(tmp_path):
    robot = load_preset("one_segment")
    robot_file = tmp_path / "one.yaml"
    robot_file.write_text(yaml.safe_dump(robot_to_dict(robot)))
    psi, tau = good_samples(robot, 5, seed=4)
    cases = [
        (["--prior", "force"], dict(prior="force")),
        (["--prior", "direction", "--direction", "0,0,-2"], dict(prior="direction", direction=(0, 0, -1))),
        (["--tool-offset", "0,0,0.025", "--rcond", "1e-4"], dict(tool_offset=(0, 0, 0.025), rcond=1e-4)),
    ]
    for args, kw in cases:
        proc = contwrench("estimate", "--robot", robot_file, *args, stdin=jsonl(psi, tau))
        assert proc.returncode == 0, (args, proc.stderr)
        out = parse_output(proc.stdout.decode())
        expected = estimate_wrench(robot, psi, tau, **kw)
        np.testing.assert_allclose([r["force"] + r["torque"] for r in out], expected.wrench,
                                   rtol=1e-12, atol=1e-15, err_msg=str(args))
        assert [r["rank"] for r in out] == [2] * 5


def test_output_is_atomic_when_the_run_fails(tmp_path):
    # a robot file error stops the run before anything is written; the old output stays intact
    target = tmp_path / "out.jsonl"
    target.write_text("previous\n")
    proc = contwrench("estimate", "--robot", tmp_path / "missing.yaml", "--output", target, stdin="{}\n")
    assert proc.returncode == 2
    assert target.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.jsonl"]


def test_output_appears_only_at_the_end(tmp_path):
    # while standard input is still open, the target does not exist yet
    robot = load_preset()
    psi, tau = good_samples(robot, 3)
    target = tmp_path / "out.jsonl"
    env = dict(os.environ, PYTHONPATH=str(IMPORT_ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "contwrench_ros", "estimate", "--output", str(target),
                             "--batch-size", "1"], stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        proc.stdin.write(jsonl(psi[:1], tau[:1]).encode())
        proc.stdin.flush()
        # wait until the first batch has been flushed to the temporary file
        partial = None
        for _ in range(1200):
            found = [p for p in tmp_path.iterdir() if p.name != "out.jsonl"]
            if found and found[0].stat().st_size > 0:
                partial = found[0]
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        assert partial is not None and partial.name.startswith(".out.jsonl")
        assert not target.exists()
        proc.stdin.write(jsonl(psi[1:], tau[1:]).encode())
        proc.stdin.close()
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert len(parse_output(target.read_text())) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["out.jsonl"]


def test_streams_answers_before_end_of_input():
    # default batch size: a quiet producer still gets each answer before it closes the pipe
    robot = load_preset()
    psi, tau = good_samples(robot, 2)
    env = dict(os.environ, PYTHONPATH=str(IMPORT_ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "contwrench_ros", "estimate"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        for k in range(2):
            proc.stdin.write(jsonl(psi[k:k + 1], tau[k:k + 1]).encode())
            proc.stdin.flush()
            record = json.loads(proc.stdout.readline())  # blocks until the answer arrives
            assert record["ok"] is True
            np.testing.assert_allclose(record["force"], estimate_wrench(robot, psi[k], tau[k]).force,
                                       rtol=1e-12, atol=1e-15)
        proc.stdin.close()
        assert proc.wait(timeout=120) == 0
        assert proc.stdout.read() == b""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("args, fragments", [
    (["--robot", "/nonexistent/robot.yaml"], ["/nonexistent/robot.yaml", "cannot read"]),
    (["--input", "/nonexistent/in.jsonl"], ["/nonexistent/in.jsonl", "cannot read"]),
    (["--prior", "direction"], ["--direction"]),
    (["--direction", "1,0,0"], ["--direction", "--prior direction"]),
    (["--prior", "direction", "--direction", "0,0,0"], ["--direction", "nonzero"]),
    (["--tool-offset", "0,0"], ["--tool-offset", "expected 3 values, got 2"]),
    (["--tool-offset", "0,0,nan"], ["--tool-offset", "finite"]),
    (["--rcond", "0"], ["--rcond"]),
    (["--batch-size", "0"], ["--batch-size"]),
])
def test_unusable_arguments_exit_2_with_one_line(args, fragments):
    proc = contwrench("estimate", *args, stdin="{}\n")
    assert proc.returncode == 2
    err = proc.stderr.decode().strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("contwrench estimate: error: ")
    for fragment in fragments:
        assert fragment in err
    assert proc.stdout == b""


def test_bad_robot_file_error_names_file_and_key(tmp_path):
    robot_file = tmp_path / "bad.yaml"
    spec = robot_to_dict(load_preset())
    spec["segments"][1]["length"] = -0.04
    robot_file.write_text(yaml.safe_dump(spec))
    for command in (["estimate"], ["index", "--psi", ",".join(map(str, PSI))]):
        proc = contwrench(*command, "--robot", robot_file, stdin="")
        assert proc.returncode == 2
        err = proc.stderr.decode().strip()
        assert str(robot_file) in err and "segments[1].length" in err and len(err.splitlines()) == 1


# --------------------------------------------------------------------------- index


def test_index_prints_chi_equal_to_performance_index():
    proc = contwrench("index", "--psi", ",".join(map(str, PSI)))
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.decode()) == pytest.approx(float(performance_index(load_preset(), PSI)), rel=1e-15)
    tool = contwrench("index", "--psi", ",".join(map(str, PSI)), "--tool-offset", "0,0,0.025", "--json")
    record = json.loads(tool.stdout.decode())
    assert record["chi"] == pytest.approx(float(performance_index(load_preset(), PSI, (0, 0, 0.025))),
                                          rel=1e-15)
    assert record["rank"] == 6 and record["cond"] > 1.0 and set(record) == {"chi", "rank", "cond"}


def test_index_with_another_robot_and_straight_pose(tmp_path):
    proc = contwrench("index", "--robot", preset_path("one_segment"), "--psi", f"{math.pi / 2},0", "--json")
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout.decode())
    assert record["rank"] == 1
    assert record["chi"] == pytest.approx(float(performance_index(load_preset("one_segment"),
                                                                  [math.pi / 2, 0.0])), rel=1e-15)


@pytest.mark.parametrize("psi, fragments", [
    ("1.0,0.3", ["--psi", "expected 6 values, got 2", "theta_1"]),
    ("1.0,0.3,a,b,c,d", ["--psi", "numbers"]),
    ("1.0,0.3,1.2,-1.0,1.1,inf", ["--psi", "finite"]),
    ("-3.0,0.3,1.2,-1.0,1.1,2.0", ["--psi", "out of model range"]),
])
def test_index_bad_psi_is_one_line_exit_2(psi, fragments):
    proc = contwrench("index", f"--psi={psi}")
    _assert_one_line_error(proc, "index", fragments)


@pytest.mark.parametrize("args, fragments", [
    (["--rcond", "2"], ["--rcond"]),
    (["--tool-offset", "0,0"], ["--tool-offset", "expected 3 values"]),
    (["--robot", "/nonexistent/r.yaml"], ["/nonexistent/r.yaml"]),
])
def test_index_bad_options_are_one_line_exit_2(args, fragments):
    _assert_one_line_error(contwrench("index", "--psi", ",".join(map(str, PSI)), *args), "index", fragments)


def _assert_one_line_error(proc, command, fragments):
    assert proc.returncode == 2
    err = proc.stderr.decode().strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"contwrench {command}: error: ")
    for fragment in fragments:
        assert fragment in err


# --------------------------------------------------------------------------- --help


def test_help_lists_estimate_and_index():
    proc = contwrench("--help")
    assert proc.returncode == 0
    text = proc.stdout.decode()
    assert "estimate" in text and "index" in text


def _registered_subcommands() -> list[str]:
    from contwrench_ros.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return list(action.choices)


@pytest.mark.parametrize("name", _registered_subcommands())
def test_every_subcommand_has_help(name):
    proc = contwrench(name, "--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.decode().startswith(f"usage: contwrench {name}")
    assert name in contwrench("--help").stdout.decode()


# --------------------------------------------------------------------------- issue 12 / 18: models, prior observability

STRAIGHTISH = [1.5707, 0.0, 1.5707963, 0.0, math.pi / 2, 0.0]


@pytest.mark.parametrize("prior", [["--prior", "direction", "--direction", "0,0,1"], ["--prior", "force"]])
def test_unobservable_prior_is_rejected_with_a_reason(prior):
    tau = [0.1] + [0.0] * 8  # 0.1 N on one load cell
    line = json.dumps({"psi": STRAIGHTISH, "tau": tau}) + "\n"
    out = contwrench("estimate", *prior, stdin=line)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.decode().splitlines()[0])
    assert result["ok"] is False
    assert f"prior '{prior[1]}'" in result["error"] and "not observable" in result["error"]
    assert "1.5707" in result["error"]  # the pose is named
    # min_norm still answers there, bounded
    plain = json.loads(contwrench("estimate", stdin=line).stdout.decode().splitlines()[0])
    assert plain["ok"] is True and max(abs(v) for v in plain["force"]) < 1.0


def test_observable_prior_reports_the_condition_of_its_own_system():
    robot = load_preset()
    psi = [1.2, 0.2, 1.1, 1.0, 1.2, 2.0]
    tau = joint_forces_for_wrench(robot, np.array(psi), np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])).tolist()
    line = json.dumps({"psi": psi, "tau": tau}) + "\n"
    out = json.loads(contwrench("estimate", "--prior", "direction", "--direction", "0,0,1",
                                stdin=line).stdout.decode().splitlines()[0])
    plain = json.loads(contwrench("estimate", stdin=line).stdout.decode().splitlines()[0])
    assert out["ok"] is True and out["force"][2] == pytest.approx(0.3, rel=1e-9)
    assert out["cond"] < 1e3 and out["cond"] != plain["cond"] and out["chi"] != plain["chi"]


@pytest.mark.parametrize("command", [["estimate"], ["index", "--psi", "1,0,1,0,1,0"], ["experiment1"],
                                     ["synth", "--scenario", "zero", "--out", "never.mcap"],
                                     ["process", "nosuch_bag", "--out", "never"]])
def test_unknown_model_is_a_clear_error_on_every_command(command, tmp_path):
    out = contwrench(*command, "--model", "nosuch", cwd=tmp_path)
    assert out.returncode == 2
    err = out.stderr.decode()
    assert "--model" in err and "nosuch" in err and "constant_curvature" in err
    assert not (tmp_path / "never.mcap").exists()


def test_model_option_and_robot_key_choose_the_model(tmp_path):
    spec = robot_to_dict(load_preset())
    spec["model"] = "constant_curvature"
    good = tmp_path / "cc.yaml"
    good.write_text(yaml.safe_dump(spec))
    line = json.dumps({"psi": [1.0, 0.3, 1.2, -0.4, 0.9, 2.0], "tau": [0.1] * 9}) + "\n"
    a = contwrench("estimate", "--robot", good, stdin=line)
    b = contwrench("estimate", "--model", "constant_curvature", stdin=line)
    assert a.returncode == b.returncode == 0 and a.stdout == b.stdout
    spec["model"] = "nosuch"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(spec))
    out = contwrench("estimate", "--robot", bad, stdin=line)
    assert out.returncode == 2 and "nosuch" in out.stderr.decode() and "bad.yaml" in out.stderr.decode()
    # --model overrides the description's key
    assert contwrench("estimate", "--robot", bad, "--model", "constant_curvature", stdin=line).stdout == a.stdout
