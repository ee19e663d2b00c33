# Parameters of the load_cell_sim node (SI units). Load with
#   ros2 run contwrench_ros load_cell_sim --ros-args --params-file config/load_cell_sim.yaml
# Every parameter is read-only (read at start-up). Write doubles as doubles (1.0, not 1).
# The key /** applies the file to the node under any name and namespace;
# an unknown parameter or a value of the wrong type stops it with exit code 2.
# Generated from contwrench_ros.online.simulator_parameters by `python -m contwrench_ros.nodes.schema --write`;
# edit the schema, not this file (a test compares them).
/**:
  ros__parameters:
    # 'synthetic' (simulate a scenario) or 'bag' (play bag_path) (read-only)
    mode: synthetic
    # rosbag2 directory (MCAP or sqlite3) played in bag mode; only read (read-only)
    bag_path: ''
    # synthetic mode: sample rate [Hz] of the three topics (range 1 .. 20000, read-only)
    rate: 1000.0
    # synthetic mode: fixed, table3, sweep, zero or palpation (read-only)
    scenario: table3
    # synthetic mode: scenario length [s]; 0 = the scenario's default (range 0 .. 3600,
    #   read-only)
    duration: 0.0
    # load-cell Gaussian noise [N] (range 0 .. 100, read-only)
    noise_std: 0.0
    # load-cell quantization step [N] (paper: 0.0049 = 0.5 g); 0 = none (range 0 .. 10,
    #   read-only)
    resolution: 0.0
    # friction-like load-cell offset [N], sign of each backbone's last motion (range 0 .. 100,
    #   read-only)
    friction: 0.0
    # common-mode backbone tension [N] (null space of J_nq^T) (range -1000 .. 1000, read-only)
    preload: 0.0
    # seed of the load-cell noise (the same numbers as `contwrench synth --seed`) (range 0 ..
    #   2.14748e+09, read-only)
    seed: 0
    # point of the end-disk frame [m] the truth wrench is taken about (3 values; zeros = the end
    #   disk) (read-only)
    tool_offset: [0.0, 0.0, 0.0]
    # robot description YAML; '' = the installed Table II preset; only read (read-only)
    robot_file: ''
    # mechanics model that makes the synthetic data: '' = the robot description's model:
    #   (constant_curvature unless it says otherwise); cosserat = the rod, precomputed at start
    #   (see solve_rate); an unknown name stops the node (exit 2) (read-only)
    model: ''
    # synthetic mode with a model other than constant curvature: the rate [Hz] the model is
    #   solved at, interpolated smoothly in between (range 0.1 .. 10000, read-only)
    solve_rate: 50.0
    # start again at the end of the scenario or bag (read-only)
    loop: true
    # bag mode: playback speed (2 = twice as fast) (range 0.01 .. 100, read-only)
    rate_factor: 1.0
    # bag mode: replace header stamps by the node-clock time each message is due (always done in
    #   synthetic mode) (read-only)
    restamp: false
    # frame_id of wrench_truth (the robot base frame {b1}) (read-only)
    frame_id: b1
    # do not start before joint_forces and configuration each have this many subscribers (0 =
    #   start at once); tests use it so no sample is missed (range 0 .. 100, read-only)
    wait_for_subscribers: 0
    # publish with RELIABLE QoS (keep last 1000) instead of sensor-data QoS (best effort);
    #   reliable subscribers then lose nothing (read-only)
    reliable: false
    # a sample due longer ago than this when a tick comes (the publisher was descheduled or the
    #   machine is overloaded) is dropped and counted (late_samples_dropped) instead of sent in
    #   a catch-up burst [s]; 0 = never drop; not with reliable: true (nothing is lost there)
    #   (range 0 .. 1, read-only)
    max_publish_lag: 0.005
    # timer rate [Hz]; each tick publishes every sample that is due (range 10 .. 5000,
    #   read-only)
    tick_rate: 1000.0
    # capstan friction mu of the spacer disks (model cosserat only; each backbone's sliding
    #   direction follows its target path length); 0 = none (range 0 .. 1, read-only)
    realism.friction_coefficient: 0.0
    # stretch of each actuation line [m/N]: published q = path length change + this x tau (range
    #   0 .. 0.01, read-only)
    realism.actuation_compliance: 0.0
    # each segment's backbone moduli times this (one value for all, or one per segment) (range
    #   0.1 .. 10, read-only)
    realism.modulus_factors: [1.0]
    # std of each load cell's constant bias [N] (drawn once from realism.seed) (range 0 .. 100,
    #   read-only)
    realism.load_cell_bias_std: 0.0
    # std of each load cell's relative gain error: tau_measured = tau / gain + bias (range 0 ..
    #   0.5, read-only)
    realism.load_cell_gain_std: 0.0
    # Gaussian load-cell noise [N] per sample, after gain and bias (beside noise_std) (range 0
    #   .. 100, read-only)
    realism.load_cell_noise: 0.0
    # tracker rotation noise [rad per axis] of each end disk's frame; configuration read off the
    #   noisy frames (range 0 .. 1, read-only)
    realism.tracker_noise: 0.0
    # Gaussian noise [m] on each published q (range 0 .. 0.1, read-only)
    realism.encoder_noise: 0.0
    # seed of the realism block's draws (the same numbers as `contwrench synth --realism-seed`)
    #   (range 0 .. 2.14748e+09, read-only)
    realism.seed: 0
    # publish robot_markers_truth, the simulated shape and applied wrench in green (synthetic
    #   mode only) (visualization_msgs/MarkerArray; docs/visualization.md) (read-only)
    publish_markers: false
    # length of the force arrow per newton [m/N] (range 0 .. 1000, read-only)
    marker_force_scale: 0.01
    # length of the torque arrow per N m [m/(N m)] (range 0 .. 1000, read-only)
    marker_torque_scale: 0.1
    # largest rate of robot_markers_truth [Hz] (range 0 .. 30, read-only)
    marker_rate: 10.0
