# Parameters of the haptic_bridge node (SI units). Load with
#   ros2 run contwrench_ros haptic_bridge --ros-args --params-file config/haptic_bridge.yaml
# The limits suit a small desktop master (Force Dimension omega.x, dVRK MTM);
# check them against your device's data sheet before putting a hand on it.
# Every value is a double where a double is declared: write 5.0, not 5.
# The key /** applies the file to the node under any name and namespace;
# an unknown parameter or a value of the wrong type stops it with exit code 2.
/**:
  ros__parameters:
    force_scale: 1.0          # master force per robot force [-] (live)
    torque_scale: 1.0         # master torque per robot torque [-] (live)
    max_force: 3.0            # output force norm limit [N], direction kept
    max_torque: 0.1           # output torque norm limit [N m], direction kept
    rate_limit_force: 30.0    # largest change of the force vector [N/s]
    rate_limit_torque: 1.0    # largest change of the torque vector [N m/s]
    deadband_force: 0.05      # norm deadband on the robot-side force [N]
    deadband_torque: 0.001    # norm deadband on the robot-side torque [N m]
    filter_cutoff: 30.0       # first-order low-pass cutoff [Hz]; 0.0 = off
    input_timeout: 0.1        # older input -> output ramps to zero [s]
    output_rate: 1000.0       # haptic/feedback rate [Hz]
    use_performance_index: true  # gate on chi from performance_index
    chi_threshold: 2.0        # chi (eq. 23) above this -> output ramps to zero
    force_std_threshold: 0.0  # force 1-sigma from wrench_stddev above this -> ramps to zero [N]; 0 = off
    force_std_fade: 0.0       # band below the threshold over which the force fades out [N]
    rotation: [0.0, 0.0, 0.0, 1.0]  # quaternion [x, y, z, w] of master_R_base
    frame_id: master_base     # frame_id of haptic/feedback
    publish_array: false      # also publish haptic/feedback_array
    start_enabled: false      # clutch open at start; call ~/enable with true
    diagnostics_period: 1.0   # [s]
