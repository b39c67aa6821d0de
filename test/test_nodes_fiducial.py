"""feature_tracker with a fiducial marker target: rendered marker images and CameraInfo in, the 4
corners (target order, undistorted px) and the tag's pose out; other markers ignored."""
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import theta_u, transform, transform_from_xyz_rpy_deg
from socovs_ros.nodes import conversions as c
from socovs_ros.nodes.feature_tracker import FeatureTrackerNode
from socovs_ros.vision.fiducial import FiducialTarget
from socovs_ros.vision.fiducial_tracker import FiducialTracker
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.target import load_target

MARKER_FILE = Path(__file__).resolve().parents[1] / 'config' / 'targets' / 'apriltag_36h11_8.yaml'
TAG = load_target(MARKER_FILE)
CAMERA = PinholeCamera(640, 480, 800.0, 800.0, 319.5, 239.5, distortion=(-0.2, 0.05, 0.0, 0.0, 0.0))
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: T_camera_target of the first frame: 0.3 m in front, tilted 25 deg and turned 15 deg
START = transform(np.diag([1.0, -1.0, -1.0]), [0.02, -0.01, 0.3]) @ \
    transform_from_xyz_rpy_deg([0, 0, 0], [25.0, -10.0, 15.0])


class Harness:
    def __init__(self, context):
        self.node = FeatureTrackerNode(context=context, parameter_overrides=[
            Parameter('target_file', value=str(MARKER_FILE))])
        self.probe = rclpy.create_node('probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        for node in (self.node, self.probe):
            self.executor.add_node(node)
        self.image_pub = self.probe.create_publisher(Image, 'camera/image_raw', RELIABLE)
        self.info_pub = self.probe.create_publisher(CameraInfo, 'camera/camera_info', RELIABLE)
        self.features, self.poses, self.statuses = [], [], []
        sub = self.probe.create_subscription
        subs = [sub(PolygonStamped, 'feature_tracker/features', self.features.append, RELIABLE),
                sub(PoseStamped, 'feature_tracker/target_pose', self.poses.append, RELIABLE),
                sub(DiagnosticStatus, 'feature_tracker/status', self.statuses.append, RELIABLE)]
        for _ in range(1000):
            if self.image_pub.get_subscription_count() and self.info_pub.get_subscription_count() and \
                    all(s.get_publisher_count() for s in subs):
                break
            self.executor.spin_once(timeout_sec=0.01)

    def send(self, image: np.ndarray) -> Header:
        now = self.probe.get_clock().now().nanoseconds * 1e-9
        header = Header(stamp=c.seconds_to_stamp(now), frame_id='camera_optical_frame')
        self.info_pub.publish(c.camera_to_msg(CAMERA, header))
        count = len(self.statuses)
        self.image_pub.publish(c.image_to_msg(image, header))
        for _ in range(1000):     # generous: the machine is shared
            self.executor.spin_once(timeout_sec=0.01)
            if len(self.statuses) > count:
                break
        self.executor.spin_once(timeout_sec=0.05)
        return header

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def harness(ros_contexts):
    h = Harness(ros_contexts())
    yield h
    h.close()


def test_the_node_publishes_the_marker_corners_and_pose(harness):
    assert isinstance(harness.node.target, FiducialTarget)
    other = FiducialTarget('apriltag_36h11', 3, 0.053)
    poses = [START, START @ transform_from_xyz_rpy_deg([0.004, -0.002, 0.01], [2.0, -3.0, 5.0])]
    for k, T in enumerate(poses):
        rendered = render_target(CAMERA, TAG, T)
        beside = render_target(CAMERA, other, START @ transform_from_xyz_rpy_deg([-0.09, 0, 0], [0, 0, 0]))
        header = harness.send(np.minimum(rendered.image, beside.image))
        status = harness.statuses[-1]
        assert status.message == 'ok', c.diagnostic_values(status)
        assert isinstance(harness.node.tracker, FiducialTracker)
        assert len(harness.features) == k + 1 and len(harness.poses) == k + 1
        assert harness.features[-1].header.stamp == header.stamp
        corners = c.points_from_polygon(harness.features[-1], 4)
        assert np.abs(corners - rendered.centres_undistorted_px).max() < 0.1
        pose = c.transform_from_pose_msg(harness.poses[-1])
        assert np.linalg.norm(pose[:3, 3] - T[:3, 3]) < 1e-3
        assert np.degrees(np.linalg.norm(theta_u(pose[:3, :3].T @ T[:3, :3]))) < 0.1
    assert c.diagnostic_values(harness.statuses[-1])['prior'] == 'previous_frame'


def test_without_its_marker_the_node_reports_lost_and_publishes_nothing(harness):
    other = FiducialTarget('apriltag_36h11', 3, 0.053)
    harness.send(render_target(CAMERA, other, START).image)
    status = c.diagnostic_values(harness.statuses[-1])
    assert harness.statuses[-1].message == 'lost' and 'not found' in status['reason']
    assert not harness.features and not harness.poses
