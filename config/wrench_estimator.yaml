# Parameters of the wrench_estimator node (contwrench_ros); SI units.
# ros2 run contwrench_ros wrench_estimator --ros-args --params-file config/wrench_estimator.yaml
# The key /** applies the file to the node under any name and namespace
# (-r __node:=..., -r __ns:=..., launch's namespace); a parameter the node
# does not know, or a value of the wrong type, stops it with exit code 2.
/**:
  ros__parameters:
    robot_file: ''                  # '' = installed Table II preset (xu_simaan_2010.yaml)
    model: ''                       # '' = the description's model: (constant_curvature); or cosserat
    frame_id: b1                    # {b1}: base disk frame of segment 1
    joint_names: []                 # [] = the robot's names (Table II: seg1_b1 .. seg3_b3)
    configuration_names: []         # [] = the robot's names (theta_1, delta_1, ..)
    configuration_source: topic     # topic | joint_positions (psi from q in joint_forces)
    prior: min_norm                 # min_norm | force | direction
    tool_offset: [0.0, 0.0, 0.0]    # reference point in the end-disk frame [m]; zeros = end disk
    force_direction: [0.0, 0.0, 1.0]  # for prior 'direction', in {b1}
    filter_cutoff: 20.0             # wrench_filtered low-pass cutoff [Hz]; 0 = off
    max_time_difference: 0.01       # pairing window joint_forces <-> configuration [s]
    configuration_timeout: 0.1      # configuration older than this is stale [s]
    joint_forces_timeout: 0.5       # diagnostics STALE after this long without joint forces [s]
    time_jump_threshold: 1.0        # backwards stamp step treated as a time jump [s]
    chi_warning_threshold: 5.0      # diagnostics WARN above this chi (23)
    max_wrench_force: 50.0          # estimates above this force norm are not published [N]
    max_wrench_torque: 5.0          # ... torque norm [N m]
    rcond: 1.0e-6                   # truncated-SVD cut-off of J_nx^T
    max_chi: 500.0                  # reject an estimate whose chi (eq. 23) exceeds this [N per N]
    tare_samples: 100               # estimates averaged by ~/tare
    diagnostics_period: 1.0         # [s]
    max_output_age: 0.02            # older samples are skipped and counted [s]; 0 = answer every one
    output_age_reference: stamp     # stamp (on this clock) | reception
    joint_force_std: 0.0            # load-cell 1-sigma [N] (one or 3n values); 0 = no wrench_stddev/_covariance
    configuration_std: 0.0          # configuration 1-sigma [rad] (one or 2n values)
    publish_markers: true           # robot_markers (visualization_msgs/MarkerArray)
    marker_rate: 10.0               # [Hz], at most 30
    marker_max_input_rate: 1500.0   # markers pause above this joint-force rate [Hz]; 0 = never
