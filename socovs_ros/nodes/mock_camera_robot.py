"""mock_camera_robot: a stand-in for the CRS-A255 arm with its eye-in-hand camera.

Starts at the scenario's initial pose, executes the camera-frame twists received on `twist_topic`
(geometry_msgs/TwistStamped, m/s and rad/s) by exact rigid-body integration of each piecewise-constant
command (core.pose.integrate_twist), stops when no command arrived for `command_timeout`, can drop one
twist axis like a 5-DOF arm (`ignored_axis`) and delay every command (`command_latency`). At `fps` it
renders the target with the true camera and publishes `camera/image_raw` (mono8), `camera/camera_info`
(the scenario's controller_camera: what calibration says) and `~/camera_pose` (PoseStamped, the true
camera pose in `target_frame`), all three with the same stamp.

A kinematic arm when the scenario has a `robot:` section (config/cases/a255_*.yaml): the camera is the
arm's tool (the section's hand-eye), its model the section's URDF, or `robot_description_file`, or a
URDF string on the `robot_description` topic (std_msgs/String, transient-local, as robot_state_publisher
publishes it; same joints required). It publishes sensor_msgs/JointState on `joint_states` with every
frame, and takes joint velocities as std_msgs/Float64MultiArray on `<joint_controller>/commands` (the
ros2_control JointGroupVelocityController contract: one value per joint in the model's order, held
until the next, zero after `command_timeout`; a message of the wrong length or with NaN is rejected
and counted). A joint that reaches its position limit stops there (a controller's soft limit). The
TwistStamped is still accepted: executed by damped least squares (core.robot), scaled into the joint
speed box, re-evaluated every ARM_STEP seconds as the arm moves (as MoveIt Servo would).
The joints' drives lag and saturate as core.drive models them (`time_constant_s`; the max_acceleration
of `joint_limits_file`, a ros2_control joint_limits YAML): the executed velocity follows the held command,
and keeps decaying after a timeout; joint_states carries it. 0 and '': executed at once.
"""
import sys
from collections import deque

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, Header, String

from socovs_ros.core.drive import Drive
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.joint_limits import acceleration_vector, load_joint_accelerations
from socovs_ros.core.pose import integrate_twist, invert_transform
from socovs_ros.core.robot import RobotModel, damped_least_squares, scale_into_box
from socovs_ros.core.servo import AXIS_NAMES
from socovs_ros.nodes.conversions import (DESCRIPTION_QOS, RECORD_QOS, InputGuard, MalformedMessage,
                                          camera_to_msg, image_to_msg, pose_msg_from_transform,
                                          twist_from_msg)
from socovs_ros.core.schema import MOCK
from socovs_ros.nodes.parameters import LiveParameters, declare
from socovs_ros.nodes.runtime import resolve_config_file, run
from socovs_ros.nodes.targets import dot_target
from socovs_ros.vision.renderer import RenderOptions, render_target

COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: a twist command on the arm is re-evaluated (damped least squares at the current q) this often, s
ARM_STEP = 0.002


class TwistIntegrator:
    """Exact motion under piecewise-constant camera twists, each held until the next or a timeout."""

    def __init__(self, T_target_camera: np.ndarray, start_time: float):
        self.pose = np.array(T_target_camera, dtype=float)
        self.time = start_time
        self.twist = np.zeros(6)
        self.twist_since = -np.inf
        self.pending = deque()          # (time it takes effect, twist)
        self.timeout, self.latency, self.ignored = 0.1, 0.0, None

    def command(self, twist: np.ndarray, received: float) -> None:
        twist = np.array(twist, dtype=float)
        if self.ignored is not None:
            twist[self.ignored] = 0.0
        self.pending.append((received + self.latency, twist))

    def active_twist(self) -> np.ndarray:
        """The twist moving the camera at `self.time` (zero after the timeout)."""
        return self.twist if self.time <= self.twist_since + self.timeout else np.zeros(6)

    def advance(self, now: float) -> np.ndarray:
        """Move the camera to time `now`; the new T_target_camera."""
        while self.pending and self.pending[0][0] <= now:
            start, twist = self.pending.popleft()
            self._hold_until(max(start, self.time))
            self.twist, self.twist_since = twist, max(start, self.time)
        self._hold_until(now)
        return self.pose

    def _hold_until(self, t: float) -> None:
        moving_until = min(t, self.twist_since + self.timeout)
        if moving_until > self.time:
            self.pose = integrate_twist(self.pose, self.twist, moving_until - self.time)
        self.time = max(self.time, t)


class ArmIntegrator:
    """A kinematic arm under piecewise-constant joint velocities or camera twists, each held until the
    next command or the timeout; joints stop at their position limits.

    `robot`'s tool is the camera, T_target_base places the arm. Joint velocities are integrated exactly
    through the drives (`drive`, core.drive: the command is the velocity loop's input); a twist goes
    through damped least squares at the current joints every ARM_STEP (scaled into the speed box).
    """

    def __init__(self, robot: RobotModel, T_target_base: np.ndarray, q0, start_time: float):
        self.robot, self.T_target_base = robot, np.array(T_target_base, dtype=float)
        self.q = np.array(q0, dtype=float)
        self.qdot = np.zeros(robot.n)          # the executed joint velocity (the drives' state)
        self.drive = Drive()
        self.time = start_time
        self.command_value, self.is_twist, self.since = np.zeros(robot.n), False, -np.inf
        self.pending = deque()                 # (time it takes effect, value, is_twist)
        self.timeout, self.latency = 0.1, 0.0

    @property
    def pose(self) -> np.ndarray:
        """T_target_camera now."""
        return self.T_target_base @ self.robot.forward(self.q)

    def command_joints(self, qdot, received: float) -> None:
        self.pending.append((received + self.latency, np.array(qdot, dtype=float), False))

    def command(self, twist, received: float) -> None:
        """A camera twist (TwistIntegrator's interface)."""
        self.pending.append((received + self.latency, np.array(twist, dtype=float), True))

    def advance(self, now: float) -> np.ndarray:
        """Move the arm to time `now`; the new T_target_camera."""
        while self.pending and self.pending[0][0] <= now:
            start, value, is_twist = self.pending.popleft()
            self._hold_until(max(start, self.time))
            self.command_value, self.is_twist, self.since = value, is_twist, max(start, self.time)
        self._hold_until(now)
        return self.pose

    def _hold_until(self, t: float) -> None:
        moving_until = min(t, self.since + self.timeout)
        while moving_until > self.time:
            step = moving_until - self.time
            if self.is_twist:
                step = min(step, ARM_STEP)
                J = self.robot.camera_jacobian(self.q, pose=False)[1]
                qdot = scale_into_box(damped_least_squares(J, self.command_value), self.robot.velocity)
            else:
                qdot = self.command_value
            self._move(qdot, step)
        if t > self.time and not self.drive.ideal:     # after the timeout: the drives brake to zero
            self._move(np.zeros(self.robot.n), t - self.time)
        self.time = max(self.time, t)
        if t > moving_until and self.drive.ideal:
            self.qdot = np.zeros(self.robot.n)

    def _move(self, command: np.ndarray, step: float) -> None:
        """The drives under the held command for `step` s, each joint stopped at its limit (and held
        there while commanded outwards)."""
        if self.drive.ideal:
            qdot, target = command, self.q + command * step
        else:
            qdot, moved = self.drive.step(self.qdot.tolist(), command.tolist(), step)
            qdot, target = np.array(qdot), self.q + np.array(moved)
        self.q = np.clip(target, self.robot.lower, self.robot.upper)
        self.qdot = np.where(target == self.q, qdot, 0.0)
        self.time += step


class MockCameraRobotNode(Node):
    NAME = 'mock_camera_robot'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in MOCK if s.read_only])
        if not fixed['scenario']:
            raise ConfigError('scenario: required (a scenario file or a case name such as case1_general)')
        self.target, self.scenario = dot_target(fixed['scenario'], '')
        self.camera_frame, self.target_frame = fixed['camera_frame'], fixed['target_frame']
        self.start_ns = self.get_clock().now().nanoseconds
        self.arm = self.scenario.robot
        if self.arm is None:
            self.robot = TwistIntegrator(self.scenario.initial_pose, self._now())
        else:
            self._start_arm(fixed)
        self.image_pub = self.create_publisher(Image, 'camera/image_raw', qos_profile_sensor_data)
        self.info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        self.pose_pub = self.create_publisher(PoseStamped, '~/camera_pose', RECORD_QOS)
        self.create_subscription(TwistStamped, fixed['twist_topic'], self._on_twist, COMMAND_QOS)
        self.timer = None
        self.params = LiveParameters(self, [s for s in MOCK if not s.read_only], dict, self._apply)
        self._apply(self.params.settings)

    def _start_arm(self, fixed: dict) -> None:
        """The arm of the scenario's robot section: its model, joint_states, the joint command topic."""
        model = self.arm.model
        if fixed['robot_description_file']:
            model = self._model_from(fixed['robot_description_file'])
        self.robot = ArmIntegrator(model, invert_transform(self.arm.T_base_target), self.arm.initial_joints,
                                   self._now())
        name = fixed['joint_limits_file']
        limits = load_joint_accelerations(resolve_config_file(name, 'ros2_control', 'joint_limits_file')) \
            if name else ()
        self.saturation = tuple(acceleration_vector(limits, model.joint_names)) if limits else ()
        self.joint_pub = self.create_publisher(JointState, 'joint_states', RECORD_QOS)
        self.create_subscription(Float64MultiArray, f'{fixed["joint_controller"]}/commands',
                                 self._on_joint_command, COMMAND_QOS)
        self.create_subscription(String, 'robot_description', self._on_description, DESCRIPTION_QOS)

    def _model_from(self, urdf: str) -> RobotModel:
        """A URDF (file or text) on the scenario's chain and hand-eye; the same joints as the scenario's."""
        model = RobotModel.from_urdf(urdf, self.arm.base_link, self.arm.tip_link).with_tool(self.arm.hand_eye)
        if model.joint_names != self.arm.model.joint_names:
            raise ConfigError(f'robot model: joints {", ".join(model.joint_names)} are not the scenario\'s '
                              f'({", ".join(self.arm.model.joint_names)})')
        return model

    def _on_joint_command(self, msg: Float64MultiArray) -> None:
        values = np.array(msg.data, dtype=float)
        n = self.robot.robot.n
        if values.shape != (n,) or not np.all(np.isfinite(values)):
            self.guard.reject('joint_command', f'expected {n} finite joint velocities '
                              f'({", ".join(self.robot.robot.joint_names)}), got {values.tolist()}')
            return
        now = self._now()
        self.robot.advance(now)
        self.robot.command_joints(values, now)

    def _on_description(self, msg: String) -> None:
        try:
            model = self._model_from(msg.data)
        except ConfigError as error:
            self.guard.reject('robot_description', str(error))
            return
        self.robot.advance(self._now())
        self.robot.robot = model

    def _now(self) -> float:
        """Seconds since start-up (epoch seconds in a double would round to 0.2 µs)."""
        return (self.get_clock().now().nanoseconds - self.start_ns) * 1e-9

    def _apply(self, values: dict) -> None:
        self.robot.timeout, self.robot.latency = values['command_timeout'], values['command_latency']
        if self.arm is not None:
            self.robot.advance(self._now())
            self.robot.drive = Drive(values['time_constant_s'], self.saturation)
        self.robot.ignored = AXIS_NAMES.index(values['ignored_axis']) if values['ignored_axis'] else None
        self.render_options = RenderOptions(noise_sigma=values['noise_sigma'])
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / values['fps'], self.publish_frame)

    def _on_twist(self, msg: TwistStamped) -> None:
        try:
            twist = twist_from_msg(msg)
        except MalformedMessage as error:
            self.guard.reject('twist', str(error))
            return
        now = self._now()
        self.robot.advance(now)
        self.robot.command(twist, now)

    def publish_frame(self) -> None:
        """Render the target at the current pose; publish image, camera_info and pose with one stamp."""
        T_target_camera = self.robot.advance(self._now())
        rendered = render_target(self.scenario.camera, self.target, invert_transform(T_target_camera),
                                 self.render_options)
        image = image_to_msg(rendered.image, Header(frame_id=self.camera_frame), 'mono8')
        image.header.stamp = self.get_clock().now().to_msg()    # the image leaves the camera now
        header = image.header
        if self.arm is not None:
            arm = self.robot
            self.joint_pub.publish(JointState(header=Header(stamp=header.stamp),
                                              name=list(arm.robot.joint_names), position=arm.q.tolist(),
                                              velocity=arm.qdot.tolist()))
        self.image_pub.publish(image)
        self.info_pub.publish(camera_to_msg(self.scenario.controller_camera, header))
        self.pose_pub.publish(pose_msg_from_transform(T_target_camera, Header(stamp=header.stamp,
                                                                              frame_id=self.target_frame)))


def main(args=None):
    sys.exit(run(MockCameraRobotNode, args))


if __name__ == '__main__':
    main()
