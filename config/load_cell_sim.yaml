# Parameters of the load_cell_sim node (SI units). Load with
#   ros2 run contwrench_ros load_cell_sim --ros-args --params-file config/load_cell_sim.yaml
# Every parameter is read-only (read at start-up). Write doubles as doubles (1.0, not 1).
# The key /** applies the file to the node under any name and namespace;
# an unknown parameter or a value of the wrong type stops it with exit code 2.
/**:
  ros__parameters:
    mode: synthetic        # 'synthetic' (simulate a scenario) or 'bag' (play bag_path)
    bag_path: ''           # bag mode: rosbag2 directory (MCAP or sqlite3), only read
    rate: 1000.0           # synthetic mode: sample rate of the three topics [Hz]
    scenario: table3       # fixed | table3 | sweep | zero | palpation
    duration: 0.0          # scenario length [s]; 0.0 = the scenario's default
    noise_std: 0.0         # load-cell Gaussian noise [N]
    resolution: 0.0        # load-cell quantization step [N]; the paper's +-0.5 g is 0.0049
    friction: 0.0          # friction-like offset [N], sign of each backbone's last motion
    preload: 0.0           # common-mode backbone tension [N]
    seed: 0                # seed of the noise (same numbers as `contwrench synth --seed`)
    tool_offset: [0.0, 0.0, 0.0]  # point (end-disk frame) the truth is taken about [m]
    robot_file: ''         # robot description YAML; '' = installed Table II preset
    model: ''              # '' = the description's model: (constant_curvature); cosserat = the rod
    solve_rate: 50.0       # non-CC model: solved at this rate [Hz], interpolated in between
    loop: true             # start again at the end
    rate_factor: 1.0       # bag mode: playback speed
    restamp: false         # bag mode: stamp messages with the node-clock time they are due
    frame_id: b1           # frame_id of wrench_truth
    wait_for_subscribers: 0  # start only when each topic has this many subscribers
    reliable: false        # true: RELIABLE QoS (keep last 1000); false: sensor-data QoS
    tick_rate: 1000.0      # timer rate [Hz]; each tick publishes all samples that are due
    max_publish_lag: 0.005 # a sample due longer ago is dropped and counted [s]; 0 = never drop
