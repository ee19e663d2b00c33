"""``contwrench calibrate --model cosserat --fit-friction --fit-compliance`` on a rod lab trajectory (issue 28).

The bags are made by the rod (sim.lab_recordings rod_trajectory: friction, compliance and issue 27's effects);
the fit is not told the truth."""
import numpy as np

from contwrench_ros.cli import main as cli_main
from contwrench_ros.core.robot import load_robot
from contwrench_ros.sim.lab_recordings import main as lab_main


def test_friction_fit_writes_a_description_every_command_reads(tmp_path, capsys):
    lab = tmp_path / "lab"
    assert lab_main(["rod_trajectory", "--out", str(lab), "--poses", "5", "--loaded-poses", "4",
                     "--seed", "2"]) == 0
    truth = load_robot(lab / "truth.yaml")
    assert truth.friction_coefficient == 0.08 and truth.has_actuation_compliance
    out = tmp_path / "cal.yaml"
    code = cli_main(["calibrate", str(lab / "unloaded"), "--wrench", "zero", "--robot", str(lab / "nominal.yaml"),
                     "--model", "cosserat", "--fit-friction", "--fit-compliance", "--out", str(out),
                     "--validate", str(lab / "loaded")])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "friction_coefficient" in text and "compliance_11" in text and "holds" in text
    assert "validation fitted" in text and "held loaded samples" in text
    cal = load_robot(out)
    assert 0.0 < cal.friction_coefficient < 0.5 and np.all(cal.actuation_compliance > 0)
    # the file is an input of the other commands (here: estimate from q on one line)
    lines = tmp_path / "in.jsonl"
    lines.write_text('{"q": [0, 0, 0, 0, 0, 0, 0, 0, 0], "tau": [0, 0, 0, 0, 0, 0, 0, 0, 0]}\n')
    capsys.readouterr()
    code = cli_main(["estimate", "--robot", str(out), "--model", "cosserat", "--configuration-source",
                     "joint_positions", "--input", str(lines)])
    assert code in (0, 1) and "robot" not in capsys.readouterr().err.lower()
    assert cli_main(["calibrate", str(lab / "unloaded"), "--wrench", "zero", "--robot", str(lab / "nominal.yaml"),
                     "--model", "cosserat", "--sliding-threshold", "1e-5", "--out", str(tmp_path / "x.yaml")]) == 2
    assert "--sliding-threshold: only with" in capsys.readouterr().err
