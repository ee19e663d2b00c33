# Parameters of the haptic_bridge node (SI units). Load with
#   ros2 run contwrench_ros haptic_bridge --ros-args --params-file config/haptic_bridge.yaml
# The limits suit a small desktop master (Force Dimension omega.x, dVRK MTM);
# check them against your device's data sheet before putting a hand on it.
# Every value is a double where a double is declared: write 5.0, not 5.
# The key /** applies the file to the node under any name and namespace;
# an unknown parameter or a value of the wrong type stops it with exit code 2.
# Generated from contwrench_ros.online.bridge_parameters by `python -m contwrench_ros.nodes.schema --write`;
# edit the schema, not this file (a test compares them).
/**:
  ros__parameters:
    # master force per robot force (dimensionless); the rate limit smooths a change (range 0 ..
    #   100, live)
    force_scale: 1.0
    # master torque per robot torque (dimensionless) (range 0 .. 100, live)
    torque_scale: 1.0
    # saturation of the output force norm [N], direction kept (range 0 .. 100, read-only)
    max_force: 3.0
    # saturation of the output torque norm [N m], direction kept (range 0 .. 10, read-only)
    max_torque: 0.1
    # largest rate of change of the output force vector [N/s] (range 0 .. 10000, read-only)
    rate_limit_force: 30.0
    # largest rate of change of the output torque vector [N m/s] (range 0 .. 1000, read-only)
    rate_limit_torque: 1.0
    # norm deadband on the robot-side force [N] (subtracted, so no step at the edge) (range 0 ..
    #   10, read-only)
    deadband_force: 0.05
    # norm deadband on the robot-side torque [N m] (range 0 .. 1, read-only)
    deadband_torque: 0.001
    # first-order low-pass cutoff [Hz] (exact discretisation for the actual tick interval); 0
    #   disables the filter (range 0 .. 1000, read-only)
    filter_cutoff: 30.0
    # input (and chi) older than this [s] sends the output to zero (range 0.001 .. 10,
    #   read-only)
    input_timeout: 0.1
    # rate of haptic/feedback [Hz], independent of the input rate (range 1 .. 5000, read-only)
    output_rate: 1000.0
    # subscribe performance_index and gate on chi_threshold (no valid chi within input_timeout
    #   also gives zero) (read-only)
    use_performance_index: true
    # performance index chi (eq. 23) above which the output goes to zero (the paper's palpation
    #   scan has 0.21-0.76) (range 0 .. 1000, read-only)
    chi_threshold: 2.0
    # force 1-sigma |[s_fx, s_fy, s_fz]| [N] from wrench_stddev above which the output ramps to
    #   zero like a stale wrench (an uncertain force is not rendered); 0 = off, wrench_stddev
    #   not read (range 0 .. 100, read-only)
    force_std_threshold: 0.0
    # band [N] below force_std_threshold over which the force fades out linearly; 0 = a hard
    #   gate (range 0 .. 100, read-only)
    force_std_fade: 0.0
    # quaternion [x, y, z, w] of master_R_base: a vector v in the robot base frame is R v in the
    #   master frame; must have unit norm (read-only)
    rotation: [0.0, 0.0, 0.0, 1.0]
    # frame_id of haptic/feedback (the master frame) (read-only)
    frame_id: master_base
    # also publish haptic/feedback_array (Float64MultiArray [fx, fy, fz, tx, ty, tz])
    #   (read-only)
    publish_array: false
    # clutch state at start-up; ~/enable changes it (read-only)
    start_enabled: false
    # period of the diagnostics message [s] (range 0.1 .. 60, read-only)
    diagnostics_period: 1.0
