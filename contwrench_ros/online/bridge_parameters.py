"""The parameter schema of the ``haptic_bridge`` node (see :mod:`contwrench_ros.online.parameters`)."""
from __future__ import annotations

from contwrench_ros.online.parameters import Parameter, Schema

SCHEMA = Schema(
    node="haptic_bridge",
    module="contwrench_ros.online.bridge_parameters",
    doc="haptic_bridge.md",
    header=(
        "Parameters of the haptic_bridge node (SI units). Load with",
        "  ros2 run contwrench_ros haptic_bridge --ros-args --params-file config/haptic_bridge.yaml",
        "The limits suit a small desktop master (Force Dimension omega.x, dVRK MTM);",
        "check them against your device's data sheet before putting a hand on it.",
        "Every value is a double where a double is declared: write 5.0, not 5.",
        "The key /** applies the file to the node under any name and namespace;",
        "an unknown parameter or a value of the wrong type stops it with exit code 2.",
    ),
    parameters=(
        Parameter("force_scale", "double", 1.0,
                  "master force per robot force (dimensionless); the rate limit smooths a change",
                  (0.0, 100.0), live=True),
        Parameter("torque_scale", "double", 1.0, "master torque per robot torque (dimensionless)",
                  (0.0, 100.0), live=True),
        Parameter("max_force", "double", 3.0, "saturation of the output force norm [N], direction kept",
                  (0.0, 100.0)),
        Parameter("max_torque", "double", 0.1, "saturation of the output torque norm [N m], direction kept",
                  (0.0, 10.0)),
        Parameter("rate_limit_force", "double", 30.0,
                  "largest rate of change of the output force vector [N/s]", (0.0, 10000.0)),
        Parameter("rate_limit_torque", "double", 1.0,
                  "largest rate of change of the output torque vector [N m/s]", (0.0, 1000.0)),
        Parameter("deadband_force", "double", 0.05,
                  "norm deadband on the robot-side force [N] (subtracted, so no step at the edge)",
                  (0.0, 10.0)),
        Parameter("deadband_torque", "double", 0.001, "norm deadband on the robot-side torque [N m]",
                  (0.0, 1.0)),
        Parameter("filter_cutoff", "double", 30.0,
                  "first-order low-pass cutoff [Hz] (exact discretisation for the actual tick interval); "
                  "0 disables the filter", (0.0, 1000.0)),
        Parameter("input_timeout", "double", 0.1,
                  "input (and chi) older than this [s] sends the output to zero", (0.001, 10.0)),
        Parameter("output_rate", "double", 1000.0,
                  "rate of haptic/feedback [Hz], independent of the input rate", (1.0, 5000.0)),
        Parameter("use_performance_index", "bool", True,
                  "subscribe performance_index and gate on chi_threshold (no valid chi within "
                  "input_timeout also gives zero)"),
        Parameter("chi_threshold", "double", 2.0,
                  "performance index chi (eq. 23) above which the output goes to zero (the paper's "
                  "palpation scan has 0.21-0.76)", (0.0, 1000.0)),
        Parameter("force_std_threshold", "double", 0.0,
                  "force 1-sigma |[s_fx, s_fy, s_fz]| [N] from wrench_stddev above which the output ramps "
                  "to zero like a stale wrench (an uncertain force is not rendered); 0 = off, "
                  "wrench_stddev not read", (0.0, 100.0)),
        Parameter("force_std_fade", "double", 0.0,
                  "band [N] below force_std_threshold over which the force fades out linearly; 0 = a hard "
                  "gate", (0.0, 100.0)),
        Parameter("rotation", "double_array", [0.0, 0.0, 0.0, 1.0],
                  "quaternion [x, y, z, w] of master_R_base: a vector v in the robot base frame is R v in "
                  "the master frame; must have unit norm"),
        Parameter("frame_id", "string", "master_base", "frame_id of haptic/feedback (the master frame)"),
        Parameter("publish_array", "bool", False,
                  "also publish haptic/feedback_array (Float64MultiArray [fx, fy, fz, tx, ty, tz])"),
        Parameter("start_enabled", "bool", False, "clutch state at start-up; ~/enable changes it"),
        Parameter("diagnostics_period", "double", 1.0, "period of the diagnostics message [s]", (0.1, 60.0)),
    ),
)
