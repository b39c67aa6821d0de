"""mock_camera_robot: exact integration of the commanded twist, timeout, 5-DOF axis, latency; its topics."""
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from socovs_ros.core.pose import integrate_twist, se3_exp
from socovs_ros.nodes import conversions as c
from socovs_ros.nodes.mock_camera_robot import MockCameraRobotNode, TwistIntegrator
from socovs_ros.tools.demo import private_domain_id, release_domain_id, ros_environment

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


@pytest.fixture
def mock(monkeypatch):
    domain = private_domain_id()
    for key, value in ros_environment(domain).items():
        monkeypatch.setenv(key, value)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = MockCameraRobotNode(context=context, parameter_overrides=[
        Parameter('scenario', value='case1_general'), Parameter('fps', value=50.0)])
    probe = rclpy.create_node('probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    received = {'image': [], 'info': [], 'pose': []}
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    probe.create_subscription(Image, 'camera/image_raw', received['image'].append, qos_profile_sensor_data)
    probe.create_subscription(CameraInfo, 'camera/camera_info', received['info'].append,
                              qos_profile_sensor_data)
    probe.create_subscription(PoseStamped, 'mock_camera_robot/camera_pose', received['pose'].append, reliable)
    twist_pub = probe.create_publisher(TwistStamped, 'servo_node/delta_twist_cmds', reliable)

    def spin(seconds):
        end = probe.get_clock().now().nanoseconds * 1e-9 + seconds
        while probe.get_clock().now().nanoseconds * 1e-9 < end:
            executor.spin_once(timeout_sec=0.01)

    yield node, twist_pub, received, spin
    executor.shutdown()
    node.destroy_node()
    probe.destroy_node()
    rclpy.try_shutdown(context=context)
    release_domain_id(domain)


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
