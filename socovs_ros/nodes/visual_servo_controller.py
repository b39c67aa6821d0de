"""visual_servo_controller: SOCO / IBVS / PBVS on the tracker's features and target pose.

Subscribes `camera/camera_info` (intrinsics), `feature_tracker/features` (PolygonStamped, undistorted
pixels in target order), `feature_tracker/target_pose` (PoseStamped, the target in the camera optical
frame) and `feature_tracker/status`. A timer at `rate_hz` (or every new features message, with
`tick_on_features`) runs the controller and publishes a TwistStamped on `twist_topic` (reliable,
stamped with the time of the tick's decision — the time at which the supervisor found the features
younger than `feature_timeout`, just before the solve (`solve_time_us`) — m/s and rad/s, in the camera
optical frame or, with `hand_eye`, in `tool_frame`). `~/status` (DiagnosticStatus, every tick): message
= the state (disabled, waiting, servoing, converged, lost, fault) and key-values with the errors, the
solve time, the stamp of the features the twist answers (`features_stamp`, the image's), when they
arrived (`features_received`), the twist's stamp (`twist_stamp`) and when the command was published
(`command_published`, after the solve). `/diagnostics` (DiagnosticArray,
1 Hz and on every state change).
Services: `~/enable` (SetBool), `~/capture_goal` (Trigger: the current features and pose become the goal).

Every tick that is not 'servoing' commands an exactly zero twist; when disabled, one zero twist is sent
at the transition and then nothing (so another command source may take over).
"""
import math
import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from std_msgs.msg import Float64MultiArray, String
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, JointState
from std_srvs.srv import SetBool, Trigger

from socovs_ros.core.controllers import limit_twist
from socovs_ros.core.methods import make_controller
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.interaction import DEPTH_MODES
from socovs_ros.core.metrics import pose_errors
from socovs_ros.core.pose import invert_transform, points_in_frame, transform_points, twist_adjoint
from socovs_ros.core.robust_soco import HISTORY as LATENCY_HISTORY, RobustSocoController
from socovs_ros.core.uncertainty import UNCERTAINTY_KEYS, Uncertainty
from socovs_ros.core.plausibility import MeasurementGate, PlausibilityLimits, goal_problem
from socovs_ros.core.robot import RobotModel, scale_into_box
from socovs_ros.core.servo import (METHODS, PBVS_ROTATIONS, SPACES, ControllerConfig, ServoGoal,
                                   ServoMeasurement)
from socovs_ros.core.supervisor import (ConvergenceThresholds, Decision, ServoState, ServoSupervisor,
                                        TickInputs)
from socovs_ros.nodes.conversions import (DESCRIPTION_QOS, RECORD_QOS, CameraInfoReader, InputGuard,
                                          MalformedMessage, check_stamp, diagnostic, diagnostic_values,
                                          joint_positions_from_msg, points_from_polygon, seconds_to_stamp,
                                          transform_from_pose_msg, twist_msg)
from socovs_ros.nodes.parameters import LiveParameters, Spec, declare, pose_parameter
from socovs_ros.nodes.runtime import run
from socovs_ros.nodes.targets import load_target_points

LEVELS = {ServoState.DISABLED: DiagnosticStatus.OK, ServoState.WAITING: DiagnosticStatus.OK,
          ServoState.SERVOING: DiagnosticStatus.OK, ServoState.CONVERGED: DiagnosticStatus.OK,
          ServoState.LOST: DiagnosticStatus.WARN, ServoState.FAULT: DiagnosticStatus.ERROR}
DIAGNOSTICS_PERIOD_S = 1.0
#: With tick_on_features, the timer checks this many times per feature_timeout that features still come.
WATCHDOG_TICKS_PER_TIMEOUT = 10
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
TRACKER_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)

ARRAY = Parameter.Type.DOUBLE_ARRAY
SPECS = (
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
    Spec('uncertainty_focal_rel', 0.0, 'robust SOCO (core.robust_soco; camera space only, ignored with space '
         'joint): |f/f_true - 1| bound of fx and fy',
         (0.0, 0.5)),
    Spec('uncertainty_principal_px', 0.0, 'robust SOCO: |c - c_true| bound of cx and cy (px)', (0.0, 200.0)),
    Spec('uncertainty_depth_rel', 0.0, 'robust SOCO: |Z_true/Z - 1| bound of every depth', (0.0, 0.5)),
    Spec('uncertainty_noise_px', 0.0, 'robust SOCO: bound of the pixel noise of every coordinate',
         (0.0, 20.0)),
    Spec('uncertainty_latency_s', 0.0, 'delay of a command beyond the age of the features it answers '
         '(transport, the driver) (s): in robust SOCO\'s (3.22), and in joint space the joint limits hold '
         'over it too', (0.0, 0.5)),
    Spec('latency_compensation', True, 'robust SOCO: the visibility constraint (3.22) holds over the '
         'measured age of the answered features plus uncertainty_latency_s, not one tick only'),
    Spec('max_latency_s', 0.2, 'cap of that latency (s); features older than this are answered as if '
         'this old', (0.0, 1.0)),
    Spec('start_enabled', False, 'servo as soon as data arrives; false: wait for ~/enable', read_only=True),
    Spec('scenario', '', 'scenario file or case name (config/cases): target model and goal', read_only=True),
    Spec('target_file', '', 'target model file, when no scenario is given', read_only=True),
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
    Spec('joint_state_timeout', 0.2, 'joint space: joint_states older than this (s) stop the arm: lost',
         (0.001, 2.0)),
)


@dataclass
class Settings:
    """The validated parameters: the controller config and everything the node itself uses."""

    config: ControllerConfig
    rate_hz: float
    tick_on_features: bool
    feature_timeout: float
    thresholds: ConvergenceThresholds
    plausibility: PlausibilityLimits
    latency_compensation: bool
    max_latency_s: float
    command_latency_s: float            # uncertainty_latency_s: the command's delay beyond the feature age
    joint_state_timeout: float
    fallback_to_ibvs: bool
    desired_pose: Optional[np.ndarray]      # 4x4, or None: the scenario's
    desired_features: Optional[np.ndarray]  # (n, 2), or None: projected


def build_settings(values: dict, n_points: int, space: str = 'camera') -> Settings:
    """Settings from parameter values; ConfigError names the first bad one (every rule checked, whichever
    of lambda/gain and convergence_time_constant is in use)."""
    dt = 1.0 / values['rate_hz']
    if not 0.0 < values['lambda'] < 1.0:
        raise ConfigError(f'lambda: must lie in (0, 1), got {values["lambda"]}')
    if not 0.0 < values['gain'] <= 1.0:
        raise ConfigError(f'gain: must lie in (0, 1], got {values["gain"]}')
    tau = values['convergence_time_constant']
    if tau > 0:
        lam, gain = math.exp(-dt / tau), -math.expm1(-dt / tau)
        if not 0.0 < lam < 1.0:
            raise ConfigError(f'convergence_time_constant: τ = {tau} s at rate_hz {values["rate_hz"]} gives '
                              f'λ = {lam!r}, not inside (0, 1)')
    else:
        lam, gain = values['lambda'], values['gain']
    alpha = values['alpha']
    if alpha < 0 and alpha != -1.0:
        raise ConfigError(f'alpha: must be >= 0, or -1 for automatic (eq. 5.1), got {alpha}')
    bounds = values['image_bounds']
    if bounds and len(bounds) != 4:
        raise ConfigError(f'image_bounds: expected [u_min, v_min, u_max, v_max] or [], got {bounds}')
    if len(values['axis_mask']) != 6:
        raise ConfigError(f'axis_mask: expected 6 booleans [vx, vy, vz, wx, wy, wz], '
                          f'got {values["axis_mask"]}')
    config = ControllerConfig().replace(
        method=values['method'], dt=dt, error_reduction_rate=lam, gain=gain,
        alpha=None if alpha < 0 else alpha, feature_weight=values['feature_weight'] or None,
        depth_mode=values['depth_mode'], pbvs_rotation=values['pbvs_rotation'],
        image_bounds=tuple(bounds) if bounds else None,
        linear_velocity_limit=values['linear_velocity_limit'],
        angular_velocity_limit=values['angular_velocity_limit'], axis_mask=tuple(values['axis_mask']),
        uncertainty=(Uncertainty(**{key: values[f'uncertainty_{key}'] for key in UNCERTAINTY_KEYS})
                     if space == 'camera' else None),   # robust SOCO plans the camera twist only
        space=space, joint_limit_margin=values['joint_limit_margin'])
    if values['max_latency_s'] >= LATENCY_HISTORY * dt:
        raise ConfigError(f'max_latency_s: must be below {LATENCY_HISTORY} ticks of 1/rate_hz '
                          f'({LATENCY_HISTORY * dt:g} s), got {values["max_latency_s"]}')
    plausibility = PlausibilityLimits(values['image_margin_px'], values['min_separation_px'],
                                      values['max_reprojection_px'], tuple(values['working_range_m']))
    thresholds = ConvergenceThresholds(values['converged_feature_px'], values['converged_position_m'],
                                       values['converged_rotation_deg'])
    return Settings(config, values['rate_hz'], values['tick_on_features'], values['feature_timeout'],
                    thresholds, plausibility.validate(), values['latency_compensation'],
                    values['max_latency_s'], values['uncertainty_latency_s'], values['joint_state_timeout'],
                    values['fallback_to_ibvs'],
                    pose_parameter(values['desired_pose'], 'desired_pose'),
                    features_parameter(values['desired_features'], n_points))


def features_parameter(value, n_points: int) -> Optional[np.ndarray]:
    if not value:
        return None
    if len(value) != 2 * n_points or not all(math.isfinite(v) for v in value):
        raise ConfigError(f'desired_features: expected {2 * n_points} numbers [u1, v1, ...] for the '
                          f'{n_points} target points, or [], got {len(value)}')
    return np.asarray(value, dtype=float).reshape(n_points, 2)


@dataclass
class Measurement:
    """Features and the target pose of one image."""

    stamp: float
    features_px: np.ndarray
    T_camera_target: np.ndarray
    received: float              # node clock when the pair was complete


class VisualServoControllerNode(Node):
    NAME = 'visual_servo_controller'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in SPECS if s.read_only])
        self.target_points, self.scenario_goal_pose = load_target_points(fixed['scenario'],
                                                                         fixed['target_file'])
        self.hand_eye = pose_parameter(fixed['hand_eye'], 'hand_eye')
        self.tool_frame = fixed['tool_frame']
        self.space = fixed['space']
        self.chain = (fixed['base_link'], fixed['tip_link'])
        self.robot: Optional[RobotModel] = None
        self.joints = None                 # (stamp, q) of the newest accepted joint_states
        self.last_joint_stamp = -math.inf
        self.enabled = bool(fixed['start_enabled'])
        self.controller = self.fallback = self.goal = self.measurement = self.gate = None
        self.goal_problem = ''
        self.camera_info = CameraInfoReader()
        self.captured_goal: Optional[ServoGoal] = None
        self.camera_frame = ''
        self.tracker_lost = None           # (stamp, reason) of the newest 'lost' tracker status
        # why the newest features + pose pair, or joint_states, was rejected ('' once a good one is used)
        self.rejected = {'measurement': '', 'joint_states': ''}
        self.tick_count, self.timer, self.settings = 0, None, None
        self.last_errors = (math.nan,) * 4
        self.last_solve_time_us = self.last_rate = self.last_latency = math.nan
        self.last_twist = np.zeros(6)
        self.last_diagnostics = -math.inf
        self._pending = {'features': None, 'pose': None}

        live = [s for s in SPECS if not s.read_only]
        self.params = LiveParameters(self, live, self._build_settings, self._apply)
        self.supervisor = ServoSupervisor(self.params.settings.thresholds, enabled=self.enabled)
        if self.space == 'joint':
            self.joint_pub = self.create_publisher(Float64MultiArray, f'{fixed["joint_controller"]}/commands',
                                                   COMMAND_QOS)
            self.create_subscription(JointState, 'joint_states', self._on_joint_states, RECORD_QOS)
            if fixed['robot_description_file']:
                self._set_robot(RobotModel.from_urdf(fixed['robot_description_file'], *self.chain))
            else:
                self.create_subscription(String, 'robot_description', self._on_robot_description,
                                         DESCRIPTION_QOS)
        else:
            self.twist_pub = self.create_publisher(TwistStamped, fixed['twist_topic'], COMMAND_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', RECORD_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', RECORD_QOS)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                 qos_profile_sensor_data)
        self.create_subscription(PolygonStamped, 'feature_tracker/features', self._on_features, TRACKER_QOS)
        self.create_subscription(PoseStamped, 'feature_tracker/target_pose', self._on_pose, TRACKER_QOS)
        self.create_subscription(DiagnosticStatus, 'feature_tracker/status', self._on_tracker_status,
                                 TRACKER_QOS)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/capture_goal', self._on_capture_goal)
        self._apply(self.params.settings)

    # ------------------------------------------------------------------------------ parameters
    def _build_settings(self, values: dict) -> Settings:
        """build_settings, and the goal the new values give checked against the camera (when known)."""
        settings = build_settings(values, len(self.target_points), self.space)
        if self.camera is not None and self.captured_goal is None:
            problem = self._goal_problem(*self._parameter_goal(settings), settings)
            if problem:
                raise ConfigError(problem)
        return settings

    def _apply(self, settings: Settings) -> None:
        """Valid parameters take effect at the next tick; a new desired_* replaces a captured goal."""
        old, self.settings = self.settings, settings
        if old is not None and not (_same_array(old.desired_pose, settings.desired_pose)
                                    and _same_array(old.desired_features, settings.desired_features)):
            self.captured_goal = None
        self.supervisor.thresholds = settings.thresholds
        if self.gate is None or self.gate.limits != settings.plausibility:
            self.gate = MeasurementGate(settings.plausibility)
        if self._can_build():
            if self.controller is None or self.controller.config.method != settings.config.method or \
                    (old is not None and old.fallback_to_ibvs != settings.fallback_to_ibvs):
                self._build_controller()
            else:
                self.controller.update_config(settings.config)
                if self.fallback is not None:
                    self.fallback.update_config(settings.config.replace(method='ibvs'))
                self._refresh_goal()
        if self.timer is not None:
            self.destroy_timer(self.timer)
        period = 1.0 / settings.rate_hz
        if settings.tick_on_features:   # a watchdog: no faster than needed to stop within the timeout
            period = max(period, settings.feature_timeout / WATCHDOG_TICKS_PER_TIMEOUT)
        self.timer = self.create_timer(period, self._on_timer)

    def _on_timer(self) -> None:
        """The tick at rate_hz; with tick_on_features only while the features are missing or stale."""
        m = self.measurement
        if self.settings.tick_on_features and m is not None and \
                self._now() - m.stamp <= self.settings.feature_timeout:
            return    # fresh features: their own ticks command the arm
        self.tick()

    def _can_build(self) -> bool:
        """The controller needs the camera, and in joint space the robot model."""
        return self.camera is not None and (self.space == 'camera' or self.robot is not None)

    def _build_controller(self) -> None:
        if not self._can_build():
            return
        config = self.settings.config
        self.controller = make_controller(config, self.camera, self.robot)
        self.fallback = (make_controller(config.replace(method='ibvs'), self.camera, self.robot)
                         if self.settings.fallback_to_ibvs and config.method != 'ibvs' else None)
        self.goal = None
        self._refresh_goal()

    def _refresh_goal(self) -> None:
        """The goal: captured (~/capture_goal), else desired_* parameters, else the scenario's; an
        implausible one is not set (the supervisor reports fault with the reason)."""
        goal, source = (self.captured_goal, 'capture_goal') if self.captured_goal else \
            self._parameter_goal(self.settings)
        self.goal_problem = self._goal_problem(goal, source, self.settings)
        changed = goal is not None and (self.goal is None or not _same_goal(goal, self.goal))
        if changed and not self.goal_problem:
            self.goal = goal
            for controller in (self.controller, self.fallback):
                if controller is not None:
                    controller.set_goal(goal)
            self.gate.reset()

    def _goal_problem(self, goal: Optional[ServoGoal], source: str, settings: Settings) -> str:
        """Why the goal is implausible with these settings and the current camera ('' if it is not, or
        there is no goal)."""
        if goal is None:
            return ''
        return goal_problem(goal.features_px, goal.depths_m, self.camera, settings.config.image_bounds,
                            settings.plausibility, source)

    def _parameter_goal(self, settings: Settings):
        """(goal, the parameter it comes from) of desired_pose / desired_features / the scenario."""
        pose = settings.desired_pose
        source = 'desired_pose' if pose is not None else 'scenario'
        pose = self.scenario_goal_pose if pose is None else pose
        if pose is None:
            return None, source
        in_camera = points_in_frame(pose, self.target_points)
        features = settings.desired_features
        if features is None:
            features = self.camera.project(in_camera, distort=False)
        else:
            source = 'desired_features'
        return ServoGoal(features, in_camera[:, 2], pose), source

    # ------------------------------------------------------------------------------- inputs
    @property
    def camera(self):
        """The intrinsics of the newest valid CameraInfo (None before one arrived)."""
        return self.camera_info.camera

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            changed = self.camera_info.read(msg)
        except MalformedMessage as error:
            self.guard.reject('camera_info', str(error))
            return
        self.camera_frame = self.camera_frame or msg.header.frame_id
        if changed:
            self._build_controller()

    def _on_features(self, msg: PolygonStamped) -> None:
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.feature_timeout)
            points = points_from_polygon(msg, len(self.target_points))
        except MalformedMessage as error:
            self.guard.reject('features', str(error))
            return
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._pair('features', stamp, points)

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.feature_timeout)
            T = transform_from_pose_msg(msg)
        except MalformedMessage as error:
            self.guard.reject('target_pose', str(error))
            return
        self._pair('pose', stamp, T)

    def _pair(self, kind: str, stamp: float, value) -> None:
        """A measurement once the features and the pose of the same image have both arrived, used only
        when it passes the plausibility gates (core.plausibility); a rejected one stops the arm."""
        self._pending[kind] = (stamp, value)
        features, pose = self._pending['features'], self._pending['pose']
        if features is None or pose is None or features[0] != pose[0] or self.camera is None:
            return
        self._pending = {'features': None, 'pose': None}
        problem = self.gate.check(stamp, features[1], pose[1], self.target_points, self.camera,
                                  self.settings.feature_timeout)
        self.rejected['measurement'] = problem
        if problem:
            self.guard.reject('measurement', problem)
        else:
            self.measurement = Measurement(stamp, features[1], pose[1], self._now())
        if self.settings.tick_on_features:
            self.tick()

    def _set_robot(self, model: RobotModel) -> None:
        """The arm's model (chain base_link -> tip_link, the camera at hand_eye on the tip)."""
        hand_eye = self.hand_eye if self.hand_eye is not None else np.eye(4)
        self.robot = model.with_tool(hand_eye)
        self.supervisor.command_size = self.robot.n
        self.joints, self.last_joint_stamp = None, -math.inf
        self._build_controller()

    def _on_robot_description(self, msg: String) -> None:
        try:
            model = RobotModel.from_urdf(msg.data, *self.chain)
        except ConfigError as error:
            self.guard.reject('robot_description', str(error))
            return
        self._set_robot(model)

    def _on_joint_states(self, msg: JointState) -> None:
        """Joint positions in the model's order; a malformed, incomplete or out-of-order message is
        rejected, counted and stops the arm (lost) until a good one arrives."""
        if self.robot is None:
            return
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.joint_state_timeout)
            if not stamp > self.last_joint_stamp:
                raise MalformedMessage(f'joint_states: stamp {stamp:.9f} is not newer than the last '
                                       f'({self.last_joint_stamp:.9f})')
            q = joint_positions_from_msg(msg, self.robot.joint_names)
        except MalformedMessage as error:
            self.guard.reject('joint_states', str(error))
            self.rejected['joint_states'] = str(error)
            return
        self.rejected['joint_states'] = ''
        self.joints, self.last_joint_stamp = (stamp, q), stamp

    def _on_tracker_status(self, msg: DiagnosticStatus) -> None:
        if msg.message != 'lost':
            return
        values = diagnostic_values(msg)
        try:
            stamp = check_stamp(seconds_to_stamp(float(values.get('stamp', 'nan'))), self._now(), math.inf)
        except (ValueError, OverflowError, MalformedMessage) as error:
            self.guard.reject('tracker_status', f'stamp {values.get("stamp")!r}: {error}')
            return
        self.tracker_lost = (stamp, values.get('reason', 'lost'))

    def _on_enable(self, request, response):
        if request.data and not self.enabled and self.controller is not None:
            self.controller.reset()
        self.enabled = bool(request.data)
        self.tick()       # the transition is reported (and a zero command sent when disabling) at once
        response.success, response.message = True, 'enabled' if self.enabled else 'disabled'
        return response

    def _on_capture_goal(self, request, response):
        problem = 'no camera_info yet' if self.camera is None else \
            self.supervisor.data_problem(self._inputs(self._now()))[1]
        if problem:
            response.success, response.message = False, f'no goal captured: {problem}'
            return response
        m = self.measurement
        T_target_camera = invert_transform(m.T_camera_target)
        depths = transform_points(m.T_camera_target, self.target_points)[:, 2]
        self.captured_goal = ServoGoal(m.features_px.copy(), depths, T_target_camera)
        self._refresh_goal()
        if self.goal_problem:
            self.captured_goal, problem = None, self.goal_problem
            self._refresh_goal()
            response.success, response.message = False, f'no goal captured: {problem}'
            return response
        response.success, response.message = True, f'goal captured from the image stamped {m.stamp:.3f}'
        return response

    # ---------------------------------------------------------------------------------- tick
    def _inputs(self, now: float) -> TickInputs:
        """What the supervisor needs of this tick."""
        m = self.measurement
        waiting = ('no camera_info yet' if self.camera is None else
                   'no robot_description yet' if self.space == 'joint' and self.robot is None else
                   'no joint_states yet' if self.space == 'joint' and self.joints is None else
                   'no goal: set scenario or desired_pose, or call ~/capture_goal'
                   if self.goal is None and not self.goal_problem else '')
        lost = ''
        if m is not None and self.tracker_lost is not None and self.tracker_lost[0] > m.stamp:
            lost = self.tracker_lost[1]
        errors = self._errors(m) if m is not None and self.goal is not None else None
        joint_age = None if self.joints is None else now - self.joints[0]
        return TickInputs(self.enabled, self.settings.feature_timeout, waiting, self.goal_problem,
                          None if m is None else now - m.stamp, lost,
                          '; '.join(reason for reason in self.rejected.values() if reason), errors, joint_age,
                          self.settings.joint_state_timeout)

    def tick(self) -> None:
        """One control step: the supervisor decides the state and the command; publish both."""
        clock = self.get_clock().now()
        now = clock.nanoseconds * 1e-9
        self.tick_count += 1
        inputs = self._inputs(now)
        fallback = self._control_law(self.fallback) if self.fallback is not None else None
        previous = self.supervisor.state
        decision = self.supervisor.step(inputs, self._control_law(self.controller), fallback)
        if isinstance(self.controller, RobustSocoController) and \
                (decision.state != ServoState.SERVOING or decision.control_status != 'ok'):
            self.controller.record_stop()     # its latency prediction must know the arm got zero (or IBVS)
        if inputs.errors is not None:
            self.last_errors = inputs.errors
        self._report(decision, decision.state != previous, now, clock.to_msg())

    def _control_law(self, controller):
        """The supervisor's control law: the controller on the newest measurement, in the velocity box."""
        def law():
            m = self.measurement
            if self.space == 'joint':      # the joint limits hold over the time the command is held
                controller.set_joint_delay(self._latency(m))
            elif isinstance(controller, RobustSocoController):
                controller.set_latency(self._latency(m))
            depths = transform_points(m.T_camera_target, self.target_points)[:, 2]
            q = None if self.joints is None else self.joints[1]
            measurement = ServoMeasurement(m.features_px, depths, invert_transform(m.T_camera_target), q)
            out = controller.compute(measurement)
            self.last_solve_time_us = out.solve_time_us
            self.last_rate = math.nan if out.achieved_rate is None else out.achieved_rate
            self.last_twist = out.twist
            if self.space == 'joint':     # the core keeps q̇ in the joint box: this removes its tolerance
                return out.status, out.reason, scale_into_box(out.joint_velocities, self.robot.velocity)
            return out.status, out.reason, limit_twist(out.twist, *self.settings.config.velocity_box())
        return law

    def _latency(self, m: Measurement) -> float:
        """How long after its image the next command starts to act: the measured age of the answered
        features (latency_compensation) plus uncertainty_latency_s, capped at max_latency_s."""
        s = self.settings
        age = self._now() - m.stamp if s.latency_compensation else 0.0
        self.last_latency = min(s.max_latency_s, max(0.0, age) + s.command_latency_s)
        return self.last_latency

    def _errors(self, m: Measurement):
        """(max, rms feature error px, position error m, rotation error deg) against the goal."""
        distances = np.linalg.norm(m.features_px - self.goal.features_px, axis=1)
        position, rotation = pose_errors(invert_transform(m.T_camera_target), self.goal.camera_pose)
        return float(distances.max()), float(np.sqrt(np.mean(distances ** 2))), position, rotation

    def _publish_twist(self, twist: np.ndarray, stamp: Time) -> None:
        """Publish with this stamp (in the tool frame with hand_eye).

        With hand_eye the re-expressed twist is scaled uniformly back into the velocity limits (the
        lever arm adds ω x t to the linear part); the axis mask holds in the camera frame."""
        frame = self.camera_frame
        if self.hand_eye is not None:
            tool_twist = twist_adjoint(self.hand_eye) @ twist
            twist = limit_twist(tool_twist, *self.settings.config.velocity_box(masked=False))
            frame = self.tool_frame
        self.twist_pub.publish(twist_msg(twist, stamp, frame))

    def stop_motion(self) -> None:
        """One exactly zero command (runtime.run sends it on every exit); in joint space only once the
        model, and so the joint count, is known."""
        if self.space == 'camera':
            self._publish_twist(np.zeros(6), self.get_clock().now().to_msg())
        elif self.robot is not None:
            self.joint_pub.publish(Float64MultiArray(data=[0.0] * self.robot.n))

    def _report(self, decision: Decision, changed: bool, now: float, stamp: Time) -> None:
        command = decision.command
        twist_stamp = published = math.nan
        if command.publish:
            if self.space == 'joint':
                if self.robot is not None:   # without a model the joints (and their number) are unknown
                    self.joint_pub.publish(Float64MultiArray(data=[float(v) for v in command.values]))
            else:
                self._publish_twist(command.values, stamp)
            twist_stamp, published = now, self._now()
        state, reason = decision.state, decision.reason
        if changed and state in (ServoState.LOST, ServoState.FAULT):
            self.get_logger().warning(f'{state.value}: {reason}')
        m = self.measurement
        values = {
            'reason': reason, 'method': self.settings.config.method, 'tick': self.tick_count,
            'lambda': self.settings.config.error_reduction_rate, 'alpha': _alpha(self.controller),
            'feature_error_max_px': self.last_errors[0], 'feature_error_rms_px': self.last_errors[1],
            'position_error_m': self.last_errors[2], 'rotation_error_deg': self.last_errors[3],
            'solve_time_us': self.last_solve_time_us, 'control_status': decision.control_status,
            'achieved_lambda': self.last_rate, 'latency_s': self.last_latency, 'space': self.space,
            'camera_twist': ' '.join(f'{v:.6g}' for v in self.last_twist),
            'features_stamp': f'{m.stamp if m and command.publish else math.nan:.9f}',
            'twist_stamp': f'{twist_stamp:.9f}', 'command_published': f'{published:.9f}',
            'features_received': f'{m.received if m else math.nan:.9f}'}
        name = self.get_fully_qualified_name()
        self.status_pub.publish(diagnostic(name, LEVELS[state], state.value, values))
        if changed or now - self.last_diagnostics >= DIAGNOSTICS_PERIOD_S:
            self.last_diagnostics = now
            array = DiagnosticArray(status=[diagnostic(name, LEVELS[state], state.value,
                                                       {**values, **self.guard.summary()})])
            array.header.stamp = self.get_clock().now().to_msg()
            self.diagnostics_pub.publish(array)


def _alpha(controller) -> float:
    alpha = None if controller is None else controller.alpha
    return math.nan if alpha is None else float(alpha)


def _same_goal(a: ServoGoal, b: ServoGoal) -> bool:
    return all(_same_array(x, y) for x, y in ((a.features_px, b.features_px), (a.depths_m, b.depths_m),
                                              (a.camera_pose, b.camera_pose)))


def _same_array(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def main(args=None):
    sys.exit(run(VisualServoControllerNode, args))


if __name__ == '__main__':
    main()
