# The real robot: a 5-DOF CRS-A255 with an eye-in-hand Point Grey Firefly MV (640x480), as in section 6
# of the paper. Start the tracker and the controller with this file, next to your camera driver, your
# arm's ros2_control (a JointGroupVelocityController named forward_velocity_controller and a
# joint_state_broadcaster) and robot_state_publisher with config/robots/crs_a255.urdf (see
# docs/real_robot.md), e.g.
#   feature_tracker --ros-args --params-file config/crs_a255.yaml -r camera/image_raw:=/camera/image_raw ...
#   command_watchdog --ros-args --params-file config/crs_a255.yaml
#   visual_servo_controller --ros-args --params-file config/crs_a255.yaml
# The controller's commands go to command_watchdog (visual_servo_controller/commands), which forwards
# them to forward_velocity_controller/commands and zeros the arm when they or the controller's ~/status
# stop: the JointGroupVelocityController has no timeout and would hold the last command.
# then teach the goal by showing (put the camera at the goal, call ~/capture_goal) or set desired_pose,
# and enable with ~/enable (start_enabled is false: nothing moves before that call).
#
# Intrinsics: they come from the camera driver's CameraInfo (camera/camera_info), never from parameters.
# The paper's calibration (section 6: u0 = 296.54, v0 = 266.04, fk_u = 1395.92, fk_v = 1397.88 px,
# f = 8.3 mm) is in config/camera_info/firefly_mv.yaml, in the camera_calibration format that camera
# drivers publish as CameraInfo (camera_info_url); replace it by your own calibration.
/**:
  ros__parameters:
    target_file: crs_a255_dots     # config/targets/crs_a255_dots.yaml: four dots on a 30 mm square
    twist_topic: servo_node/delta_twist_cmds   # the arm's twist input (camera space), the watchdog's output
    # Read by the controller and the watchdog alike (the watchdog checks the commands against them).
    # MoveIt Servo halts when commands are more than 0.1 s apart: publish well above 10 Hz.
    rate_hz: 30.0
    # Joint space: SOCO plans the joint velocity q̇ of the arm, the camera twist is v = J(q) q̇ (the range
    # of the arm's Jacobian, whatever its posture), with the joint speed limits of the URDF and its joint
    # ranges over the tick (q_lo + margin <= q + q̇Δt <= q_hi - margin) as constraints; the joint
    # velocities go to forward_velocity_controller/commands (std_msgs/Float64MultiArray, the model's
    # joint order: waist, shoulder, elbow, wrist_pitch, tool_roll) through the watchdog, which zeros a
    # command beyond the URDF's speed limits; the joint positions come from joint_states
    # (joint_state_broadcaster); joint_states older than joint_state_timeout stop the arm.
    space: joint
    robot_description_file: ''     # '': the URDF from robot_description (robot_state_publisher's topic)
    base_link: base_link           # the chain of config/robots/crs_a255.urdf
    tip_link: tool0
    # Conservative limits of the camera twist (per axis; in joint space too, as rows on J q̇), far below
    # what the arm can do: at this file's τ they, not the rate, set the speed (docs/time_to_goal.md). In
    # camera space the watchdog zeros a twist beyond them.
    linear_velocity_limit: 0.03
    angular_velocity_limit: 0.2

feature_tracker:
  ros__parameters:
    max_image_age: 0.2

command_watchdog:
  ros__parameters:
    command_timeout: 0.0           # two periods of rate_hz: 67 ms
    heartbeat_timeout: 0.5         # the controller's ~/status comes with every tick
    joint_input: visual_servo_controller/commands
    joint_controller: forward_velocity_controller
    twist_input: visual_servo_controller/twist

visual_servo_controller:
  ros__parameters:
    method: soco
    joint_controller: visual_servo_controller   # joint space: to command_watchdog on <this>/commands
    twist_topic: visual_servo_controller/twist  # camera space: to command_watchdog
    # τ = 0.1 s: SOCO as fast as IBVS at its best gain inside this file's limits (socovs-compare
    # --time-to-goal, docs/time_to_goal.md "As shipped": 0.96-1.04x on experiments 1-3; a255_border_rot90
    # converges where IBVS hits a joint limit at every gain). λ = exp(-Δt/τ) = 0.72 per 33 ms tick asks
    # for more than the limits allow far from the goal: those ticks take the fastest decrease the limits
    # allow ('reduced rate' in ~/status), the last ones the full λ. The paper's speed (λ = 0.975 per 200 ms tick) is
    # convergence_time_constant: 7.9, about 20 times slower here; 0.0 applies lambda and gain per tick.
    lambda: 0.975
    gain: 0.075                    # IBVS/PBVS per tick while convergence_time_constant is 0
    convergence_time_constant: 0.1
    alpha: -1.0                    # eq. (5.1) at the first tick
    joint_state_timeout: 0.2
    # The bound on q + q̇Δt holds one tick ahead; the arm moves on while an image and a command travel.
    # Through the mock (a255_border_rot90, τ = 2 s, joints up to 0.8 rad/s) a joint came 0.008 rad
    # from its limit with a 0.02 rad margin. At this file's camera limits the joints move far slower.
    joint_limit_margin: 0.05       # rad (about 3 deg)
    # NOMINAL acceleration limits (not from a datasheet; config/ros2_control/crs_a255_joint_limits.yaml):
    # |q̇ₖ - q̇ₖ₋₁| <= max_acceleration Δt, braking at them before each range; and the drives' lag, NOMINAL
    # too: a 50 ms velocity loop plus half a 1/30 s tick for its saturation; measure the real arm's.
    joint_limits_file: crs_a255_joint_limits
    drive_lag_s: 0.067
    # PLACEHOLDER: [x, y, z, roll, pitch, yaw_deg] of the camera optical frame in tip_link (T_tool_camera)
    # from YOUR hand-eye calibration. This is the nominal mount of the a255_* cases (50 mm along tool0's
    # z axis, the optical axis along it, image rows along the wrist-pitch axis), not a measurement. In
    # joint space it places the camera on the chain; with space: camera the twist is published in
    # tool_frame instead of the camera frame.
    hand_eye: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]
    tool_frame: tool0
    # Camera-twist output only (space: camera, for a driver or MoveIt Servo that takes a twist; ignored
    # in joint space): the 5-DOF arm has waist, shoulder, elbow, wrist pitch and wrist roll, no wrist
    # yaw. With the camera looking along the tool (roll) axis and its image rows (x axis) parallel to
    # the wrist-pitch axis, the wrist gives rotations about the camera x axis (pitch, as in experiment
    # 2) and z axis (roll, as in experiment 3); rotation about the camera y axis (within the arm's
    # vertical plane, across the pitch axis) is the one the arm cannot make without moving the wrist
    # centre, so ω_y is held at exactly zero. Mounted a quarter turn differently, mask ω_x instead.
    # This is an approximation: it holds only while the tool is vertical; tilted, turning the waist adds
    # an ω_y, the driver executes the least-squares approximation of the masked twist, and the error
    # cone (3.17) and the bounds (3.22) no longer hold for the motion that happens (docs/joint_space.md).
    axis_mask: [true, true, true, true, false, true]
    image_bounds: [10.0, 10.0, 630.0, 470.0]
    feature_timeout: 0.2
    converged_feature_px: 0.5
    converged_position_m: 0.0005
    converged_rotation_deg: 0.1
    fallback_to_ibvs: false        # a solver failure stops the arm (fault) rather than switching law
    start_enabled: false
    # The goal of the paper's experiments 1 and 2 (object frame, m and deg [roll, pitch, yaw]); replace
    # it by ~/capture_goal at your own goal.
    desired_pose: [-0.0142, -0.00848, 0.17982, 179.73, -3.06, -1.36]
