"""mock_camera_robot: exact integration of the commanded twist, timeout, 5-DOF axis, latency; its topics;
the kinematic arm (joint commands, soft limits, twists by damped least squares, robot_description)."""
from contextlib import contextmanager

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, String

from socovs_ros.core.pose import integrate_twist, se3_exp
from socovs_ros.core.scenario import load_scenario
from socovs_ros.nodes import conversions as c
from socovs_ros.core.drive import Drive
from socovs_ros.nodes.mock_camera_robot import (DESCRIPTION_QOS, ArmIntegrator, MockCameraRobotNode,
                                                TwistIntegrator)
from socovs_ros.nodes.runtime import config_dir, resolve_case

TWIST = np.array([0.1, -0.05, 0.2, 0.3, -0.2, 0.5])


def test_integrator_is_exact_for_piecewise_constant_commands():
    robot = TwistIntegrator(np.eye(4), 0.0)
    robot.timeout = 1.0
    other = np.array([-0.2, 0.1, 0.0, 0.0, 0.4, -0.1])
    robot.command(TWIST, 0.0)
    robot.advance(0.13)
    robot.command(other, 0.3)          # arrives later than the last advance
    pose = robot.advance(0.75)
    expected = np.eye(4) @ se3_exp(TWIST * 0.3) @ se3_exp(other * 0.45)
    np.testing.assert_allclose(pose, expected, atol=1e-12)


def test_integrator_stops_after_the_command_timeout_and_delays_by_the_latency():
    robot = TwistIntegrator(np.eye(4), 0.0)
    robot.timeout, robot.latency = 0.1, 0.05
    robot.command(TWIST, 0.0)
    pose = robot.advance(2.0)          # moves during [0.05, 0.15] only
    np.testing.assert_allclose(pose, integrate_twist(np.eye(4), TWIST, 0.1), atol=1e-12)
    assert not np.any(robot.active_twist())


def test_integrator_ignores_the_axis_of_a_5_dof_arm():
    robot = TwistIntegrator(np.eye(4), 0.0)
    robot.timeout, robot.ignored = 1.0, 4
    robot.command(TWIST, 0.0)
    pose = robot.advance(0.5)
    held = TWIST.copy()
    held[4] = 0.0
    np.testing.assert_allclose(pose, integrate_twist(np.eye(4), held, 0.5), atol=1e-12)


@contextmanager
def running_mock(context, scenario: str):
    """A MockCameraRobotNode on `scenario` at 50 fps and a probe node on one executor in a private domain:
    yields (node, probe, spin(seconds))."""
    node = MockCameraRobotNode(context=context, parameter_overrides=[
        Parameter('scenario', value=scenario), Parameter('fps', value=50.0)])
    probe = rclpy.create_node('probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)

    def spin(seconds):
        end = probe.get_clock().now().nanoseconds * 1e-9 + seconds
        while probe.get_clock().now().nanoseconds * 1e-9 < end:
            executor.spin_once(timeout_sec=0.01)

    try:
        yield node, probe, spin
    finally:
        executor.shutdown()
        node.destroy_node()
        probe.destroy_node()


@pytest.fixture
def mock(ros_contexts):
    with running_mock(ros_contexts(), 'case1_general') as (node, probe, spin):
        received = {'image': [], 'info': [], 'pose': []}
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        probe.create_subscription(Image, 'camera/image_raw', received['image'].append,
                                  qos_profile_sensor_data)
        probe.create_subscription(CameraInfo, 'camera/camera_info', received['info'].append,
                                  qos_profile_sensor_data)
        probe.create_subscription(PoseStamped, 'mock_camera_robot/camera_pose', received['pose'].append,
                                  reliable)
        twist_pub = probe.create_publisher(TwistStamped, 'servo_node/delta_twist_cmds', reliable)
        yield node, twist_pub, received, spin


def test_mock_publishes_image_camera_info_and_true_pose_with_one_stamp(mock):
    node, _, received, spin = mock
    spin(0.5)
    assert received['image'] and received['info'] and received['pose']
    image = c.image_from_msg(received['image'][-1])
    assert image.shape == (512, 512) and received['image'][-1].encoding == 'mono8'
    assert c.camera_from_msg(received['info'][-1]) == node.scenario.controller_camera
    np.testing.assert_allclose(c.transform_from_pose_msg(received['pose'][0]), node.scenario.initial_pose,
                               atol=1e-9)
    image_stamps = {c.stamp_to_seconds(m.header.stamp) for m in received['image']}
    pose_stamps = {c.stamp_to_seconds(m.header.stamp) for m in received['pose']}
    assert len(image_stamps & pose_stamps) >= len(image_stamps) - 1
    assert received['pose'][0].header.frame_id == 'target'
    assert received['image'][0].header.frame_id == 'camera_optical_frame'
    assert image.min() < 100 < image.max()    # dark dots on a light background


def test_mock_moves_with_the_twist_and_stops_after_the_timeout(mock):
    node, twist_pub, received, spin = mock
    spin(0.2)
    start = node.robot.pose.copy()
    twist_pub.publish(c.twist_msg(TWIST, node.get_clock().now().to_msg(), 'camera_optical_frame'))
    spin(0.5)
    moved = node.robot.pose
    # exactly 0.1 s (command_timeout) of motion, whatever the frame rate
    np.testing.assert_allclose(moved, integrate_twist(start, TWIST, 0.1), atol=1e-9)
    bad = c.twist_msg(TWIST, node.get_clock().now().to_msg(), 'camera_optical_frame')
    bad.twist.linear.x = float('nan')
    twist_pub.publish(bad)
    spin(0.2)
    np.testing.assert_allclose(node.robot.pose, moved, atol=1e-12)
    assert node.guard.counts['twist'] == 1


# ------------------------------------------------------------------------------- the kinematic arm
A255_CASE = 'a255_exp3_rot60'


def a255_arm():
    return load_scenario(resolve_case(A255_CASE)).robot


def test_arm_integrates_joint_velocities_exactly_and_stops_after_the_timeout():
    arm = a255_arm()
    robot = ArmIntegrator(arm.model, np.linalg.inv(arm.T_base_target), arm.initial_joints, 0.0)
    robot.timeout = 0.5
    first, second = np.array([0.1, -0.05, 0.2, 0.0, 0.3]), np.array([-0.2, 0.0, 0.0, 0.1, 0.0])
    robot.command_joints(first, 0.0)
    robot.advance(0.1)
    robot.command_joints(second, 0.3)
    robot.advance(2.0)                 # the second is held for the 0.5 s timeout, then zero
    np.testing.assert_allclose(robot.q, arm.initial_joints + first * 0.3 + second * 0.5, atol=1e-12)
    np.testing.assert_allclose(robot.pose, arm.camera_pose(robot.q), atol=1e-12)
    assert not np.any(robot.qdot)


def test_arm_drives_lag_and_saturate_as_integrated_numerically_and_brake_after_the_timeout():
    """With a 50 ms velocity loop saturating at 2 rad/s² the executed motion of a held command (and of the
    zero after the timeout) is the ODE dv/dt = clip((u - v)/τ, ±2) integrated by scipy."""
    from scipy.integrate import solve_ivp
    arm = a255_arm()
    robot = ArmIntegrator(arm.model, np.linalg.inv(arm.T_base_target), arm.initial_joints, 0.0)
    robot.timeout, robot.drive = 0.4, Drive(0.05, (2.0,) * 5)
    command = np.array([0.3, -0.2, 0.1, 0.0, 0.5])
    robot.command_joints(command, 0.0)
    robot.advance(0.25)
    robot.advance(1.0)

    def rate(t, y):
        u = command if t < 0.4 else np.zeros(5)
        return np.concatenate((np.clip((u - y[:5]) / 0.05, -2.0, 2.0), y[:5]))
    reference = solve_ivp(rate, (0.0, 1.0), np.zeros(10), rtol=1e-10, atol=1e-12, max_step=1e-3).y[:, -1]
    np.testing.assert_allclose(robot.q - arm.initial_joints, reference[5:], atol=1e-6)
    np.testing.assert_allclose(robot.qdot, reference[:5], atol=1e-6)
    assert np.abs(robot.qdot).max() < 1e-4          # braked (almost) to rest 0.6 s after the timeout


def test_arm_stops_a_joint_at_its_limit_and_moves_the_others():
    arm = a255_arm()
    robot = ArmIntegrator(arm.model, np.linalg.inv(arm.T_base_target), arm.initial_joints, 0.0)
    robot.timeout = 10.0
    robot.command_joints([0.0, 1.0, 0.0, 0.0, 0.1], 0.0)   # the shoulder runs into its upper limit
    robot.advance(3.0)
    assert robot.q[1] == arm.model.upper[1]
    assert robot.q[4] == pytest.approx(arm.initial_joints[4] + 0.3, abs=1e-12)
    robot.advance(3.1)                                        # still commanded: the shoulder is held
    assert robot.q[1] == arm.model.upper[1] and robot.qdot[1] == 0.0 and robot.qdot[4] == 0.1


def test_arm_executes_a_twist_by_damped_least_squares():
    """A camera twist the arm can make, held for 0.2 s, moves the camera as the twist does."""
    arm = a255_arm()
    robot = ArmIntegrator(arm.model, np.linalg.inv(arm.T_base_target), arm.initial_joints, 0.0)
    robot.timeout = 1.0
    start = robot.pose
    _, J = arm.model.camera_jacobian(arm.initial_joints)
    twist = J @ np.array([0.02, -0.01, 0.03, 0.01, 0.05])
    robot.command(twist, 0.0)
    moved = robot.advance(0.2)
    np.testing.assert_allclose(moved[:3, 3], integrate_twist(start, twist, 0.2)[:3, 3], atol=2e-5)


@pytest.fixture
def arm_mock(ros_contexts):
    with running_mock(ros_contexts(), A255_CASE) as (node, probe, spin):
        states = []
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        probe.create_subscription(JointState, 'joint_states', states.append, reliable)
        commands = probe.create_publisher(Float64MultiArray, 'forward_velocity_controller/commands', reliable)
        description = probe.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
        yield node, states, commands, description, spin


def test_arm_mock_publishes_joint_states_and_follows_joint_velocity_commands(arm_mock):
    node, states, commands, _, spin = arm_mock
    spin(0.3)
    assert states and list(states[-1].name) == ['waist', 'shoulder', 'elbow', 'wrist_pitch', 'tool_roll']
    start = np.array(states[-1].position)
    np.testing.assert_allclose(start, node.scenario.robot.initial_joints, atol=1e-12)
    qdot = [0.1, -0.05, 0.05, 0.0, 0.2]
    commands.publish(Float64MultiArray(data=qdot))
    spin(0.5)
    # held for exactly command_timeout (0.1 s), then zero
    np.testing.assert_allclose(node.robot.q, start + np.array(qdot) * 0.1, atol=1e-9)
    np.testing.assert_allclose(np.array(states[-1].position), node.robot.q, atol=1e-12)
    for bad in ([0.1, 0.2], [0.1, float('nan'), 0.0, 0.0, 0.0]):
        commands.publish(Float64MultiArray(data=bad))
    spin(0.3)
    assert node.guard.counts['joint_command'] == 2
    np.testing.assert_allclose(node.robot.q, start + np.array(qdot) * 0.1, atol=1e-9)


def test_arm_mock_takes_its_model_from_robot_description(arm_mock):
    node, _, _, description, spin = arm_mock
    urdf = (config_dir() / 'robots' / 'crs_a255.urdf').read_text()
    narrow = urdf.replace('lower="-3.0543" upper="3.0543"', 'lower="-0.5" upper="0.5"')
    description.publish(String(data=narrow))
    spin(0.3)
    assert node.robot.robot.upper[0] == 0.5                      # the new waist range is in use
    description.publish(String(data='<robot name="x"><link name="a"/></robot>'))
    spin(0.3)
    assert node.guard.counts['robot_description'] == 1           # the broken one was refused
    assert node.robot.robot.upper[0] == 0.5
