"""The parameter schema of the ``load_cell_sim`` node (see :mod:`contwrench_ros.online.parameters`).

Every parameter is read-only (read at start-up); the four marker parameters
are those of the estimator's ``robot_markers``, here for ``robot_markers_truth``.
"""
from __future__ import annotations

from contwrench_ros.online.parameters import Parameter, Schema
from contwrench_ros.online.robot_markers import marker_parameters

MODES = ("synthetic", "bag")

SCHEMA = Schema(
    node="load_cell_sim",
    module="contwrench_ros.online.simulator_parameters",
    doc="simulation.md",
    header=(
        "Parameters of the load_cell_sim node (SI units). Load with",
        "  ros2 run contwrench_ros load_cell_sim --ros-args --params-file config/load_cell_sim.yaml",
        "Every parameter is read-only (read at start-up). Write doubles as doubles (1.0, not 1).",
        "The key /** applies the file to the node under any name and namespace;",
        "an unknown parameter or a value of the wrong type stops it with exit code 2.",
    ),
    parameters=(
        Parameter("mode", "string", "synthetic", "'synthetic' (simulate a scenario) or 'bag' (play bag_path)"),
        Parameter("bag_path", "string", "",
                  "rosbag2 directory (MCAP or sqlite3) played in bag mode; only read"),
        Parameter("rate", "double", 1000.0, "synthetic mode: sample rate [Hz] of the three topics",
                  (1.0, 20000.0)),
        Parameter("scenario", "string", "table3",
                  "synthetic mode: fixed, table3, sweep, zero or palpation"),
        Parameter("duration", "double", 0.0,
                  "synthetic mode: scenario length [s]; 0 = the scenario's default", (0.0, 3600.0)),
        Parameter("noise_std", "double", 0.0, "load-cell Gaussian noise [N]", (0.0, 100.0)),
        Parameter("resolution", "double", 0.0,
                  "load-cell quantization step [N] (paper: 0.0049 = 0.5 g); 0 = none", (0.0, 10.0)),
        Parameter("friction", "double", 0.0,
                  "friction-like load-cell offset [N], sign of each backbone's last motion", (0.0, 100.0)),
        Parameter("preload", "double", 0.0,
                  "common-mode backbone tension [N] (null space of J_nq^T)", (-1000.0, 1000.0)),
        Parameter("seed", "integer", 0,
                  "seed of the load-cell noise (the same numbers as `contwrench synth --seed`)",
                  (0, 2**31 - 1)),
        Parameter("tool_offset", "double_array", [0.0, 0.0, 0.0],
                  "point of the end-disk frame [m] the truth wrench is taken about (3 values; zeros = the "
                  "end disk)"),
        Parameter("robot_file", "string", "",
                  "robot description YAML; '' = the installed Table II preset; only read"),
        Parameter("model", "string", "",
                  "mechanics model that makes the synthetic data: '' = the robot description's model: "
                  "(constant_curvature unless it says otherwise); cosserat = the rod, precomputed at start "
                  "(see solve_rate); an unknown name stops the node (exit 2)"),
        Parameter("solve_rate", "double", 50.0,
                  "synthetic mode with a model other than constant curvature: the rate [Hz] the model is "
                  "solved at, interpolated smoothly in between", (0.1, 10000.0)),
        Parameter("loop", "bool", True, "start again at the end of the scenario or bag"),
        Parameter("rate_factor", "double", 1.0, "bag mode: playback speed (2 = twice as fast)",
                  (0.01, 100.0)),
        Parameter("restamp", "bool", False,
                  "bag mode: replace header stamps by the node-clock time each message is due (always "
                  "done in synthetic mode)"),
        Parameter("frame_id", "string", "b1", "frame_id of wrench_truth (the robot base frame {b1})"),
        Parameter("wait_for_subscribers", "integer", 0,
                  "do not start before joint_forces and configuration each have this many subscribers "
                  "(0 = start at once); tests use it so no sample is missed", (0, 100)),
        Parameter("reliable", "bool", False,
                  "publish with RELIABLE QoS (keep last 1000) instead of sensor-data QoS (best effort); "
                  "reliable subscribers then lose nothing"),
        Parameter("max_publish_lag", "double", 0.005,
                  "a sample due longer ago than this when a tick comes (the publisher was descheduled or "
                  "the machine is overloaded) is dropped and counted (late_samples_dropped) instead of "
                  "sent in a catch-up burst [s]; 0 = never drop; not with reliable: true (nothing is lost "
                  "there)", (0.0, 1.0)),
        Parameter("tick_rate", "double", 1000.0,
                  "timer rate [Hz]; each tick publishes every sample that is due", (10.0, 5000.0)),
        # the realism block (issue 28; contwrench_ros.sim.realism): every effect off by default, seeded
        Parameter("realism.friction_coefficient", "double", 0.0,
                  "capstan friction mu of the spacer disks (model cosserat only; each backbone's sliding "
                  "direction follows its target path length); 0 = none", (0.0, 1.0)),
        Parameter("realism.actuation_compliance", "double", 0.0,
                  "stretch of each actuation line [m/N]: published q = path length change + this x tau", (0.0, 0.01)),
        Parameter("realism.modulus_factors", "double_array", [1.0],
                  "each segment's backbone moduli times this (one value for all, or one per segment)", (0.1, 10.0)),
        Parameter("realism.load_cell_bias_std", "double", 0.0,
                  "std of each load cell's constant bias [N] (drawn once from realism.seed)", (0.0, 100.0)),
        Parameter("realism.load_cell_gain_std", "double", 0.0,
                  "std of each load cell's relative gain error: tau_measured = tau / gain + bias", (0.0, 0.5)),
        Parameter("realism.load_cell_noise", "double", 0.0,
                  "Gaussian load-cell noise [N] per sample, after gain and bias (beside noise_std)", (0.0, 100.0)),
        Parameter("realism.tracker_noise", "double", 0.0,
                  "tracker rotation noise [rad per axis] of each end disk's frame; configuration read off "
                  "the noisy frames", (0.0, 1.0)),
        Parameter("realism.encoder_noise", "double", 0.0, "Gaussian noise [m] on each published q", (0.0, 0.1)),
        Parameter("realism.seed", "integer", 0, "seed of the realism block's draws (the same numbers as "
                  "`contwrench synth --realism-seed`)", (0, 2**31 - 1)),
        *marker_parameters(False, "robot_markers_truth",
                           ", the simulated shape and applied wrench in green (synthetic mode only)"),
    ),
)


def realism_from_parameters(p) -> "Realism":
    """The :class:`contwrench_ros.sim.realism.Realism` of a parameter mapping (``realism.*`` keys)."""
    from contwrench_ros.sim.realism import REALISM_FIELDS, Realism

    values = {name: p[f"realism.{name}"] for name in REALISM_FIELDS}
    values["modulus_factors"] = tuple(values["modulus_factors"])
    return Realism(**values)
