# The mock loop: mock_camera_robot -> feature_tracker -> visual_servo_controller -> command_watchdog ->
# mock_camera_robot.
# Used by `make demo` (socovs-demo), launch/socovs_mock.launch.py and the integration tests; every
# node is started as `<console script> --ros-args --params-file config/mock_demo.yaml -p ...`.
#
# Speed: the paper's λ = 0.99 per 0.1 s tick needs 80-90 s of servoing for Case 1. Here the error is
# made to decay as exp(-t/τ) with τ = convergence_time_constant = 2 s at a 30 Hz control rate, i.e.
# λ = exp(-Δt/τ) = exp(-1/60) = 0.9835 per tick for SOCO and gain = 1 - λ = 0.0165 per tick for
# IBVS/PBVS, whatever rate_hz is. `socovs-demo --case case1_general` then converges after about 13.5 s
# of servoing, 20 s in all (measured on the 2-core Debian 12 VM). Set convergence_time_constant: 0.0 to
# use `lambda` and `gain` per tick as in the paper.
#
# The demo (and the launch file) add node-specific overrides for the case: `-p <node>:<name>:=<value>`
# (a plain `-p name:=value` would lose against the node sections below). The controller's goal is taught
# by showing: desired_features and desired_pose are what the tracker measures in the image taken at the
# case's desired pose (with the CameraInfo intrinsics, which may be miscalibrated, as in Cases 7 and 8).
/**:
  ros__parameters:
    scenario: case1_general
    # The arm's twist input (the mock's; command_watchdog forwards the controller's twists to it).
    twist_topic: servo_node/delta_twist_cmds
    rate_hz: 30.0                 # the controller's, and the watchdog's command rate
    # Velocity limits are always finite (the controller's bounds of (3.23); the watchdog zeros a twist
    # beyond them). The mock's scene is metre-scale (a 0.5 m target seen from 1.5 m),
    # so these are above what the shipped cases need at τ = 2 s (socovs-sim with Δt = 1/30 s: at most
    # 1.36 m/s and 1.53 rad/s, Case 4; 0.36 m/s and 0.63 rad/s for Case 1). On a desktop arm start from
    # config/crs_a255.yaml (0.03 m/s, 0.2 rad/s).
    linear_velocity_limit: 1.5
    angular_velocity_limit: 2.0

mock_camera_robot:
  ros__parameters:
    fps: 30.0
    # The arm (the A255 cases) executes joint commands through NOMINAL drives (core.drive): a 50 ms
    # first-order velocity loop saturating at the NOMINAL max_acceleration of the A255's joint_limits
    # file (not from a datasheet). The camera-only cases ignore both.
    time_constant_s: 0.05
    joint_limits_file: crs_a255_joint_limits
    command_timeout: 0.1
    command_latency: 0.0
    ignored_axis: ''
    noise_sigma: 0.0

feature_tracker:
  ros__parameters:
    max_image_age: 0.5

# Between the controller and the arm: forwards good commands, zeros the arm when the controller's
# commands or its ~/status stop for command_timeout / heartbeat_timeout (ros2_control's
# JointGroupVelocityController, or the mock with command_timeout: 10, would hold the last one). Joint
# space: from visual_servo_controller/commands to forward_velocity_controller/commands.
command_watchdog:
  ros__parameters:
    command_timeout: 0.0          # two periods of rate_hz
    heartbeat_timeout: 0.5
    twist_input: visual_servo_controller/twist
    joint_input: visual_servo_controller/commands
    joint_controller: forward_velocity_controller

visual_servo_controller:
  ros__parameters:
    method: soco
    # commands go to the watchdog, which forwards them to the arm
    twist_topic: visual_servo_controller/twist
    joint_controller: visual_servo_controller     # joint space: visual_servo_controller/commands
    tick_on_features: true      # answer every image at once (rate_hz = the camera's fps: Δt = 1/30 s)
    convergence_time_constant: 2.0
    lambda: 0.99
    gain: 0.125
    alpha: -1.0
    feature_timeout: 0.3
    start_enabled: false
    fallback_to_ibvs: false
    # Robust SOCO's visibility constraint (3.22) holds over the measured age of the answered features
    # plus 10 ms for the command's way to the mock (at Case 4's speed a point moves ~0.4 px per ms):
    # Case 4 with the timer then stays within 0.24 px of its bounds on a loaded machine (2.2 px with
    # 0 ms, 4.8 px and lost without latency compensation).
    latency_compensation: true
    uncertainty_latency_s: 0.02
    # Joint space (the A255 cases): the same NOMINAL acceleration limits as the mock's drives, and their
    # lag: τ = 0.05 s plus half a 1/30 s tick for the saturation = 0.067 s (core.joint_limits).
    joint_limits_file: crs_a255_joint_limits
    drive_lag_s: 0.067
