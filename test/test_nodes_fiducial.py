"""feature_tracker with a fiducial marker target: rendered marker images and CameraInfo in, the 4
corners (target order, undistorted px) and the tag's pose out; other markers ignored."""
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Header

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import theta_u, transform, transform_from_xyz_rpy_deg
from socovs_ros.nodes import conversions as c
from socovs_ros.vision.fiducial import FiducialTarget
from socovs_ros.vision.fiducial_tracker import FiducialTracker
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.target import load_target
from test_nodes_tracker import TrackerHarness

MARKER_FILE = Path(__file__).resolve().parents[1] / 'config' / 'targets' / 'apriltag_36h11_8.yaml'
TAG = load_target(MARKER_FILE)
CAMERA = PinholeCamera(640, 480, 800.0, 800.0, 319.5, 239.5, distortion=(-0.2, 0.05, 0.0, 0.0, 0.0))
#: T_camera_target of the first frame: 0.3 m in front, tilted 25 deg and turned 15 deg
START = transform(np.diag([1.0, -1.0, -1.0]), [0.02, -0.01, 0.3]) @ \
    transform_from_xyz_rpy_deg([0, 0, 0], [25.0, -10.0, 15.0])


def send(h: TrackerHarness, image: np.ndarray) -> Header:
    """CameraInfo and one image with the same header; the answer awaited (TrackerHarness.send)."""
    header = h.header()
    h.send(image_msg=c.image_to_msg(image, header), info_msg=c.camera_to_msg(CAMERA, header))
    return header


@pytest.fixture
def harness(ros_contexts):
    h = TrackerHarness(ros_contexts(), None, [Parameter('target_file', value=str(MARKER_FILE))])
    yield h
    h.close()


def test_the_node_publishes_the_marker_corners_and_pose(harness):
    assert isinstance(harness.node.target, FiducialTarget)
    other = FiducialTarget('apriltag_36h11', 3, 0.053)
    poses = [START, START @ transform_from_xyz_rpy_deg([0.004, -0.002, 0.01], [2.0, -3.0, 5.0])]
    for k, T in enumerate(poses):
        rendered = render_target(CAMERA, TAG, T)
        beside = render_target(CAMERA, other, START @ transform_from_xyz_rpy_deg([-0.09, 0, 0], [0, 0, 0]))
        header = send(harness, np.minimum(rendered.image, beside.image))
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
    send(harness, render_target(CAMERA, other, START).image)
    status = c.diagnostic_values(harness.statuses[-1])
    assert harness.statuses[-1].message == 'lost' and 'not found' in status['reason']
    assert not harness.features and not harness.poses
