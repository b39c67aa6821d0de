"""The parameter schema: every node parameter declared once, with its type (the default's), range or
choices, description, and whether it can be changed live (`read_only`: only at start-up).

The nodes declare these (socovs_ros.nodes.parameters turns a `Spec` into a ROS ParameterDescriptor),
validate live changes with them, and refuse a parameters file key that no table declares, naming the
nearest known key. A scenario file's `controller:` section takes the controller's keys by the same
names, checked by `check_value` (core.scenario). The rules that tie keys together live in core.settings
(the controller's).
"""
import difflib
import math
from dataclasses import dataclass
from typing import Any, Iterable, Optional, Tuple

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.interaction import DEPTH_MODES
from socovs_ros.core.servo import AXIS_NAMES, METHODS, PBVS_ROTATIONS, SPACES

#: The default of a double-array parameter that is unset at start (declared with that type, no value).
ARRAY = 'double_array'


@dataclass(frozen=True)
class Spec:
    """One parameter: name, default (its type is the parameter's type), description, range or choices."""

    name: str
    default: Any
    description: str
    range: Optional[Tuple[float, float]] = None
    choices: Tuple[str, ...] = ()
    read_only: bool = False
    reset_by: Tuple[str, ...] = ()     # an array set back to [] when one of these changes without it


#: visual_servo_controller (core.settings.build_settings turns the values into Settings).
CONTROLLER = (
    Spec('method', 'soco', 'control law: soco (eqs. 3.16-3.23), ibvs or pbvs', choices=METHODS),
    Spec('rate_hz', 10.0, 'control rate; the Δt of (3.18)-(3.19) is 1/rate_hz', (0.1, 1000.0)),
    Spec('tick_on_features', False, 'tick on every new features message (less latency) instead of the timer, '
         'which then only ticks to stop the arm when features are stale; Δt stays 1/rate_hz, so set rate_hz '
         'to the camera rate'),
    Spec('lambda', 0.99, 'error-reduction rate λ of (3.17), per tick, in (0, 1) (checked even while '
         'convergence_time_constant replaces it)', (0.0, 1.0)),
    Spec('gain', 0.125, 'IBVS/PBVS per-tick gain in (0, 1]: each tick removes this fraction of the error '
         '(checked even while convergence_time_constant replaces it)', (0.0, 1.0)),
    Spec('convergence_time_constant', 0.0, 'τ in s; > 0 makes the error decay as exp(-t/τ) at any rate_hz: '
         'λ = exp(-Δt/τ) and gain = 1 - exp(-Δt/τ) replace lambda and gain; 0: use them', (0.0, 1e4)),
    Spec('alpha', -1.0, 'α of (3.16) (>= 0); -1: automatic, eq. (5.1) at the first tick', (-1.0, 1e9)),
    Spec('feature_weight', 0.0, 'weight of the pixel errors inside (3.17); 0: 1/f (normalised units)',
         (0.0, 1e6)),
    Spec('depth_mode', 'current', 'depths and features of the interaction matrix L', choices=DEPTH_MODES),
    Spec('pbvs_rotation', 'rpy', 'PBVS rotation error: roll-pitch-yaw (eq. 2.4) or theta_u',
         choices=PBVS_ROTATIONS),
    Spec('image_bounds', ARRAY, '[u_min, v_min, u_max, v_max] px of the visibility constraint (3.22); '
         'unset or []: none'),
    Spec('linear_velocity_limit', 0.05, 'per-axis |v| bound of (3.23), m/s; always finite (no unbounded '
         'servoing on a robot)', (1e-4, 5.0)),
    Spec('angular_velocity_limit', 0.5, 'per-axis |ω| bound of (3.23), rad/s; always finite', (1e-4, 10.0)),
    Spec('linear_acceleration_limit', 0.0, 'camera space: per-axis |Δv|/Δt bound between ticks (m/s²), '
         'intersected into the velocity box (3.23); 0: none', (0.0, 1e3)),
    Spec('angular_acceleration_limit', 0.0, 'camera space: per-axis |Δω|/Δt bound between ticks (rad/s²); '
         '0: none', (0.0, 1e3)),
    Spec('axis_mask', [True] * 6, '[vx, vy, vz, wx, wy, wz]: false holds that camera twist axis at '
         'exactly 0'),
    Spec('feature_timeout', 0.3, 'features older than this (s, by header stamp) stop the robot: lost. In '
         'timer mode (tick_on_features false) every tick until then answers the newest features, so a '
         'robot keeps moving on them for up to this long after the last image', (0.001, 2.0)),
    Spec('image_margin_px', 5.0, 'plausibility: a feature further than this outside the image is rejected '
         '(lost)', (0.0, 1000.0)),
    Spec('min_separation_px', 2.0, 'plausibility: two features closer than this are not distinct (lost)',
         (0.0, 1000.0)),
    Spec('max_reprojection_px', 5.0, 'plausibility: the target seen at target_pose must reproject within '
         'this of the features (lost)', (1e-3, 1000.0)),
    Spec('working_range_m', [0.02, 3.0], '[near, far] m: every target point (measured, and of the goal) '
         'must lie in front of the camera at a depth in this range (lost / fault)'),
    Spec('converged_feature_px', 0.5, 'converged when every point is within this distance of s* (px)',
         (1e-6, 1e4)),
    Spec('converged_position_m', 0.001, '... and the estimated camera position within this (m)', (1e-9, 1e3)),
    Spec('converged_rotation_deg', 0.1, '... and the estimated camera rotation within this (deg)',
         (1e-9, 360.0)),
    Spec('fallback_to_ibvs', False, 'when SOCO or PBVS fails on a tick, command IBVS for that tick '
         '(a diagnostic says so) instead of stopping with fault'),
    Spec('uncertainty_focal_rel', 0.0, 'robust SOCO (core.robust_soco, docs/robustness.md; camera and joint '
         'space): |f/f_true - 1| bound of fx and fy', (0.0, 0.5)),
    Spec('uncertainty_principal_px', 0.0, 'robust SOCO: |c - c_true| bound of cx and cy (px)', (0.0, 200.0)),
    Spec('uncertainty_depth_rel', 0.0, 'robust SOCO: |Z_true/Z - 1| bound of every depth', (0.0, 0.5)),
    Spec('uncertainty_noise_px', 0.0, 'robust SOCO: bound of the pixel noise of every coordinate',
         (0.0, 20.0)),
    Spec('uncertainty_latency_s', 0.0, 'upper bound of the delay of a command beyond the age of the features '
         'it answers (transport, the driver) (s): robust SOCO\'s (3.22) holds for every delay from 0 up to '
         'it, and in joint space the joint limits hold over it too', (0.0, 0.5)),
    Spec('uncertainty_hand_eye_deg', 0.0, 'robust SOCO: angle between the believed and the true camera '
         'frame on the arm (the hand-eye rotation error, deg)', (0.0, 30.0)),
    Spec('uncertainty_hand_eye_m', 0.0, 'robust SOCO: distance between the believed and the true camera '
         'origin (the hand-eye translation error, m)', (0.0, 0.2)),
    Spec('uncertainty_joint_rad', 0.0, 'robust SOCO, joint space: |q_measured - q_true| bound of every '
         'joint (rad; a revolute chain)', (0.0, 0.1)),
    Spec('latency_compensation', True, 'robust SOCO: the visibility constraint (3.22) holds over the '
         'measured age of the answered features plus uncertainty_latency_s, not one tick only'),
    Spec('max_latency_s', 0.2, 'cap of that latency (s); features older than this are answered as if '
         'this old', (0.0, 1.0)),
    Spec('start_enabled', False, 'servo as soon as data arrives; false: wait for ~/enable', read_only=True),
    Spec('scenario', '', 'scenario file or case name (config/cases): target model and goal', read_only=True),
    Spec('target_file', '', 'target model file (dots or a fiducial marker), when no scenario is given',
         read_only=True),
    Spec('desired_pose', ARRAY, '[x, y, z, roll, pitch, yaw_deg]: T_target_camera* (replaces the '
         "scenario's desired pose)"),
    Spec('desired_features', ARRAY, '[u1, v1, u2, v2, ...] px: s* (default: the target seen at '
         'desired_pose); reset to [] when desired_pose alone is changed', reset_by=('desired_pose',)),
    Spec('hand_eye', ARRAY, '[x, y, z, roll, pitch, yaw_deg]: T_tool_camera; given, twists are published '
         'in tool_frame (core.pose.twist_adjoint)', read_only=True),
    Spec('tool_frame', 'tool0', 'frame_id of the twist when hand_eye is given', read_only=True),
    Spec('twist_topic', 'servo_node/delta_twist_cmds', 'output topic of the twist', read_only=True),
    Spec('space', 'camera', 'camera: plan and publish the camera twist; joint: plan the joint velocity of '
         'the robot model (robot_description) and publish it on <joint_controller>/commands',
         choices=SPACES, read_only=True),
    Spec('robot_description_file', '', "joint space: URDF file of the arm; '': the robot_description topic "
         '(std_msgs/String, transient-local, as robot_state_publisher publishes it)', read_only=True),
    Spec('base_link', 'base_link', 'joint space: the chain base_link -> tip_link of the URDF',
         read_only=True),
    Spec('tip_link', 'tool0', 'joint space: the link that carries the camera (hand_eye: T_tip_camera)',
         read_only=True),
    Spec('joint_controller', 'forward_velocity_controller', 'joint space: the JointGroupVelocityController '
         'whose <name>/commands (std_msgs/Float64MultiArray, model joint order) take the joint velocities',
         read_only=True),
    Spec('joint_limit_margin', 0.02, 'joint space: q_lo + margin <= q + q̇Δt <= q_hi - margin (rad, or m)',
         (0.0, 1.0)),
    Spec('joint_limits_file', '', "joint space: ros2_control joint_limits YAML (has_acceleration_limits, "
         'max_acceleration per joint; a path or a name in config/ros2_control): |q̇ₖ - q̇ₖ₋₁| <= a_max Δt '
         "and braking at a_max before the range less the margin (core.joint_limits); '': no acceleration "
         'limits'),
    Spec('drive_lag_s', 0.0, 'joint space: the arm\'s drives travel this long (s) at their velocity beyond '
         'their commands once these stop (a first-order velocity loop: its time constant, plus half a tick '
         'when it saturates at max_acceleration); counted in the position limits, and SOCO checks '
         'visibility along the motion through a drive of this time constant too; 0: an ideal drive',
         (0.0, 1.0)),
    Spec('joint_state_timeout', 0.1, 'joint space: joint_states older (by header stamp) than this (s), or '
         'stamped in the future, stop the arm: lost', (0.001, 2.0)),
    Spec('joint_position_tolerance', 0.01, 'joint space: joint_states outside the URDF range by more than '
         'this (rad, or m) are rejected (lost)', (0.0, 1.0)),
    Spec('joint_rate_tolerance', 0.2, 'joint space: joint_states that moved more than (|commanded q̇| + '
         'this) x Δt since the last are rejected (rad/s: a jump, or a second source; lost)', (0.0, 100.0)),
    Spec('max_joint_speed', ARRAY, 'joint space: per-joint speed bound (rad/s) that a robot_description '
         'may not exceed; unset or []: the first model\'s own limits (a later model may not be faster)'),
)

#: feature_tracker
TRACKER = (
    Spec('scenario', '', "scenario file or case name (config/cases) whose target is tracked", read_only=True),
    Spec('target_file', '', 'target model file (dots: points, diameters, polarity; or one fiducial marker: '
         'family, id, size); replaces the scenario\'s', read_only=True),
    Spec('initial_pose_hint', ARRAY, '[x, y, z, roll, pitch, yaw_deg]: T_target_camera '
         'roughly at start-up, to order dots of identical sizes (the operator\'s initialisation); '
         'unset: none',
         read_only=True),
    Spec('debug_image', False, 'publish ~/debug_image (the frame with what the tracker found; drawn only '
         'while subscribed)', read_only=True),
    Spec('debug_image_rate', 5.0, 'at most this many ~/debug_image per second (Hz)', (0.1, 1000.0)),
    Spec('max_image_age', 0.5, 'images older than this (s, by header stamp) are dropped', (0.001, 60.0)),
    Spec('prior_timeout', 2.0, 'the initial_pose_hint (after the first CameraInfo) and the last good pose '
         '(after it was measured) order the dots only this long (s); later the dots are detected from '
         'scratch',
         (0.0, 60.0)),
    Spec('debug_desired_features', ARRAY, '[u1, v1, u2, v2, ...] undistorted px: the desired features s* '
         'drawn on ~/debug_image (the tracker does not know the goal: give the controller\'s); unset or []: '
         'not drawn'),
    Spec('debug_image_bounds', ARRAY, '[u_min, v_min, u_max, v_max] undistorted px: the image bounds of the '
         'visibility constraint (3.22) drawn on ~/debug_image (the controller\'s image_bounds); unset or []: '
         'not drawn'),
    # the tracker's options (vision.tracker.TrackerOptions, the same defaults; vision.tracker_parameters):
    # node parameters and socovs-track flags (--min-area-px ...)
    Spec('pose_method', 'auto', 'pose estimation: auto (IPPE for a planar target, else SQPnP), or one '
         'method; ippe and homography need a coplanar target',
         choices=('auto', 'ippe', 'homography', 'sqpnp', 'iterative')),
    Spec('threshold_offset', 20.0, 'detection: dot pixels are this many grey levels beyond the local mean; '
         'lower it for faint prints, raise it when noise makes speckles', (0.0, 255.0)),
    Spec('block_size', 0, 'detection: adaptive-threshold window (odd px); 0: half the image\'s smaller side. '
         'Smaller when the lighting varies over short distances', (0, 65535)),
    Spec('min_contrast', 20.0, 'grey levels between a dot\'s interior and its surroundings; lower it for '
         'dim, low-contrast images', (0.0, 255.0)),
    Spec('min_area_px', 12.0, 'detection: blobs of fewer pixels are not dots (12: a dot 4 px across); raise '
         'it to ignore small clutter when the dots are large', (0.0, 1e7)),
    Spec('max_area_fraction', 0.25, 'detection: blobs larger than this fraction of the image are not dots',
         (0.0, 1.0)),
    Spec('min_circularity', 0.96, 'detection: area over that of the ellipse of equal moments (1 for any '
         'ellipse); lower it for blurred or JPEG-damaged dots', (0.0, 1.0)),
    Spec('min_convexity', 0.8, 'detection: area over that of the convex hull (thin dots\' pixel steps: about '
         '0.85)', (0.0, 1.0)),
    Spec('max_axis_ratio', 4.0, 'detection: major over minor axis (4: a dot seen 75° off its normal); raise '
         'it for steeper views', (1.0, 100.0)),
    Spec('max_candidates', 64, 'more dot-like blobs than this: the image is reported cluttered; raise it for '
         'busy backgrounds (each candidate costs a measurement)', (1, 100000)),
    Spec('max_foreign_coverage', 0.35, 'measurement: a pixel of the centroid\'s disc 1.5 px outside the dot '
         'this far towards the dot\'s level (of its contrast) is something else, measured without it',
         (0.0, 1.0)),
    Spec('max_background_deviation', 0.25, 'measurement: a ring pixel this far from the background plane (of '
         'the contrast) is not background (text, a print edge); raise it for noisy images', (0.0, 1.0)),
    Spec('min_background_fraction', 0.25, 'measurement beside something else: fewer ring pixels of '
         'background than this fraction and the dot is not measured (occluded; a dot in a print\'s corner: '
         'about 0.4)', (0.0, 1.0)),
    Spec('max_diameter_mismatch_px', 0.6, 'a dot whose equivalent diameter differs this much (px) from the '
         'pose\'s, relative to the median dot, is reported lost (cut by an occluder); raise it for '
         'non-planar targets with rough intrinsics', (0.0, 1000.0)),
    Spec('focal_uncertainty_rel', 0.2, '|f/f_true - 1| bound of the focal length (as the controller\'s '
         'uncertainty_focal_rel): a non-planar target keeps a dot whose area fits a focal length within it',
         (0.0, 0.99)),
    Spec('edge_px', 3, 'measurement: the centroid disc reaches this far (px) beyond the dot (edge, blur); '
         'raise it for strong blur', (0, 100)),
    Spec('ring_px', 3, 'measurement: width (px) of the background ring around that disc', (1, 100)),
    Spec('search_margin_px', 1.5, 'tracking: how far (px) a dot may be off its predicted position; raise it '
         'for fast or jerky motion', (0.0, 1000.0)),
    Spec('max_reprojection_error', 0.15, 'pose: RMS reprojection error over the dots\' RMS distance from '
         'their centroid above which the pose fails (a wrong order or detection)', (0.0, 10.0)),
    Spec('correct_perspective_bias', True, 'remove the perspective bias of each centroid (the centre of a '
         'circle\'s image ellipse is not the image of its centre)'),
    Spec('bias_iterations', 1, 'rounds of bias removal and pose refinement from scratch', (0, 20)),
    Spec('max_saturated_fraction', 0.5, 'an image with more of its pixels at 255 is reported saturated',
         (0.0, 1.0)),
)

#: mock_camera_robot
MOCK = (
    Spec('scenario', '', 'scenario file or case name (config/cases): cameras, target, initial pose',
         read_only=True),
    Spec('fps', 30.0, 'camera frame rate (Hz)', (1.0, 1000.0)),
    Spec('command_timeout', 0.1, 'the arm stops when the newest command is older than this (s)',
         (0.001, 10.0)),
    Spec('command_latency', 0.0, 'each command takes effect this long after it arrives (s)', (0.0, 5.0)),
    Spec('time_constant_s', 0.0, 'arm: the joint velocity loop lags the command as dq̇/dt = (q̇_cmd - q̇)/τ '
         '(core.drive, s); 0: executed at once', (0.0, 10.0)),
    Spec('joint_limits_file', '', "arm: ros2_control joint_limits YAML (a path or a name in "
         "config/ros2_control) whose max_acceleration saturates |dq̇/dt| of the drives (core.drive); '': no "
         'saturation', read_only=True),
    Spec('ignored_axis', '', "a camera twist axis the arm cannot move (5-DOF); '': none",
         choices=('',) + AXIS_NAMES),
    Spec('noise_sigma', 0.0, 'Gaussian image noise (grey levels) of the rendered images', (0.0, 100.0)),
    Spec('camera_frame', 'camera_optical_frame', 'frame_id of the image and camera_info', read_only=True),
    Spec('target_frame', 'target', 'frame_id of ~/camera_pose', read_only=True),
    Spec('twist_topic', 'servo_node/delta_twist_cmds', 'input topic of the twist', read_only=True),
    Spec('robot_description_file', '', "arm: URDF file replacing the scenario robot section's model ('': "
         "the section's)", read_only=True),
    Spec('joint_controller', 'forward_velocity_controller',
         'arm: the JointGroupVelocityController name; joint velocities on <name>/commands', read_only=True),
)

#: command_watchdog (nodes.command_watchdog; core.command_gate is its rule).
WATCHDOG = (
    Spec('space', 'camera', 'joint: Float64MultiArray joint velocities; camera: TwistStamped camera twists',
         choices=SPACES, read_only=True),
    Spec('rate_hz', 30.0, "the controller's command rate: zeros go out at this rate while commands are "
         'stale', (0.1, 1000.0)),
    Spec('command_timeout', 0.0, 'no command forwarded within this (s) stops the arm (zeros at rate_hz); '
         '0: two periods of rate_hz', (0.0, 10.0)),
    Spec('heartbeat_timeout', 0.5, "the controller's ~/status older than this (s) stops the arm",
         (0.001, 10.0)),
    Spec('controller_status', 'visual_servo_controller/status', "the controller's heartbeat "
         '(DiagnosticStatus)', read_only=True),
    Spec('joint_input', 'visual_servo_controller/commands', "joint space: the controller's joint "
         'velocities (std_msgs/Float64MultiArray)', read_only=True),
    Spec('joint_controller', 'forward_velocity_controller', "joint space: the arm's "
         'JointGroupVelocityController; forwarded on <name>/commands', read_only=True),
    Spec('twist_input', 'visual_servo_controller/twist', "camera space: the controller's TwistStamped",
         read_only=True),
    Spec('twist_topic', 'servo_node/delta_twist_cmds', 'camera space: where the twist is forwarded',
         read_only=True),
    Spec('linear_velocity_limit', 0.05, 'camera space: a twist with a |v| component above this (m/s) is '
         'zeroed', (1e-4, 5.0)),
    Spec('angular_velocity_limit', 0.5, 'camera space: a twist with a |ω| component above this (rad/s) is '
         'zeroed', (1e-4, 10.0)),
    Spec('robot_description_file', '', "joint space: URDF of the arm; '': the robot_description topic",
         read_only=True),
    Spec('base_link', 'base_link', 'joint space: the chain base_link -> tip_link of the URDF',
         read_only=True),
    Spec('tip_link', 'tool0', 'joint space: the chain base_link -> tip_link of the URDF', read_only=True),
)

#: Every node's table, by node name (the parameter reference and the unknown-key check read these).
TABLES = {'visual_servo_controller': CONTROLLER, 'feature_tracker': TRACKER, 'mock_camera_robot': MOCK,
          'command_watchdog': WATCHDOG}

#: Parameters that rclpy itself declares or reads (and their prefixes).
ROS_BUILTIN = ('use_sim_time', 'start_type_description_service', 'qos_overrides.')


def check_known(keys: Iterable[str], own: Iterable[str]) -> None:
    """ConfigError for the first key that no node of the package declares (a misspelling), naming the
    nearest known key; keys of the other nodes pass (a /** section of a parameters file is shared)."""
    known = set(own) | {s.name for specs in TABLES.values() for s in specs}
    for key in keys:
        if key in known or key.startswith(ROS_BUILTIN):
            continue
        raise ConfigError(f'unknown parameter {key!r}{nearest(key, known)}')


def nearest(key: str, known: Iterable[str]) -> str:
    """'; did you mean 'x'?' for the known name nearest a misspelt key ('' when none is near)."""
    close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.5)
    return f'; did you mean {close[0]!r}?' if close else ''


def check_value(spec: Spec, value, where: str = ''):
    """The value as the parameter's type (an int for an integer parameter, a number as float for a float
    one), or ConfigError: of the default's type, within the range, one of the choices; an array of
    numbers (of booleans for a boolean list). Every node's, scenario's and tool's check of a value."""
    where = where or spec.name
    default, number = spec.default, (int, float)
    if default is ARRAY or isinstance(default, list):
        flags = default is not ARRAY and all(isinstance(v, bool) for v in default)
        ok = isinstance(value, list) and all(
            isinstance(v, bool) if flags else (isinstance(v, number) and not isinstance(v, bool)
                                               and math.isfinite(v)) for v in value)
        if not ok:
            raise ConfigError(f'{where}: expected a list of {"booleans" if flags else "numbers"}, '
                              f'got {value!r}')
        return list(value) if flags else [float(v) for v in value]
    if isinstance(default, bool) or isinstance(default, str):
        if not isinstance(value, type(default)) or (spec.choices and value not in spec.choices):
            expected = f'one of {", ".join(spec.choices)}' if spec.choices else \
                'true or false' if isinstance(default, bool) else 'a string'
            raise ConfigError(f'{where}: expected {expected}, got {value!r}')
        return value
    integer = isinstance(default, int)
    if isinstance(value, bool) or not isinstance(value, number) or not math.isfinite(value) or \
            (integer and not float(value).is_integer()):
        raise ConfigError(f'{where}: expected {"an integer" if integer else "a number"}, got {value!r}')
    if spec.range is not None and not spec.range[0] <= value <= spec.range[1]:
        raise ConfigError(f'{where}: must lie in [{spec.range[0]:g}, {spec.range[1]:g}], got {value!r}')
    return int(value) if integer else float(value)


def check_parameters(node: str, values: dict) -> dict:
    """The values of node `node`'s parameters checked against its table (the name known, the value of
    the type and in the range: check_value); ConfigError for the first bad one, as a parameters file or
    a -p override would be refused at the node's start."""
    specs = {spec.name: spec for spec in TABLES[node]}
    check_known(values, specs)
    return {key: check_value(specs[key], value) if key in specs else value for key, value in values.items()}
