"""Camera calibration files (ROS camera_calibration YAML) and CameraInfo fields -> PinholeCamera."""
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_from_xyz_rpy_deg, transform_points
from socovs_ros.nodes.conversions import CameraInfoReader, camera_to_msg
from socovs_ros.core.camera import check_image_bounds
from socovs_ros.vision.camera_info import camera_from_calibration, load_camera_info, undistort_points
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.target import load_target
from socovs_ros.vision.tracker import DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_shipped_camera_info_is_the_papers_firefly():
    camera = load_camera_info(CONFIG / 'camera_info' / 'firefly_mv.yaml')
    assert (camera.width, camera.height) == (640, 480)
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == (1395.92, 1397.88, 296.54, 266.04)
    assert not camera.has_distortion


def test_camera_from_calibration_as_in_a_camera_info_message():
    camera = camera_from_calibration(640, 480, [500, 0, 320, 0, 510, 240, 0, 0, 1], [-0.1, 0.01, 0, 0, 0])
    assert camera.distortion == (-0.1, 0.01, 0.0, 0.0, 0.0) and camera.fy == 510.0
    with pytest.raises(ConfigError, match='distortion_model'):
        camera_from_calibration(640, 480, [500, 0, 320, 0, 510, 240, 0, 0, 1], [0] * 8, 'fisheye')


CAMERA_YAML = """image_width: 640
image_height: 480
camera_name: test
camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
"""


@pytest.mark.parametrize('change, field', [
    (('image_width: 640', ''), 'image_width: missing'),
    (('image_height: 480', 'image_height: 48.5'), 'image_height'),
    (('data: [500, 0, 320, 0, 500, 240, 0, 0, 1]', 'data: [500, 0, 320]'), 'camera_matrix'),
    (('rows: 3, cols: 3, data: [500', 'rows: 2, cols: 3, data: [500'), 'camera_matrix'),
    (('data: [500, 0, 320, 0, 500, 240, 0, 0, 1]', 'data: [-500, 0, 320, 0, 500, 240, 0, 0, 1]'), 'fx'),
    (('plumb_bob', 'fisheye'), 'distortion_model'),
    (('plumb_bob', 'equidistant'), 'expected 4 equidistant values, got 5'),
    (('data: [0, 0, 0, 0, 0]', 'data: [0, 0, 0]'), 'distortion_coefficients'),
    (('camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}', 'camera_matrix: 5'),
     'camera_matrix'),
])
def test_malformed_camera_info(tmp_path, change, field):
    path = tmp_path / 'camera.yaml'
    path.write_text(CAMERA_YAML.replace(*change))
    with pytest.raises(ConfigError, match=field) as error:
        load_camera_info(path)
    assert '\n' not in str(error.value)


@pytest.mark.parametrize('K, D, model, words', [
    ([1000.0, 0, -1e6, 0, 1000.0, 240.0, 0, 0, 1], [], 'plumb_bob', 'principal point cx = -1e+06'),
    ([1000.0, 0, 320.0, 0, 1000.0, 481.0, 0, 0, 1], [], 'plumb_bob', 'principal point cy = 481'),
    ([1000.0, 0, 320.0, 0, 1000.0, 240.0, 0, 0, 1], [0.1, 0, 0, 0, 0], 'none', "'none' (no distortion)"),
])
def test_implausible_calibrations_are_rejected(K, D, model, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        camera_from_calibration(640, 480, K, D, model)


K = [600.0, 0, 320.0, 0, 605.0, 240.0, 0, 0, 1]
MODELS = {'plumb_bob': [-0.2, 0.05, 0.001, -0.0008, 0.0],
          'rational_polynomial': [0.4, -0.3, 0.001, -0.0008, 0.05, 0.7, -0.25, 0.08],
          'equidistant': [-0.05, 0.01, -0.004, 0.0008]}


def test_an_uncalibrated_driver_is_told_so():
    with pytest.raises(ConfigError, match='camera not calibrated: camera_matrix K is all zeros'):
        camera_from_calibration(640, 480, [0.0] * 9, [], 'plumb_bob')


def _opencv_projection(model, D, points):
    """The independent reference: OpenCV's own projection of each model."""
    Km = np.array(K).reshape(3, 3)
    if model == 'equidistant':
        return cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), Km,
                                         np.array(D))[0].reshape(-1, 2)
    return cv2.projectPoints(points, np.zeros(3), np.zeros(3), Km, np.array(D))[0].reshape(-1, 2)


@pytest.mark.parametrize('model', MODELS)
def test_each_distortion_model_projects_as_opencv_and_undistorts_back(model):
    camera = camera_from_calibration(640, 480, K, MODELS[model], model)
    assert camera.distortion_model == model
    rng = np.random.default_rng(0)
    points = np.column_stack((rng.uniform(-0.45, 0.45, (50, 2)), np.ones(50)))
    distorted = camera.project(points)
    assert np.abs(distorted - _opencv_projection(model, MODELS[model], points)).max() < 1e-6
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    undistorted = undistort_points(camera, distorted, criteria)
    assert np.abs(undistorted - camera.project(points, distort=False)).max() < 1e-4


@pytest.mark.parametrize('model', ['rational_polynomial', 'equidistant'])
def test_the_tracker_undistorts_a_rendered_image_of_each_model(model):
    camera = camera_from_calibration(640, 480, K, MODELS[model], model)
    target = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
    T = transform_from_xyz_rpy_deg([0.03, -0.02, 0.12], [175.0, 5.0, 20.0])
    result = DotTracker(target, camera).process(render_target(camera, target, T).image)
    assert result.status == 'ok', result.reason
    truth = camera.project(transform_points(T, target.points), distort=False)
    assert np.abs(camera.project(transform_points(T, target.points)) - truth).max() > 3.0   # it matters
    # as with plumb_bob of the same strength (0.07 px here): the blobs' distorted shape, not the model
    assert np.abs(result.points_px - truth).max() < 0.25


def test_image_bounds_must_lie_inside_the_camera_info_image():
    check_image_bounds([10, 10, 630, 470], 640, 480)
    with pytest.raises(ConfigError, match=r'image_bounds \[10, 10, 630, 470\] do not lie inside the 320x240'):
        check_image_bounds([10, 10, 630, 470], 320, 240)
    # the controller applies it to every CameraInfo and every live image_bounds: test_session.py


def test_camera_info_messages_keep_the_model():
    camera = camera_from_calibration(640, 480, K, MODELS['equidistant'], 'equidistant')
    msg = camera_to_msg(camera, CameraInfo().header)
    assert msg.distortion_model == 'equidistant' and len(msg.d) == 4
    reader = CameraInfoReader()
    assert reader.read(msg) and reader.camera == camera
