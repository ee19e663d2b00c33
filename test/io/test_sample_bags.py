"""The shipped sample bags (bags/table3, bags/sweep): content, size, reproducibility."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.io.bags import read_bag
from contwrench_ros.commands.synth import SAMPLE_BAGS, make_sample_bags
from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, estimate_wrench
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.constant_curvature.kinematics import jacobian_q, jacobian_x
from contwrench_ros.models.constant_curvature.statics import energy_gradient
from contwrench_ros.sim.scenarios import PAPER_LOADS_N, table3_pose

BAGS = Path(__file__).resolve().parents[2] / "bags"
ROBOT = load_preset("xu_simaan_2010")
TYPES = {"/joint_forces": "sensor_msgs/msg/JointState",
         "/configuration": "sensor_msgs/msg/JointState",
         "/wrench_truth": "geometry_msgs/msg/WrenchStamped"}
COUNTS = {"table3": 1200, "sweep": 1000, "palpation": 3960}
PERIOD_NS = {"table3": 10_000_000, "sweep": 10_000_000, "palpation": 5_000_000}  # 100, 100, 200 Hz


@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_sample_bag_topics_types_counts_and_size(name):
    bag = BAGS / name
    size = sum(p.stat().st_size for p in bag.iterdir())
    assert size < 5 * 2**20
    data = read_bag(bag)
    assert data.topics == TYPES and data.storage == "mcap"
    assert data.rejected == []
    assert all(data.message_counts[t] == COUNTS[name] for t in TYPES)
    jf = data.joint_forces
    assert list(jf.names) == ROBOT.joint_names
    assert np.all(np.diff(jf.stamp_ns) == PERIOD_NS[name])
    assert np.array_equal(data.configuration.stamp_ns, jf.stamp_ns)
    assert np.array_equal(data.wrench_truth.stamp_ns, jf.stamp_ns)


def test_table3_bag_holds_the_papers_loads_on_the_three_poses():
    data = read_bag(BAGS / "table3")
    magnitudes = np.linalg.norm(data.wrench_truth.force, axis=1)
    assert np.allclose(magnitudes, np.tile(np.repeat(PAPER_LOADS_N, 100), 3))
    grams = magnitudes / 9.80665e-3
    assert sorted(set(np.round(grams, 6))) == [15.0, 25.0, 35.0, 45.0]
    psi = data.configuration.position
    for i in range(3):
        assert np.allclose(psi[400 * i:400 * (i + 1)], table3_pose(i))


@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_sample_bag_estimates_are_within_the_noise_bound(name):
    data = read_bag(BAGS / name)
    est = estimate_wrench(ROBOT, data.configuration.position, data.joint_forces.effort)
    truth = np.hstack([data.wrench_truth.force, data.wrench_truth.torque])
    err = np.linalg.norm(est.wrench - truth, axis=1)
    # noise 0.005 N (+ 0.0049 N steps for table3) on 9 channels: ||d tau|| well below 0.05 N
    # every sample is answered but those whose chi exceeds max_chi (amplified: rejected, naming chi)
    np.testing.assert_array_equal(est.valid, est.chi <= DEFAULT_MAX_CHI)
    assert est.valid.mean() > 0.95 and np.all(err[est.valid] <= est.chi[est.valid] * 0.05)
    err = err[est.valid]
    assert np.sqrt(np.mean(err ** 2)) > 1e-4  # the load-cell model was applied


ROUNDING_STEPS = 50  # an SVD of J_nq^T, products and sums: the operations a rounding error can pass through


def rounding_bounds(data) -> dict[str, np.ndarray]:
    """What rounding alone may change in each regenerated array (another CPU, another libm), per field.

    The joint forces solve ``J_nq^T tau = grad E - J_nx^T W`` (13): their rounding is eps times the terms
    that cancel, ``||grad E|| + ||J_nx^T W||``, through ``1 / sigma_min(J_nq^T)``, plus eps ||tau||; the
    configurations and the truth wrench come from trigonometry and products: eps times their size.
    """
    eps = ROUNDING_STEPS * np.finfo(float).eps
    psi, tau = data.configuration.position, data.joint_forces.effort
    W = np.hstack([data.wrench_truth.force, data.wrench_truth.torque])
    s = np.linalg.svd(jacobian_q(ROBOT, psi), compute_uv=False)
    s_min = np.where(s > 1e-12 * s[:, :1], s, np.inf).min(axis=1)
    terms = (np.linalg.norm(energy_gradient(ROBOT, psi), axis=1)
             + np.linalg.norm(np.einsum("nij,ni->nj", jacobian_x(ROBOT, psi), W), axis=1))
    return {"effort": eps * (terms / s_min + np.linalg.norm(tau, axis=1))[:, None],
            "position": eps * np.maximum(np.abs(psi).max(axis=1), np.pi)[:, None],
            "force": eps * np.linalg.norm(W, axis=1)[:, None], "torque": eps * np.linalg.norm(W, axis=1)[:, None]}


# The palpation scan's configurations come from the plan's inverse kinematics, an iterative solver that
# stops within its tolerances (1e-7 m, 1e-6 rad): another CPU may stop one step earlier or later, at
# another point within them (seen: 3.8e-7 rad apart). Everything else in the bag is computed from psi.
ITERATIVE_PSI = {"palpation": 1e-5}  # rad: within the IK's tolerances; another solution would be 1e-2 away
# Carried to the fields computed from psi: none moves by its whole range over a milliradian of psi (the tip
# moves about 0.1 mm per mrad, which changes the contact force by a few percent), a loose but safe rate.
FIELD_RANGE_PER_RAD = 1e3


def resolution(name: str) -> float:
    """The load-cell resolution [N] the sample bag ``name`` is made with (0: none)."""
    args = SAMPLE_BAGS[name]
    return float(args[args.index("--resolution") + 1]) if "--resolution" in args else 0.0


def assert_regenerated(shipped, fresh, name) -> None:
    """Same stamps and names; floating-point arrays within what rounding allows (not bit for bit), and for a
    bag whose psi an iterative solver made, within what its tolerance allows, carried to the other fields."""
    bounds = rounding_bounds(shipped)
    dpsi = np.zeros((len(shipped["/configuration"].position), 1))
    if name in ITERATIVE_PSI:
        dpsi = np.abs(shipped["/configuration"].position - fresh["/configuration"].position).max(axis=1,
                                                                                                  keepdims=True)
        assert dpsi.max() <= ITERATIVE_PSI[name], (name, "psi", dpsi.max())
    w = shipped["/wrench_truth"]
    wrench_scale = np.linalg.norm(np.hstack([w.force, w.torque]), axis=1).max()  # a moment is an arm times it
    for topic in TYPES:
        a, b = shipped[topic], fresh[topic]
        for field in ("stamp_ns", "position", "effort", "force", "torque"):
            x, y = getattr(a, field, None), getattr(b, field, None)
            assert (x is None) == (y is None)
            if x is None:
                continue
            assert x.shape == y.shape, (name, topic, field)
            if field == "stamp_ns":
                np.testing.assert_array_equal(x, y)  # integers
            elif x.size:
                bound = bounds[field] if len(x) == len(bounds[field]) else bounds[field].max()
                if topic == "/configuration":
                    bound = np.maximum(bound, dpsi)
                else:
                    scale = wrench_scale if field in ("force", "torque") else np.abs(x).max()
                    bound = bound + FIELD_RANGE_PER_RAD * scale * dpsi
                    if field == "effort":  # a load cell's reading near a resolution step may take the next one
                        bound = bound + resolution(name) * (dpsi > 0)
                assert (np.abs(x - y) <= bound).all(), (name, topic, field, np.abs(x - y).max())


def test_regenerating_gives_the_shipped_arrays_to_rounding(tmp_path):
    make_sample_bags(tmp_path)
    for name in SAMPLE_BAGS:
        assert_regenerated(read_bag(BAGS / name), read_bag(tmp_path / name), name)


def test_make_samples_script_regenerates_into_a_new_directory(tmp_path):
    out = tmp_path / "not" / "there"  # neither exists yet
    env = dict(os.environ, PYTHON=sys.executable)
    result = subprocess.run(["bash", str(BAGS / "make_samples.sh"), str(out)], env=env,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    for name in SAMPLE_BAGS:
        assert_regenerated(read_bag(BAGS / name), read_bag(out / name), name)


@pytest.mark.parametrize("name", sorted(SAMPLE_BAGS))
def test_sample_bags_are_written_as_rosbag2_on_jazzy_writes_them(name):
    import yaml

    from test_bags import ROSBAG2_QOS_KEYS, mcap_channels

    meta = yaml.safe_load((BAGS / name / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy" and meta["version"] == 9
    for entry in meta["topics_with_message_count"]:
        (qos,) = entry["topic_metadata"]["offered_qos_profiles"]
        assert set(qos) == ROSBAG2_QOS_KEYS
    channels = mcap_channels(BAGS / name / f"{name}.mcap")
    assert set(channels) == set(TYPES)
    assert all(m["topic_type_hash"].startswith("RIHS01_") for m in channels.values())
