"""The parameter schema of the ``wrench_estimator`` node (see :mod:`contwrench_ros.online.parameters`).

Also the parameters of its helper publishers (robot markers, covariance,
rod worker): the node declares all of them from this one table.
"""
from __future__ import annotations

from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI
from contwrench_ros.estimation.priors import PRIORS
from contwrench_ros.models import MODELS
from contwrench_ros.online.parameters import Parameter, Schema
from contwrench_ros.online.robot_markers import marker_parameters
from contwrench_ros.online.rod_continuation import JUMP_FORCE, TRUST_FORCE
from contwrench_ros.online.rod_worker import ONLINE_STEPS
from contwrench_ros.estimation.sliding import DEFAULT_PATH_THRESHOLD, DEFAULT_SLIDING_THRESHOLD

CONFIGURATION_SOURCES = ("topic", "joint_positions")
OUTPUT_AGE_REFERENCES = ("stamp", "reception")
MAX_ROD_RATE = 1000.0  # Hz

SCHEMA = Schema(
    node="wrench_estimator",
    module="contwrench_ros.online.estimator_parameters",
    doc="wrench_estimator.md",
    header=(
        "Parameters of the wrench_estimator node (contwrench_ros); SI units.",
        "ros2 run contwrench_ros wrench_estimator --ros-args --params-file config/wrench_estimator.yaml",
        "The key /** applies the file to the node under any name and namespace",
        "(-r __node:=..., -r __ns:=..., launch's namespace); a parameter the node",
        "does not know, or a value of the wrong type, stops it with exit code 2.",
    ),
    parameters=(
        Parameter("robot_file", "string", "",
                  "robot description YAML; '' = the installed Table II preset (xu_simaan_2010.yaml)"),
        Parameter("model", "string", "",
                  "mechanics model that estimates: '' = the robot description's model: (constant_curvature "
                  f"unless it says otherwise); one of {', '.join(sorted(MODELS))}. cosserat (the rod) answers "
                  "100-170 estimates/s, so at 1 kHz most samples are skipped as too old and counted; an "
                  "unknown name stops the node (exit 2) listing the models"),
        Parameter("frame_id", "string", "b1",
                  "frame_id of wrench, wrench_filtered and tare_offset: {b1}, the base disk frame of segment 1"),
        Parameter("joint_names", "string_array", [],
                  "backbone names in joint_forces, canonical order seg1_b1 .. (3n); [] = the robot's names"),
        Parameter("configuration_names", "string_array", [],
                  "names in configuration, canonical order theta_1, delta_1, .. (2n); [] = the robot's names"),
        Parameter("configuration_source", "string", "topic",
                  "'topic': psi from configuration; 'joint_positions': from the q in joint_forces.position "
                  "(the measured q, less the robot's actuation_compliance times the joint force: constant "
                  "curvature by psi(q), the rod by fitting its q)"),
        Parameter("prior", "string", "min_norm",
                  "null-space prior where J_nx^T is rank deficient: " + ", ".join(PRIORS)),
        Parameter("tool_offset", "double_array", [0.0, 0.0, 0.0],
                  "wrench reference point in the distal end-disk frame [m]; zeros = end disk"),
        Parameter("force_direction", "double_array", [0.0, 0.0, 1.0],
                  "unit force direction in {b1} for prior 'direction'"),
        Parameter("filter_cutoff", "double", 20.0,
                  "cutoff of the first-order low-pass of wrench_filtered [Hz]; 0 = no filtering",
                  (0.0, 10000.0), live=True),
        Parameter("max_time_difference", "double", 0.01,
                  "largest |stamp difference| between a joint-force sample and the configuration paired "
                  "with it [s]", (0.0, 10.0)),
        Parameter("configuration_timeout", "double", 0.1,
                  "a configuration received longer ago than this is stale and yields no wrench [s]",
                  (0.001, 60.0)),
        Parameter("joint_forces_timeout", "double", 0.5,
                  "no joint forces for this long makes the diagnostics STALE [s]", (0.001, 60.0)),
        Parameter("time_jump_threshold", "double", 1.0,
                  "a stamp older than the previous one of its topic by more than this is a time jump "
                  "(looped bag): buffer and filter reset [s]", (0.001, 1.0e6)),
        Parameter("chi_warning_threshold", "double", 5.0,
                  "performance index chi (23) above which diagnostics WARN", (0.0, 1.0e9), live=True),
        Parameter("max_wrench_force", "double", 50.0,
                  "an estimate with a force norm above this is not published (counted as 'implausible') [N]",
                  (0.0, 1.0e6), live=True),
        Parameter("max_wrench_torque", "double", 5.0,
                  "an estimate with a torque norm above this is not published (counted as 'implausible') "
                  "[N m]", (0.0, 1.0e6), live=True),
        Parameter("rcond", "double", 1e-6,
                  "relative cut-off of the singular values of J_nx^T (truncated SVD)", (1e-15, 1.0)),
        Parameter("max_chi", "double", DEFAULT_MAX_CHI,
                  "an estimate whose chi (eq. 23) exceeds this is rejected (counted by its reason): a "
                  "load-cell error of 1 N could move it by up to max_chi N [N per N]", (1e-6, 1e16)),
        Parameter("sliding_threshold", "double", DEFAULT_SLIDING_THRESHOLD,
                  "with friction (friction_coefficient > 0 in the robot description): the encoder's dead "
                  "band; the held value of q moves once q leaves it by more than this (encoder noise does "
                  "not move it); a backbone's path is that held q less its line's stretch c tau, its sliding "
                  "direction the sign of the path's last change beyond sliding_path_threshold, held while "
                  "it is still (unknown, no friction assumed, until its first such move; counted "
                  "'sliding_unknown') [m]", (0.0, 0.01)),
        Parameter("sliding_path_threshold", "double", DEFAULT_PATH_THRESHOLD,
                  "with friction: a change of a backbone's path (held q less c tau) larger than this turns "
                  "its sliding direction; the stretch c tau is measured by the load cells, much finer than "
                  "an encoder, so a path that moves under load with the encoder still counts [m]",
                  (0.0, 0.01)),
        Parameter("tare_samples", "integer", 100, "number of estimates ~/tare averages", (1, 100000),
                  live=True),
        Parameter("diagnostics_period", "double", 1.0, "period of the diagnostics message [s]", (0.05, 60.0)),
        Parameter("max_output_age", "double", 0.02,
                  "a joint-force sample received longer ago than this is not answered: skipped and counted "
                  "in diagnostics ('skipped/backlog' when taken, 'skipped/expired' when estimated too "
                  "late); 0 = no bound, every sample is answered however late [s]", (0.0, 60.0)),
        Parameter("output_age_reference", "string", "stamp",
                  "what max_output_age measures from: 'stamp' = the older of the joint-force sample's "
                  "header stamp (when it is on this node's clock: 0 to 1 s old) and its reception; "
                  "'reception' = its reception by this process only"),
        Parameter("joint_force_std", "double", 0.0,
                  "load-cell noise, 1-sigma [N]: one value or 3n (one per entry); > 0 publishes "
                  "wrench_stddev and wrench_covariance after each wrench (docs/covariance.md); "
                  "0 = not published", dynamic=True),
        Parameter("configuration_std", "double", 0.0,
                  "configuration noise, 1-sigma [rad]: one value or 2n (one per entry); > 0 publishes "
                  "wrench_stddev and wrench_covariance (about 15x the estimate's cost per sample); "
                  "0 = not published", dynamic=True),
        *marker_parameters(True, "robot_markers"),
        Parameter("marker_max_input_rate", "double", 1500.0,
                  "robot_markers pause while joint forces arrive faster than this (measured over 0.25 s "
                  "windows, joint_forces_input_rate_hz; counted 'markers_paused') [Hz]; 0 = never pause",
                  (0.0, 1.0e6)),
        Parameter("rod_rate", "double", 0.0,
                  "rate of the rod-model wrench (wrench_rod, wrench_rod_correction, wrench_corrected) [Hz]; "
                  "0 = off; the rod runs in a worker process beside the constant-curvature stream; refused "
                  "(exit 2) with model cosserat", (0.0, MAX_ROD_RATE)),
        Parameter("rod_timeout", "double", 0.25,
                  "wrench_corrected uses a rod correction at most this much older than the sample it "
                  "corrects [s]", (0.0, 60.0)),
        Parameter("rod_steps", "integer", ONLINE_STEPS,
                  "RK4 steps per segment of the rod worker's shooting", (4, 1024)),
        Parameter("rod_trust_force", "double", TRUST_FORCE,
                  "wrench_corrected continues the rod's answer to first order where its second-order error "
                  "is estimated below this [N]", (0.0, 1.0e3)),
        Parameter("rod_jump_force", "double", JUMP_FORCE,
                  "a rod answer this far from the continued one is flagged and not used until the next "
                  "confirms it [N]", (0.0, 1.0e6)),
    ),
)
