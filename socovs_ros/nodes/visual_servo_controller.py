"""visual_servo_controller: SOCO / IBVS / PBVS on the tracker's features and target pose (the ROS wiring
of core.session.ServoSession, which holds every rule).

Subscribes `camera/camera_info` (intrinsics), `feature_tracker/features` (PolygonStamped, undistorted
pixels in target order), `feature_tracker/target_pose` (PoseStamped, the target in the camera optical
frame) and `feature_tracker/status`; in joint space also `joint_states` and `robot_description` (or
`robot_description_file`). A timer at `rate_hz` (or every new features message, with
`tick_on_features`) ticks the session and publishes its command: a TwistStamped on `twist_topic`
(reliable; m/s and rad/s in the camera optical frame or, with `hand_eye`, in `tool_frame`; stamped with
the time of the tick's decision), or in joint space a Float64MultiArray on `<joint_controller>/commands`.
`~/status` (DiagnosticStatus, every tick): message = the state (disabled, waiting, servoing, converged,
lost, fault), key-values with the errors, the solve time, the stamp of the features the command answers
(`features_stamp`), when they arrived (`features_received`), the decision's stamp (`twist_stamp`) and when
the command was published (`command_published`). `/diagnostics` (DiagnosticArray, 1 Hz and on every
state change). Services: `~/enable` (SetBool), `~/capture_goal` (Trigger).

Every tick that is not 'servoing' commands an exactly zero command; when disabled, one zero is sent at
the transition and then nothing (so another command source may take over). Every exit sends a zero.
"""
import math
import sys

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.robot import RobotModel
from socovs_ros.core.schema import CONTROLLER
from socovs_ros.core.session import ServoSession
from socovs_ros.core.settings import Settings, build_settings, live_change_problem, pose_parameter
from socovs_ros.core.supervisor import Decision, ServoState
from socovs_ros.nodes.conversions import (DESCRIPTION_QOS, RECORD_QOS, CameraInfoReader, InputGuard,
                                          MalformedMessage, check_stamp, diagnostic, diagnostic_array,
                                          diagnostic_values,
                                          joint_positions_from_msg, points_from_polygon, seconds_to_stamp,
                                          transform_from_pose_msg, twist_msg)
from socovs_ros.nodes.parameters import LiveParameters, declare
from socovs_ros.nodes.runtime import resolve_config_file, run
from socovs_ros.nodes.targets import load_target_points

DIAGNOSTICS_PERIOD_S = 1.0
#: With tick_on_features, the timer checks this many times per feature_timeout that features still come.
WATCHDOG_TICKS_PER_TIMEOUT = 10
#: A forward step of ROS time this large calls the jump callback (the session's own rule is tighter).
CLOCK_JUMP_FORWARD_S = 0.5
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
TRACKER_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


class VisualServoControllerNode(Node):
    NAME = 'visual_servo_controller'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in CONTROLLER if s.read_only])
        self.target_points, scenario_pose = load_target_points(fixed['scenario'], fixed['target_file'])
        self.space, self.tool_frame = fixed['space'], fixed['tool_frame']
        self.chain = (fixed['base_link'], fixed['tip_link'])
        self.camera_info = CameraInfoReader()
        self.camera_frame, self.joint_names_seen = '', ()
        self.timer, self.last_diagnostics = None, -math.inf
        self.session = None
        self.params = LiveParameters(self, [s for s in CONTROLLER if not s.read_only], self._build_settings,
                                     self._apply, live_change_problem)
        self.session = ServoSession(self.params.settings, self.target_points, space=self.space,
                                    scenario_goal_pose=scenario_pose,
                                    hand_eye=pose_parameter(fixed['hand_eye'], 'hand_eye'),
                                    enabled=fixed['start_enabled'])
        self._create_interfaces(fixed)
        self._apply(self.params.settings)
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(seconds=CLOCK_JUMP_FORWARD_S),
                          min_backward=Duration(nanoseconds=-1)),
            post_callback=self._on_clock_jump)

    def _create_interfaces(self, fixed: dict) -> None:
        if self.space == 'joint':
            self.joint_pub = self.create_publisher(Float64MultiArray, f'{fixed["joint_controller"]}/commands',
                                                   COMMAND_QOS)
            self.joint_states = self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                                         RECORD_QOS)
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

    # ------------------------------------------------------------------------------ parameters
    @property
    def settings(self) -> Settings:
        return self.params.settings

    def _build_settings(self, values: dict) -> Settings:
        if values['joint_limits_file']:     # a path, or a name in config/ros2_control
            values = {**values, 'joint_limits_file': str(resolve_config_file(
                values['joint_limits_file'], 'ros2_control', 'joint_limits_file'))}
        settings = build_settings(values, len(self.target_points), self.space)
        return settings if self.session is None else self.session.check(settings)

    def _apply(self, settings: Settings) -> None:
        """Valid parameters take effect at the next tick; the timer follows rate_hz."""
        if self.session is None:
            return
        self.session.apply(settings)
        self._start_timer()

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        settings = self.settings
        period = 1.0 / settings.rate_hz
        if settings.tick_on_features:   # a watchdog: no faster than needed to stop within the timeout
            period = max(period, settings.feature_timeout / WATCHDOG_TICKS_PER_TIMEOUT)
        self.timer = self.create_timer(period, self._on_timer)

    def _on_clock_jump(self, jump) -> None:
        """ROS time jumped back (a timer would wait for the old time to come again) or far forward: tick
        at once (the session stops the arm and says why) and restart the timer in the new time."""
        self.tick()
        self._start_timer()

    def _on_timer(self) -> None:
        """The tick at rate_hz; with tick_on_features only while the features are missing or stale."""
        if self.settings.tick_on_features and self.session.features_fresh(self._now()):
            return    # fresh features: their own ticks command the arm
        self.tick()

    # ---------------------------------------------------------------------------------- inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            changed = self.camera_info.read(msg)
        except MalformedMessage as error:
            self.guard.reject('camera_info', str(error))
            return
        self.camera_frame = self.camera_frame or msg.header.frame_id
        problem = self.session.set_camera(self.camera_info.camera) if changed else ''
        if problem:
            self.guard.reject('camera_info', problem)

    def _on_features(self, msg: PolygonStamped) -> None:
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.feature_timeout)
            points = points_from_polygon(msg, len(self.target_points))
        except MalformedMessage as error:
            self.guard.reject('features', str(error))
            return
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._measured(*self.session.features(stamp, points, self._now()))

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.feature_timeout)
            T = transform_from_pose_msg(msg)
        except MalformedMessage as error:
            self.guard.reject('target_pose', str(error))
            return
        self._measured(*self.session.pose(stamp, T, self._now()))

    def _measured(self, complete: bool, problem: str) -> None:
        if problem:
            self.guard.reject('measurement', problem)
        if complete and self.settings.tick_on_features:
            self.tick()

    def _set_robot(self, model: RobotModel) -> None:
        problem = self.session.set_robot(model, self.joint_names_seen)
        if problem:
            self.guard.reject('robot_description', problem)
            self.tick()       # a model changed while enabled stops the arm at once

    def _on_robot_description(self, msg: String) -> None:
        try:
            model = RobotModel.from_urdf(msg.data, *self.chain)
        except ConfigError as error:
            self.guard.reject('robot_description', str(error))
            return
        self._set_robot(model)

    def _on_joint_states(self, msg: JointState, info: dict) -> None:
        """Joint positions in the model's order; a malformed or implausible message is rejected, counted
        and stops the arm (lost) until a good one arrives."""
        robot = self.session.robot
        if robot is None:
            return
        self.joint_names_seen = tuple(msg.name)
        try:
            stamp = check_stamp(msg.header.stamp, self._now(), self.settings.joint_state_timeout)
            q = joint_positions_from_msg(msg, robot.joint_names)
        except MalformedMessage as error:
            self.session.reject('joint_states', str(error))
            self.guard.reject('joint_states', str(error))
            return
        problem = self.session.joint_positions(stamp, q, self._now(), self.joint_states.get_publisher_count(),
                                               info.get('publication_sequence_number'))
        if problem:
            self.guard.reject('joint_states', problem)

    def _on_tracker_status(self, msg: DiagnosticStatus) -> None:
        if msg.message != 'lost':
            return
        values = diagnostic_values(msg)
        try:
            stamp = check_stamp(seconds_to_stamp(float(values.get('stamp', 'nan'))), self._now(), math.inf)
        except (ValueError, OverflowError, MalformedMessage) as error:
            self.guard.reject('tracker_status', f'stamp {values.get("stamp")!r}: {error}')
            return
        self.session.tracker_lost_at(stamp, values.get('reason', 'lost'))

    def _on_enable(self, request, response):
        self.session.set_enabled(request.data)
        self.tick()       # the transition is reported (and a zero command sent when disabling) at once
        response.success, response.message = True, 'enabled' if request.data else 'disabled'
        return response

    def _on_capture_goal(self, request, response):
        response.success, response.message = self.session.capture_goal(self._now())
        return response

    # ---------------------------------------------------------------------------------- tick
    def tick(self) -> None:
        """One control step: the session decides the state and the command; publish both."""
        clock = self.get_clock().now()
        now = clock.nanoseconds * 1e-9
        decision = self.session.tick(now)
        command = decision.command
        published = self._publish(command.values, clock.to_msg()) if command.publish else None
        self._report(decision, now, published)

    def _publish(self, values, stamp: Time) -> float:
        """Publish a command (joint velocities, or the twist with this stamp); the time it went out."""
        if self.space == 'joint':
            if self.session.robot is None:   # without a model the joints (and their number) are unknown
                return math.nan
            self.joint_pub.publish(Float64MultiArray(data=[float(v) for v in values]))
        else:
            frame = self.tool_frame if self.session.hand_eye is not None else self.camera_frame
            self.twist_pub.publish(twist_msg(values, stamp, frame))
        return self._now()

    def stop_motion(self) -> None:
        """One zero command (every exit sends it: nodes.runtime)."""
        if self.space == 'camera' or self.session.robot is not None:
            size = 6 if self.space == 'camera' else self.session.robot.n
            self._publish(np.zeros(size), self.get_clock().now().to_msg())

    def _report(self, decision: Decision, now: float, published) -> None:
        state, reason, m = decision.state, decision.reason, self.session.measurement
        if self.session.changed and state in (ServoState.LOST, ServoState.FAULT):
            self.get_logger().warning(f'{state.value}: {reason}')
        answered = published is not None
        values = {**self.session.status_values(decision),
                  'features_stamp': f'{m.stamp if m and answered else math.nan:.9f}',
                  'twist_stamp': f'{now if answered else math.nan:.9f}',
                  'command_published': f'{published if answered else math.nan:.9f}',
                  'features_received': f'{m.received if m else math.nan:.9f}'}
        name, level = self.get_fully_qualified_name(), bytes([self.session.level(decision)])
        self.status_pub.publish(diagnostic(name, level, state.value, values))
        if self.session.changed or now - self.last_diagnostics >= DIAGNOSTICS_PERIOD_S or now < \
                self.last_diagnostics:
            self.last_diagnostics = now
            status = diagnostic(name, level, state.value, {**values, **self.guard.summary()}, name)
            self.diagnostics_pub.publish(diagnostic_array(status, self.get_clock().now().to_msg()))


def main(args=None):
    sys.exit(run(VisualServoControllerNode, args))


if __name__ == '__main__':
    main()
