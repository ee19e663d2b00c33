# Parameters of the wrench_estimator node (contwrench_ros); SI units.
# ros2 run contwrench_ros wrench_estimator --ros-args --params-file config/wrench_estimator.yaml
# The key /** applies the file to the node under any name and namespace
# (-r __node:=..., -r __ns:=..., launch's namespace); a parameter the node
# does not know, or a value of the wrong type, stops it with exit code 2.
# Generated from contwrench_ros.online.estimator_parameters by `python -m contwrench_ros.nodes.schema --write`;
# edit the schema, not this file (a test compares them).
/**:
  ros__parameters:
    # robot description YAML; '' = the installed Table II preset (xu_simaan_2010.yaml)
    #   (read-only)
    robot_file: ''
    # mechanics model that estimates: '' = the robot description's model: (constant_curvature
    #   unless it says otherwise); one of constant_curvature, cosserat. cosserat (the rod)
    #   answers 100-170 estimates/s, so at 1 kHz most samples are skipped as too old and
    #   counted; an unknown name stops the node (exit 2) listing the models (read-only)
    model: ''
    # frame_id of wrench, wrench_filtered and tare_offset: {b1}, the base disk frame of segment
    #   1 (read-only)
    frame_id: b1
    # backbone names in joint_forces, canonical order seg1_b1 .. (3n); [] = the robot's names
    #   (read-only)
    joint_names: []
    # names in configuration, canonical order theta_1, delta_1, .. (2n); [] = the robot's names
    #   (read-only)
    configuration_names: []
    # 'topic': psi from configuration; 'joint_positions': from the q in joint_forces.position
    #   (the measured q, less the robot's actuation_compliance times the joint force: constant
    #   curvature by psi(q), the rod by fitting its q) (read-only)
    configuration_source: topic
    # null-space prior where J_nx^T is rank deficient: min_norm, force, direction (read-only)
    prior: min_norm
    # wrench reference point in the distal end-disk frame [m]; zeros = end disk (read-only)
    tool_offset: [0.0, 0.0, 0.0]
    # unit force direction in {b1} for prior 'direction' (read-only)
    force_direction: [0.0, 0.0, 1.0]
    # cutoff of the first-order low-pass of wrench_filtered [Hz]; 0 = no filtering (range 0 ..
    #   10000, live)
    filter_cutoff: 20.0
    # largest |stamp difference| between a joint-force sample and the configuration paired with
    #   it [s] (range 0 .. 10, read-only)
    max_time_difference: 0.01
    # a configuration received longer ago than this is stale and yields no wrench [s] (range
    #   0.001 .. 60, read-only)
    configuration_timeout: 0.1
    # no joint forces for this long makes the diagnostics STALE [s] (range 0.001 .. 60,
    #   read-only)
    joint_forces_timeout: 0.5
    # a stamp older than the previous one of its topic by more than this is a time jump (looped
    #   bag): buffer and filter reset [s] (range 0.001 .. 1e+06, read-only)
    time_jump_threshold: 1.0
    # performance index chi (23) above which diagnostics WARN (range 0 .. 1e+09, live)
    chi_warning_threshold: 5.0
    # an estimate with a force norm above this is not published (counted as 'implausible') [N]
    #   (range 0 .. 1e+06, live)
    max_wrench_force: 50.0
    # an estimate with a torque norm above this is not published (counted as 'implausible') [N
    #   m] (range 0 .. 1e+06, live)
    max_wrench_torque: 5.0
    # relative cut-off of the singular values of J_nx^T (truncated SVD) (range 1e-15 .. 1,
    #   read-only)
    rcond: 1.0e-06
    # an estimate whose chi (eq. 23) exceeds this is rejected (counted by its reason): a
    #   load-cell error of 1 N could move it by up to max_chi N [N per N] (range 1e-06 .. 1e+16,
    #   read-only)
    max_chi: 500.0
    # with friction (friction_coefficient > 0 in the robot description): the encoder's dead
    #   band; the held value of q moves once q leaves it by more than this (encoder noise does
    #   not move it); a backbone's path is that held q less its line's stretch c tau, its
    #   sliding direction the sign of the path's last change beyond sliding_path_threshold, held
    #   while it is still (unknown, no friction assumed, until its first such move; counted
    #   'sliding_unknown') [m] (range 0 .. 0.01, read-only)
    sliding_threshold: 2.0e-05
    # with friction: a change of a backbone's path (held q less c tau) larger than this turns
    #   its sliding direction; the stretch c tau is measured by the load cells, much finer than
    #   an encoder, so a path that moves under load with the encoder still counts [m] (range 0
    #   .. 0.01, read-only)
    sliding_path_threshold: 1.0e-05
    # number of estimates ~/tare averages (range 1 .. 100000, live)
    tare_samples: 100
    # period of the diagnostics message [s] (range 0.05 .. 60, read-only)
    diagnostics_period: 1.0
    # a joint-force sample received longer ago than this is not answered: skipped and counted in
    #   diagnostics ('skipped/backlog' when taken, 'skipped/expired' when estimated too late); 0
    #   = no bound, every sample is answered however late [s] (range 0 .. 60, read-only)
    max_output_age: 0.02
    # what max_output_age measures from: 'stamp' = the older of the joint-force sample's header
    #   stamp (when it is on this node's clock: 0 to 1 s old) and its reception; 'reception' =
    #   its reception by this process only (read-only)
    output_age_reference: stamp
    # load-cell noise, 1-sigma [N]: one value or 3n (one per entry); > 0 publishes wrench_stddev
    #   and wrench_covariance after each wrench (docs/covariance.md); 0 = not published
    #   (read-only)
    joint_force_std: 0.0
    # configuration noise, 1-sigma [rad]: one value or 2n (one per entry); > 0 publishes
    #   wrench_stddev and wrench_covariance (about 15x the estimate's cost per sample); 0 = not
    #   published (read-only)
    configuration_std: 0.0
    # publish robot_markers (visualization_msgs/MarkerArray; docs/visualization.md) (read-only)
    publish_markers: true
    # length of the force arrow per newton [m/N] (range 0 .. 1000, read-only)
    marker_force_scale: 0.01
    # length of the torque arrow per N m [m/(N m)] (range 0 .. 1000, read-only)
    marker_torque_scale: 0.1
    # largest rate of robot_markers [Hz] (range 0 .. 30, read-only)
    marker_rate: 10.0
    # robot_markers pause while joint forces arrive faster than this (measured over 0.25 s
    #   windows, joint_forces_input_rate_hz; counted 'markers_paused') [Hz]; 0 = never pause
    #   (range 0 .. 1e+06, read-only)
    marker_max_input_rate: 1500.0
    # rate of the rod-model wrench (wrench_rod, wrench_rod_correction, wrench_corrected) [Hz]; 0
    #   = off; the rod runs in a worker process beside the constant-curvature stream; refused
    #   (exit 2) with model cosserat (range 0 .. 1000, read-only)
    rod_rate: 0.0
    # wrench_corrected uses a rod correction at most this much older than the sample it corrects
    #   [s] (range 0 .. 60, read-only)
    rod_timeout: 0.25
    # RK4 steps per segment of the rod worker's shooting (range 4 .. 1024, read-only)
    rod_steps: 16
    # wrench_corrected continues the rod's answer to first order where its second-order error is
    #   estimated below this [N] (range 0 .. 1000, read-only)
    rod_trust_force: 0.005
    # a rod answer this far from the continued one is flagged and not used until the next
    #   confirms it [N] (range 0 .. 1e+06, read-only)
    rod_jump_force: 0.5
