"""Fiducial marker targets: the target file, the renderer's pixel convention, detection accuracy
(corners, pose) against the renders' ground truth, other markers and copies, statuses."""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import (invert_transform, rotation_x, rotation_y, rotation_z, theta_u, transform,
                                  transform_points)
from socovs_ros.vision.fiducial import FAMILIES, FiducialTarget
from socovs_ros.vision.fiducial_tracker import FiducialTracker, make_tracker
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import load_target, load_target_or_case, target_from_mapping
from socovs_ros.vision.tracker import DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'
CAMERA = PinholeCamera(640, 480, 800.0, 800.0, 319.5, 239.5)
DISTORTED = CAMERA.with_intrinsics(distortion=(-0.3, 0.1, 0.001, -0.0005, 0.0))
TAG = FiducialTarget('apriltag_36h11', 8, 0.053)
#: the tag faces the camera: its x along the image's u, its y against v, its z towards the camera
FACING = np.diag([1.0, -1.0, -1.0])


def pose(tilt_x_deg=0.0, tilt_y_deg=0.0, spin_deg=0.0, xy=(0.0, 0.0), distance=0.3) -> np.ndarray:
    R = FACING @ rotation_x(np.radians(tilt_x_deg)) @ rotation_y(np.radians(tilt_y_deg)) @ \
        rotation_z(np.radians(spin_deg))
    return transform(R, [xy[0], xy[1], distance])


def pose_errors(T_estimated, T_true):
    """(position error mm, rotation error degrees)."""
    delta = invert_transform(T_true) @ T_estimated
    return 1e3 * np.linalg.norm(T_estimated[:3, 3] - T_true[:3, 3]), \
        np.degrees(np.linalg.norm(theta_u(delta[:3, :3])))


# ------------------------------------------------------------------ the target file
def test_shipped_marker_target():
    target = load_target(CONFIG / 'targets' / 'apriltag_36h11_8.yaml')
    assert target == TAG and target.cells == 8
    assert load_target_or_case(CONFIG / 'targets' / 'apriltag_36h11_8.yaml') == TAG
    h = 0.0265     # corners: top-left, top-right, bottom-right, bottom-left as printed; y up
    np.testing.assert_allclose(target.points, [[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    assert {'apriltag_36h11', 'apriltag_16h5', '4x4_50', 'aruco_original', 'aruco_mip_36h12'} <= set(FAMILIES)


@pytest.mark.parametrize('text, field', [
    ('fiducial: {family: apriltag_99, id: 8, size: 0.05}', 'family'),
    ('fiducial: {family: 4x4_50, id: 50, size: 0.05}', 'id'),
    ('fiducial: {family: 4x4_50, id: 1.5, size: 0.05}', 'id'),
    ('fiducial: {family: 4x4_50, id: 1, size: -0.05}', 'size'),
    ('fiducial: {family: 4x4_50, id: 1, size: big}', 'size'),
    ('fiducial: {family: 4x4_50, id: 1}', 'size: missing'),
    ('fiducial: {family: 4x4_50, id: 1, size: 0.05, colour: red}', 'colour'),
    ('fiducial: [4x4_50, 1, 0.05]', 'fiducial'),
    ('fiducial: {family: 4x4_50, id: 1, size: 0.05}\npolarity: dark_on_light', 'polarity'),
])
def test_malformed_marker_files_name_the_field(tmp_path, text, field):
    path = tmp_path / 'marker.yaml'
    path.write_text(text + '\n')
    with pytest.raises(ConfigError, match=field) as error:
        load_target(path)
    assert '\n' not in str(error.value)


def test_a_case_mapping_names_the_marker_of_its_points():
    mapping = {'fiducial': {'family': 'apriltag_36h11', 'id': 8, 'size': 0.053}}
    assert target_from_mapping(TAG.points, mapping) == TAG
    with pytest.raises(ConfigError, match='points'):
        target_from_mapping(2 * TAG.points, mapping)


# ------------------------------------------------------------------ one pixel convention
def test_renderer_puts_pixel_centres_at_integer_coordinates():
    """A fronto-parallel marker whose left edge projects exactly onto u = 200 (a pixel centre) and whose
    top edge onto v = 100.5 (between rows 100 and 101): column 200 is half ink, and the profiles across
    both edges are symmetric about them (a half-pixel shift would move column 200 to full paper or ink
    and break the symmetry of rows 100 and 101)."""
    f, h, z = 800.0, TAG.size / 2, 0.3
    left, top = 200.0, 100.5
    T = transform(FACING, [(left - CAMERA.cx) * z / f + h, (top - CAMERA.cy) * z / f + h, z])
    rendered = render_target(CAMERA, TAG, T)
    np.testing.assert_allclose(rendered.centres_px[0], (left, top), atol=1e-9)
    paper, ink = 200.0, 40.0
    row = rendered.image[int(top) + 5].astype(float)        # across the left edge, inside the border cell
    assert row[198] == paper and row[202] == ink
    assert abs(row[200] - (paper + ink) / 2) <= 1.0
    assert abs(row[199] + row[201] - (paper + ink)) <= 1.0
    column = rendered.image[:, int(left) + 5].astype(float)  # across the top edge
    assert column[99] == paper and column[102] == ink
    assert abs(column[100] + column[101] - (paper + ink)) <= 1.0 and column[100] > column[101] + 100


# ------------------------------------------------------------------ accuracy
POSES = [pose(), pose(20, 0, 10, (0.01, 0.005)), pose(0, 35, -30, (-0.02, 0.01)),
         pose(40, 25, 60, (0.03, -0.02)), pose(10, -50, 100), pose(55, 0, 200, (0.0, 0.02))]


@pytest.mark.parametrize('index', range(len(POSES)))
def test_corners_and_pose_on_renders(index):
    """Corners within 0.1 px of the true projections, pose within 1 mm / 0.1 deg at 0.3 m."""
    T = POSES[index]
    rendered = render_target(CAMERA, TAG, T)
    result = FiducialTracker(TAG, CAMERA).process(rendered.image)
    assert result.status == 'ok', result.reason
    assert np.abs(result.points_px - rendered.centres_undistorted_px).max() < 0.1
    assert np.abs(result.image_points_px - rendered.centres_px).max() < 0.1
    position_mm, rotation_deg = pose_errors(result.pose.T_camera_target, T)
    assert position_mm < 1.0 and rotation_deg < 0.1


def test_noise_blur_and_lens_distortion():
    T = pose(30, -20, 45, (0.02, -0.01))
    options = RenderOptions(noise_sigma=3.0, blur_sigma=0.8, seed=4, encoding='bgr8')
    rendered = render_target(DISTORTED, TAG, T, options)
    result = FiducialTracker(TAG, DISTORTED).process(rendered.image, 'bgr8')
    assert result.status == 'ok', result.reason
    assert np.abs(result.points_px - rendered.centres_undistorted_px).max() < 0.1
    assert np.abs(result.image_points_px - rendered.centres_px).max() < 0.1
    position_mm, rotation_deg = pose_errors(result.pose.T_camera_target, T)
    assert position_mm < 1.0 and rotation_deg < 0.2


# ------------------------------------------------------------------ other markers, copies, statuses
def _two(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Two renders on the same paper: the darker of each pixel."""
    return np.minimum(first, second)


def test_other_markers_are_ignored_and_copies_need_a_prior():
    T = pose(15, 10, 30, (-0.06, 0.0))
    mine = render_target(CAMERA, TAG, T)
    other = render_target(CAMERA, FiducialTarget('apriltag_36h11', 3, 0.053), pose(xy=(0.06, 0.0))).image
    tracker = FiducialTracker(TAG, CAMERA)
    result = tracker.process(_two(mine.image, other))
    assert result.status == 'ok', result.reason
    assert np.abs(result.points_px - mine.centres_px).max() < 0.1
    assert [tag for *_, tag in result.rejected] == ['extra']
    copy = render_target(CAMERA, TAG, pose(0, 0, 0, (0.06, 0.0))).image
    tracker.reset()
    assert tracker.process(_two(mine.image, copy)).status == 'ambiguous'
    result = tracker.process(_two(mine.image, copy), pose_hint=T)
    assert result.status == 'ok' and np.abs(result.points_px - mine.centres_px).max() < 0.1
    again = tracker.process(_two(mine.image, copy))             # the last frame is the prior now
    assert again.status == 'ok' and np.abs(again.points_px - mine.centres_px).max() < 0.1


def test_statuses_as_for_dots():
    tracker = make_tracker(TAG, CAMERA)
    assert isinstance(tracker, FiducialTracker)
    assert type(make_tracker(load_target(CONFIG / 'targets' / 'sim_square.yaml'), CAMERA)) is DotTracker
    assert tracker.process(np.zeros((480, 640), np.uint8)).status == 'bad_image'
    assert tracker.process(np.zeros((100, 100), np.uint8)).status == 'bad_image'
    other = render_target(CAMERA, FiducialTarget('apriltag_36h11', 3, 0.053), pose()).image
    result = tracker.process(other)
    assert result.status == 'lost' and 'not found' in result.reason and result.lost.all()
    assert np.isnan(result.points_px).all() and result.pose is None
    wrong_family = FiducialTracker(FiducialTarget('4x4_50', 8, 0.053), CAMERA).process(
        render_target(CAMERA, TAG, pose()).image)
    assert wrong_family.status == 'lost'


def test_a_behind_the_camera_corner_is_not_visible():
    rendered = render_target(CAMERA, TAG, pose(0, 0, 0, (0.5, 0.0)))
    assert not rendered.visible.any()
    assert transform_points(pose(), TAG.points)[:, 2].min() > 0


def test_the_marker_case_is_seen_at_its_start_and_goal_and_round_trips(tmp_path):
    """config/cases/exp1_translation_apriltag.yaml: its target is the marker whose corners are its
    target_points; the renderer and the tracker (the believed camera) agree at both ends of the task;
    the target file the demo writes into its bag reads back as the same marker."""
    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.vision.target import target_yaml

    path = CONFIG / 'cases' / 'exp1_translation_apriltag.yaml'
    scenario = load_scenario(path)
    target = load_target_or_case(path)
    assert target == FiducialTarget('apriltag_36h11', 8, 0.03)
    for T_target_camera in (scenario.initial_pose, scenario.desired_pose):
        rendered = render_target(scenario.camera, target, invert_transform(T_target_camera))
        assert rendered.visible.all()
        result = make_tracker(target, scenario.controller_camera).process(rendered.image)
        assert result.status == 'ok', result.reason
        assert np.abs(result.points_px - rendered.centres_undistorted_px).max() < 0.1
    (tmp_path / 'target.yaml').write_text(target_yaml(target, 'the demo\'s target'))
    assert load_target(tmp_path / 'target.yaml') == target


def test_no_half_pixel_bias_over_random_poses():
    """20 random poses up to 45 deg of tilt at 0.3 m: every corner within 0.1 px, and the mean error
    (a convention offset would show here: cv2.aruco's CORNER_REFINE_APRILTAG is +0.43 px in u and v on
    these renders, docs/vision.md) below 0.01 px in u and in v."""
    rng = np.random.default_rng(0)
    tracker, errors = FiducialTracker(TAG, CAMERA), []
    for _ in range(20):
        T = pose(rng.uniform(-45, 45), rng.uniform(-45, 45), rng.uniform(0, 360),
                 (rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02)))
        rendered = render_target(CAMERA, TAG, T)
        tracker.reset()
        result = tracker.process(rendered.image)
        assert result.status == 'ok', result.reason
        errors.append(result.points_px - rendered.centres_px)
    errors = np.concatenate(errors)
    assert np.abs(errors).max() < 0.1
    assert np.all(np.abs(errors.mean(axis=0)) < 0.01)


def test_debug_view_and_socovs_track_take_a_marker(tmp_path):
    """The debug image circles the 4 corners; `socovs-track IMAGE --target marker.yaml` finds them."""
    import json
    import subprocess
    import sys

    import cv2

    from socovs_ros.vision.debug_view import debug_image

    rendered = render_target(CAMERA, TAG, POSES[1])
    tracker = FiducialTracker(TAG, CAMERA)
    result = tracker.process(rendered.image)
    drawn = debug_image(rendered.image, result, tracker)
    assert drawn.shape == (480, 640, 3)
    u, v = np.round(result.image_points_px[0]).astype(int)
    assert (drawn[v - 6:v + 7, u - 6:u + 7, 1] > drawn[v - 6:v + 7, u - 6:u + 7, 2] + 50).any()   # green
    cv2.imwrite(str(tmp_path / 'frame.png'), rendered.image)
    (tmp_path / 'camera.yaml').write_text(
        'image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [800.0, 0, 319.5, 0, '
        '800.0, 239.5, 0, 0, 1]}\ndistortion_model: plumb_bob\ndistortion_coefficients: {rows: 1, cols: 5, '
        'data: [0, 0, 0, 0, 0]}\n')
    command = [sys.executable, '-m', 'socovs_ros.tools.track_cli', tmp_path / 'frame.png', '--camera-info',
               tmp_path / 'camera.yaml', '--target', CONFIG / 'targets' / 'apriltag_36h11_8.yaml', '--json',
               tmp_path / 'out.json']
    done = subprocess.run([str(a) for a in command], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    record = json.loads((tmp_path / 'out.json').read_text())
    assert record['status'] == 'ok'
    assert np.abs(np.array(record['points_px']) - rendered.centres_undistorted_px).max() < 0.1
