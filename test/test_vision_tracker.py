"""Dot tracker on rendered images with known ground truth: accuracy, pose, order, tracking, statuses."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, theta_u, transform_from_xyz_rpy_deg, transform_points
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import DotTarget, load_target
from socovs_ros.vision.tracker import TRACK_STATUSES, DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIREFLY = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
DISTORTED = FIREFLY.with_intrinsics(distortion=(-0.4, 0.2, 0.001, -0.0005, 0.0))
CRS = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
NOISY = RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, lighting_direction_deg=30.0, seed=11)


def rms(a, b) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=1))))


def pose_errors(T_estimated, T_true):
    """(position error / distance, rotation error in degrees)."""
    delta = invert_transform(T_true) @ T_estimated
    return (np.linalg.norm(delta[:3, 3]) / np.linalg.norm(T_true[:3, 3]),
            np.degrees(np.linalg.norm(theta_u(delta[:3, :3]))))


def scaled(target: DotTarget, factor: float) -> DotTarget:
    return DotTarget(target.points * factor, target.dot_diameters * factor, target.polarity)


def oblique_poses(rng, distance: float, count: int, max_tilt_deg: float = 45.0):
    """Poses at `distance` tilted up to max_tilt_deg off the optical axis, any rotation about it."""
    for _ in range(count):
        tilt, azimuth = rng.uniform(0.0, max_tilt_deg), np.radians(rng.uniform(0.0, 360.0))
        rpy = [tilt * np.cos(azimuth), tilt * np.sin(azimuth), rng.uniform(-180.0, 180.0)]
        xy = rng.uniform(-0.02, 0.02, 2) * distance
        yield transform_from_xyz_rpy_deg([xy[0], xy[1], distance], rpy)


def track_one(target, camera, T, options=RenderOptions(), **tracker_options):
    rendered = render_target(camera, target, T, options)
    assert rendered.visible.all()
    result = DotTracker(target, camera, **tracker_options).process(rendered.image, options.encoding)
    assert result.status == 'ok', result.reason
    return rendered, result


# ---------------------------------------------------------------- centroid accuracy
@pytest.mark.parametrize('distance', [0.17, 0.2, 0.25])
def test_fronto_parallel_centroids_within_0_05_px_without_noise(distance):
    rng = np.random.default_rng(1)
    for _ in range(3):
        xy, yaw = rng.uniform(-0.002, 0.002, 2), rng.uniform(-15, 15)
        T = transform_from_xyz_rpy_deg([xy[0], xy[1], distance], [0, 0, yaw])
        rendered, result = track_one(CRS, FIREFLY, T)
        sizes = CRS.dot_diameters * FIREFLY.fx / distance
        assert sizes.min() >= 20 and sizes.max() <= 62    # the brief's 20-60 px dots
        assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.05
        assert rms(result.image_points_px, rendered.centres_px) <= 0.05


def test_noise_and_lighting_gradient_centroids_within_0_2_px():
    rng = np.random.default_rng(2)
    for k, T in enumerate(oblique_poses(rng, 0.2, 4, max_tilt_deg=10.0)):
        options = RenderOptions(noise_sigma=3.0, lighting_gradient=0.4, lighting_direction_deg=60 * k, seed=k)
        rendered, result = track_one(CRS, FIREFLY, T, options)
        assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


def test_oblique_views_perspective_bias_is_measured_and_removed():
    """Up to 45°: the raw centroid (ellipse centre) misses the projected centre; the correction fixes it."""
    rng = np.random.default_rng(3)
    raw_errors, corrected_errors = [], []
    for T in oblique_poses(rng, 0.18, 8):
        rendered, corrected = track_one(CRS, FIREFLY, T)
        raw = DotTracker(CRS, FIREFLY, correct_perspective_bias=False).process(rendered.image)
        raw_errors.append(rms(raw.points_px, rendered.centres_undistorted_px))
        corrected_errors.append(rms(corrected.points_px, rendered.centres_undistorted_px))
    assert max(raw_errors) > 0.1            # the bias is real: a tenth of a pixel and more at 0.18 m
    assert max(corrected_errors) <= 0.05
    assert np.mean(corrected_errors) < 0.2 * np.mean(raw_errors)


def test_lens_distortion_is_undone():
    for xyz, rpy in (([-0.03, -0.01, 0.25], [20, 10, 30]), ([0.03, 0.012, 0.25], [-15, 25, -50])):
        rendered, result = track_one(CRS, DISTORTED, transform_from_xyz_rpy_deg(xyz, rpy), NOISY)
        assert rms(rendered.centres_px, rendered.centres_undistorted_px) > 1.0    # distortion matters
        assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.1
        assert rms(result.image_points_px, rendered.centres_px) <= 0.2


# ---------------------------------------------------------------- pose accuracy
@pytest.mark.parametrize('distance', [0.2, 0.5, 1.0, 1.5])
@pytest.mark.parametrize('camera', [FIREFLY, DISTORTED], ids=['pinhole', 'distorted'])
def test_pose_within_half_percent_and_0_3_degrees(distance, camera):
    """The paper's target scaled with the distance, so that it fills the view as it does at 0.2 m."""
    target = scaled(CRS, distance / 0.2)
    rng = np.random.default_rng(int(distance * 10))
    for k, T in enumerate(oblique_poses(rng, distance, 4)):
        options = RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, seed=k)
        _, result = track_one(target, camera, T, options)
        position, rotation = pose_errors(result.pose.T_camera_target, T)
        assert position <= 0.005 and rotation <= 0.3
        np.testing.assert_allclose(result.pose.depths_m, transform_points(T, target.points)[:, 2], rtol=0.005)


def test_simulation_square_at_the_simulation_camera():
    camera = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
    target = load_target(CONFIG / 'targets' / 'sim_square.yaml')
    for xyz, rpy in (([0.02, -0.03, 1.5], [0, 0, 0]), ([0.0, 0.0, 1.6], [25, -30, 45]),
                     ([0.0, 0.0, 1.7], [180, 15, -60])):        # the last one: seen from behind
        T = transform_from_xyz_rpy_deg(xyz, rpy)
        rendered, result = track_one(target, camera, T, NOISY)
        position, rotation = pose_errors(result.pose.T_camera_target, T)
        assert position <= 0.005 and rotation <= 0.3
        assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


@pytest.mark.parametrize('method', ['ippe', 'homography', 'sqpnp', 'iterative'])
def test_every_pose_method(method):
    T = transform_from_xyz_rpy_deg([0.003, -0.002, 0.2], [20, -15, 40])
    _, result = track_one(CRS, FIREFLY, T, NOISY, pose_method=method)
    position, rotation = pose_errors(result.pose.T_camera_target, T)
    assert position <= 0.005 and rotation <= 0.3


def test_pose_method_needing_a_plane_is_refused_for_a_3d_target():
    points = np.array([[0, 0, 0], [0.03, 0, 0], [0, 0.03, 0], [0.03, 0.03, 0.02], [0.015, 0.015, 0.03]])
    target = DotTarget(points, [0.004, 0.0046, 0.0053, 0.0061, 0.007])
    with pytest.raises(ConfigError, match='coplanar'):
        DotTracker(target, FIREFLY, pose_method='homography')


def test_non_coplanar_target():
    points = np.array([[0, 0, 0], [0.03, 0, 0], [0, 0.03, 0], [0.03, 0.03, 0.01], [0.015, -0.01, 0.015]])
    target = DotTarget(points - points.mean(axis=0), [0.004, 0.0046, 0.0053, 0.0061, 0.007])
    T = transform_from_xyz_rpy_deg([0.0, 0.0, 0.22], [10, -10, 30])
    rendered, result = track_one(target, FIREFLY, T, NOISY)
    position, rotation = pose_errors(result.pose.T_camera_target, T)
    assert position <= 0.005 and rotation <= 0.3
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


# ---------------------------------------------------------------- order and tracking
def test_order_holds_through_180_degrees_about_the_optical_axis_in_2_degree_steps():
    tracker = DotTracker(CRS, FIREFLY)
    for k, angle in enumerate(range(0, 182, 2)):
        T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [0, 0, angle])
        rendered = render_target(FIREFLY, CRS, T, RenderOptions(noise_sigma=3.0, seed=k))
        tracked = tracker.process(rendered.image)
        fresh = DotTracker(CRS, FIREFLY).process(rendered.image)      # ordered by size alone
        for result in (tracked, fresh):
            assert result.status == 'ok', (angle, result.reason)
            assert np.abs(result.points_px - rendered.centres_undistorted_px).max() < 0.5, angle


def test_identical_dots_are_ambiguous_without_a_prior_and_tracked_with_one():
    target = DotTarget(CRS.points, [0.005])
    T = transform_from_xyz_rpy_deg([0.0, 0.0, 0.2], [10, 5, 30])
    rendered = render_target(FIREFLY, target, T, NOISY)
    tracker = DotTracker(target, FIREFLY)
    result = tracker.process(rendered.image)
    assert result.status == 'ambiguous' and 'identical' in result.reason
    assert np.all(np.isnan(result.points_px)) and result.lost.all() and result.pose is None
    hint = transform_from_xyz_rpy_deg([0.002, -0.001, 0.21], [14, 0, 40])     # rough: 10° and 1 cm off
    result = tracker.process(rendered.image, pose_hint=hint)
    assert result.status == 'ok'
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.05
    for k, angle in enumerate(range(32, 60, 2)):       # then the previous frame is the prior
        T = transform_from_xyz_rpy_deg([0, 0, 0.2], [10, 5, angle])
        rendered = render_target(FIREFLY, target, T, NOISY)
        result = tracker.process(rendered.image)
        assert result.status == 'ok' and rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


def test_a_dot_leaving_the_image_is_lost_and_found_again():
    tracker = DotTracker(CRS, FIREFLY)
    shifts = list(np.arange(0.0, 0.036, 0.003)) + list(np.arange(0.033, -0.001, -0.003))
    seen_lost = False
    for x in shifts:
        rendered = render_target(FIREFLY, CRS, transform_from_xyz_rpy_deg([x, 0.0, 0.2], [0, 0, 10]), NOISY)
        result = tracker.process(rendered.image)
        if rendered.visible.all():
            assert result.status == 'ok', (x, result.reason)
        else:
            seen_lost = True
            assert result.status == 'lost'
            np.testing.assert_array_equal(result.lost, ~rendered.visible)
            assert np.all(np.isnan(result.points_px[result.lost]))
        found = ~result.lost
        assert np.abs(result.points_px[found] - rendered.centres_undistorted_px[found]).max() < 0.5
    assert seen_lost


def test_a_dot_out_of_the_image_at_the_first_frame_is_reported_lost():
    rendered = render_target(FIREFLY, CRS, transform_from_xyz_rpy_deg([0.031, 0.0, 0.2], [0, 0, 10]), NOISY)
    assert rendered.visible.sum() == 3
    result = DotTracker(CRS, FIREFLY).process(rendered.image)
    assert result.status == 'lost' and result.lost.all()          # no prior: which one is missing?
    hinted = DotTracker(CRS, FIREFLY).process(rendered.image, pose_hint=rendered.T_camera_target)
    assert hinted.status == 'lost'
    np.testing.assert_array_equal(hinted.lost, ~rendered.visible)


def test_clutter_is_rejected_by_shape():
    T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])
    rendered = render_target(FIREFLY, CRS, T, NOISY)
    image = rendered.image.copy()
    cv2.rectangle(image, (20, 20), (60, 60), 40, -1)                           # square
    cv2.rectangle(image, (500, 40), (600, 48), 40, -1)                         # bar
    cv2.circle(image, (560, 400), 30, 40, -1)
    cv2.circle(image, (575, 400), 26, 200, -1)                                 # crescent
    cv2.fillPoly(image, [np.array([[80, 400], [130, 380], [110, 450]])], 40)   # triangle
    result = DotTracker(CRS, FIREFLY).process(image)
    assert result.status == 'ok'
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


def test_an_extra_dot_is_left_out_and_a_second_target_is_ambiguous_without_a_prior():
    """Five dot-like blobs: the one set of four whose sizes and geometry fit the target is chosen. Two
    copies of the target: both fit, so the tracker does not guess."""
    T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])
    rendered = render_target(FIREFLY, CRS, T, NOISY)
    image = rendered.image.copy()
    cv2.circle(image, (60, 60), 15, 40, -1, cv2.LINE_AA)
    result = DotTracker(CRS, FIREFLY).process(image)
    assert result.status == 'ok', result.reason
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2
    small = scaled(CRS, 0.5)
    twice = DotTarget(np.vstack((small.points, small.points + [0.025, 0.0, 0.0])),
                      np.tile(small.dot_diameters, 2))
    result = DotTracker(small, FIREFLY).process(render_target(FIREFLY, twice, T, NOISY).image)
    assert result.status == 'ambiguous' and 'found 8' in result.reason
    six = DotTarget(twice.points[:6], twice.dot_diameters[:6])        # 15 sets of 4: all are tried
    result = DotTracker(small, FIREFLY).process(render_target(FIREFLY, six, T, NOISY).image)
    assert result.status == 'ambiguous' and 'sets of them fit' in result.reason


@pytest.mark.parametrize('encoding', ['bgr8', 'rgb8'])
def test_light_dots_on_dark_in_colour(encoding):
    target = DotTarget(CRS.points, CRS.dot_diameters, 'light_on_dark')
    T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [25, -10, 70])
    options = RenderOptions(encoding='bgr8', noise_sigma=3.0, lighting_gradient=0.3, seed=4)
    rendered = render_target(FIREFLY, target, T, options)
    image = rendered.image if encoding == 'bgr8' else np.ascontiguousarray(rendered.image[..., ::-1])
    result = DotTracker(target, FIREFLY).process(image, encoding)
    assert result.status == 'ok'
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


# ---------------------------------------------------------------- statuses, never exceptions
GOOD = render_target(FIREFLY, CRS, transform_from_xyz_rpy_deg([0, 0, 0.2], [0, 0, 0]), NOISY).image


@pytest.mark.parametrize('image, encoding, expected', [
    (None, 'mono8', 'numpy array'),
    (np.zeros((0, 0), np.uint8), 'mono8', 'empty'),
    (np.zeros((480, 640), np.uint8), 'mono8', 'all black'),
    (np.full((480, 640), 255, np.uint8), 'mono8', 'saturated'),
    (np.full((480, 640), 128, np.uint8), 'mono8', 'no contrast'),
    (GOOD.astype(np.float32), 'mono8', 'float32'),
    (GOOD.astype(np.uint16) * 256, 'mono8', 'uint16'),
    (GOOD[:240, :320].copy(), 'mono8', '320x240'),
    (cv2.cvtColor(GOOD, cv2.COLOR_GRAY2BGR), 'mono8', 'does not match'),
    (GOOD, 'bgr8', 'does not match'),
    (GOOD, 'bgr16', 'unsupported encoding'),
], ids=['none', 'empty', 'black', 'saturated', 'uniform', 'float', '16-bit', 'size', 'channels',
        'mono-as-bgr', 'encoding'])
def test_bad_images_get_a_status_and_a_reason(image, encoding, expected):
    tracker = DotTracker(CRS, FIREFLY)
    result = tracker.process(image, encoding)
    assert result.status == 'bad_image' and expected in result.reason
    assert result.lost.all() and result.pose is None and result.time_ms >= 0
    assert tracker.process(GOOD).status == 'ok'          # and the tracker still works


def test_images_without_the_target_are_lost():
    tracker = DotTracker(CRS, FIREFLY)
    blank = render_target(FIREFLY, CRS, transform_from_xyz_rpy_deg([0, 0, -0.2], [0, 0, 0]), NOISY).image
    assert tracker.process(blank).status == 'lost'
    noise = np.random.default_rng(0).integers(0, 256, (480, 640)).astype(np.uint8)
    assert tracker.process(noise).status in TRACK_STATUSES[1:3]


def test_unknown_or_bad_tracker_options_are_config_errors():
    with pytest.raises(ConfigError, match='threshhold'):
        DotTracker(CRS, FIREFLY, threshhold=3)
    with pytest.raises(ConfigError, match='block_size'):
        DotTracker(CRS, FIREFLY, block_size=10)
    with pytest.raises(ConfigError, match='pose_method'):
        DotTracker(CRS, FIREFLY, pose_method='dlt')
    with pytest.raises(ConfigError, match='edge_px: expected an integer'):
        DotTracker(CRS, FIREFLY, edge_px=2.5)
    with pytest.raises(ConfigError, match='min_contrast: expected a number'):
        DotTracker(CRS, FIREFLY, min_contrast='high')
    with pytest.raises(ConfigError, match='search_margin_px'):
        DotTracker(CRS, FIREFLY, search_margin_px=-1.0)


def test_miscalibrated_intrinsics_keep_the_dots_and_their_order():
    """Case 7's belief (fk 850/1150, principal point (230, 276)): no pose fits well, the dots stay right."""
    true_camera = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
    belief = true_camera.with_intrinsics(fx=850.0, fy=1150.0, cx=230.0, cy=276.0)
    target = load_target(CONFIG / 'targets' / 'sim_square.yaml')
    tracker = DotTracker(target, belief)
    for k, angle in enumerate(range(0, 40, 4)):
        T = transform_from_xyz_rpy_deg([0.0, 0.0, 1.8], [5, -8, angle])
        rendered = render_target(true_camera, target, T, RenderOptions(noise_sigma=3.0, seed=k))
        result = tracker.process(rendered.image)
        assert result.status == 'ok', result.reason
        assert result.pose.reprojection_error_px > 2.0          # the belief is visibly wrong ...
        assert rms(result.image_points_px, rendered.centres_px) <= 0.2     # ... the measurements are not


def test_dots_close_to_the_image_border_are_measured():
    rendered = render_target(FIREFLY, CRS, transform_from_xyz_rpy_deg([0.0285, 0.0, 0.2], [0, 0, 10]), NOISY)
    dark_columns = np.flatnonzero(rendered.image.min(axis=0) < 150)
    assert rendered.visible.all() and dark_columns.max() > FIREFLY.width - 8    # within 8 px of the border
    result = DotTracker(CRS, FIREFLY).process(rendered.image)
    assert result.status == 'ok'
    assert rms(result.points_px, rendered.centres_undistorted_px) <= 0.2


# ---------------------------------------------------------------- the border rule and neighbours
SIM_CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
#: The dots of Cases 2 and 4 (10 mm, about 1 m away: 10 px) on a ±0.15 m square that fits turned
BORDER_TARGET = DotTarget([[0.15, -0.15, 0.0], [0.15, 0.15, 0.0], [-0.15, 0.15, 0.0], [-0.15, -0.15, 0.0]],
                          [0.010])
BORDER_DISTANCE = 1.025
#: The tracker measures a dot while its centre is at least its radius + this far from the border
#: (search margin 1.5 px + 1 px), see DotTracker._measure.
BORDER_RULE_PX = 2.5


def near_the_left_border(margin_px: float, target: DotTarget = BORDER_TARGET):
    """T_camera_target (turned by 20°) with the leftmost dot's centre `margin_px` from the image's left
    edge (u = -0.5), and that dot's index and radius in pixels."""
    T = transform_from_xyz_rpy_deg([0.0, 0.0, BORDER_DISTANCE], [0, 0, 20])
    centres = SIM_CAMERA.project(transform_points(T, target.points))
    k = int(np.argmin(centres[:, 0]))
    T[0, 3] += (margin_px - 0.5 - centres[k, 0]) * BORDER_DISTANCE / SIM_CAMERA.fx
    return T, k, target.dot_diameters[k] / 2 * SIM_CAMERA.fx / BORDER_DISTANCE


@pytest.mark.parametrize('options', [RenderOptions(), NOISY], ids=['clean', 'noisy'])
def test_a_dot_just_inside_the_border_rule_is_found_and_measured(options):
    T0, k, radius = near_the_left_border(0.0)
    T, _, _ = near_the_left_border(radius + BORDER_RULE_PX + 0.5)
    rendered = render_target(SIM_CAMERA, BORDER_TARGET, T, options)
    limit = 0.02 if options.noise_sigma == 0 else 0.2
    fresh = DotTracker(BORDER_TARGET, SIM_CAMERA).process(rendered.image, pose_hint=T)   # identical dots
    assert fresh.status == 'ok', fresh.reason
    assert rms(fresh.points_px, rendered.centres_undistorted_px) <= limit
    tracker = DotTracker(BORDER_TARGET, SIM_CAMERA)
    start = render_target(SIM_CAMERA, BORDER_TARGET, near_the_left_border(radius + 6.0)[0], options)
    assert tracker.process(start.image, pose_hint=start.T_camera_target).status == 'ok'
    tracked = tracker.process(rendered.image)                 # its window reaches the border
    assert tracked.status == 'ok', tracked.reason
    assert np.abs(tracked.points_px[k] - rendered.centres_undistorted_px[k]).max() <= limit


def test_a_dot_clipped_by_the_border_is_lost_never_biased():
    """The leftmost dot is moved across the border in 0.25 px steps while being tracked: wherever it is
    reported it is accurate, it is reported while the rule allows it, and lost once it is clipped."""
    _, k, radius = near_the_left_border(0.0)
    tracker = DotTracker(BORDER_TARGET, SIM_CAMERA)
    seen_clipped = False
    for step, margin in enumerate(np.arange(radius + 5.0, radius - 2.0, -0.25)):
        T = near_the_left_border(margin)[0]
        rendered = render_target(SIM_CAMERA, BORDER_TARGET, T, RenderOptions(noise_sigma=1.0, seed=step))
        result = tracker.process(rendered.image, pose_hint=T if step == 0 else None)
        others = np.arange(4) != k
        assert not result.lost[others].any(), (margin, result.reason)
        if result.lost[k]:
            assert result.status == 'lost' and np.isnan(result.points_px[k]).all()
        else:
            assert np.abs(result.points_px[k] - rendered.centres_undistorted_px[k]).max() <= 0.1, margin
        if margin >= radius + BORDER_RULE_PX + 0.5:
            assert not result.lost[k], (margin, result.reason)
        if not rendered.visible[k]:                    # the dot's disc crosses the image edge
            seen_clipped = True
            assert result.lost[k], margin
            fresh = DotTracker(BORDER_TARGET, SIM_CAMERA).process(rendered.image, pose_hint=T)
            assert fresh.lost[k] and np.isnan(fresh.points_px[k]).all()
    assert seen_clipped


@pytest.mark.parametrize('gap_px', [0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0])
def test_a_dot_like_blob_beside_a_dot_is_rejected_or_does_not_bias_it(gap_px):
    """A smaller dot rendered `gap_px` beside dot 0 (edge to edge): while tracking and from a pose hint,
    dot 0 is measured as if the blob were not there (within 0.02 px) from 2 px on (the blob is left out
    of its measurement, issue #18); nearer, it is either lost or within 0.05 px (the blob shares the
    pixels of the dot's edge)."""
    T = transform_from_xyz_rpy_deg([0.0, 0.0, 1.2], [0, 0, 10])
    dot_radius = BORDER_TARGET.dot_diameters[0] / 2
    blob_radius = 0.6 * dot_radius
    beside = BORDER_TARGET.points[0] + [dot_radius + blob_radius + gap_px * 1.2 / SIM_CAMERA.fx, 0.0, 0.0]
    with_blob = DotTarget(np.vstack((BORDER_TARGET.points, beside)),
                          np.append(BORDER_TARGET.dot_diameters, 2 * blob_radius))
    clean = render_target(SIM_CAMERA, BORDER_TARGET, T)
    image = render_target(SIM_CAMERA, with_blob, T).image
    tracker = DotTracker(BORDER_TARGET, SIM_CAMERA)
    before = transform_from_xyz_rpy_deg([0.0, 0.0, 1.2], [0, 0, 9.7])
    first = render_target(SIM_CAMERA, BORDER_TARGET, before).image
    assert tracker.process(first, pose_hint=before).status == 'ok'
    for result in (tracker.process(image), DotTracker(BORDER_TARGET, SIM_CAMERA).process(image, pose_hint=T)):
        assert gap_px < 2 or not result.lost[0], result.reason
        found = ~result.lost
        limit = np.where(np.arange(4) == 0, 0.02 if gap_px >= 2 else 0.05, 0.02)[found]
        errors = np.abs(result.points_px[found] - clean.centres_undistorted_px[found]).max(axis=1)
        assert np.all(errors <= limit), errors


def test_a_blob_clear_of_the_measurement_leaves_the_tracked_dot_alone():
    """Beyond the measurement's ring, a neighbour changes nothing: the dot stays tracked and exact."""
    T = transform_from_xyz_rpy_deg([0.0, 0.0, 1.2], [0, 0, 10])
    radius = BORDER_TARGET.dot_diameters[0] / 2
    beside = BORDER_TARGET.points[0] + [2 * radius + 14 * 1.2 / SIM_CAMERA.fx, 0.0, 0.0]   # 14 px gap
    with_blob = DotTarget(np.vstack((BORDER_TARGET.points, beside)),
                          np.append(BORDER_TARGET.dot_diameters, 2 * radius))
    clean = render_target(SIM_CAMERA, BORDER_TARGET, T)
    tracker = DotTracker(BORDER_TARGET, SIM_CAMERA)
    before = transform_from_xyz_rpy_deg([0.0, 0.0, 1.2], [0, 0, 9.7])
    first = render_target(SIM_CAMERA, BORDER_TARGET, before).image
    assert tracker.process(first, pose_hint=before).status == 'ok'
    result = tracker.process(render_target(SIM_CAMERA, with_blob, T).image)
    assert result.status == 'ok', result.reason
    assert rms(result.points_px, clean.centres_undistorted_px) <= 0.02


def test_a_pose_failing_its_reprojection_check_is_lost_with_the_reason():
    """While tracking, dot 0 of the print is 1.5 mm off the model: the best pose reprojects 3.4 px off
    (0.02 of the dots' spread), so at max_reprojection_error 0.01 it fails: lost, never used; at the
    default 0.15 it passes. (The dots' areas do not fit the homography of the misprinted points either:
    that check is relaxed here, to see this one alone.)"""
    T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])
    misprint = [[0.0015, 0.0, 0.0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]
    misprinted = render_target(FIREFLY, DotTarget(CRS.points + misprint, CRS.dot_diameters), T, NOISY).image
    for fraction, expected in ((0.01, 'lost'), (0.15, 'ok')):
        tracker = DotTracker(CRS, FIREFLY, max_reprojection_error=fraction, max_diameter_mismatch_px=5.0)
        assert tracker.process(render_target(FIREFLY, CRS, T, NOISY).image).status == 'ok'
        result = tracker.process(misprinted)
        assert result.status == expected, result.reason
    assert result.reason == '' and 2.5 < result.pose.reprojection_error_px < 4.5
    strict = DotTracker(CRS, FIREFLY, max_reprojection_error=0.01, max_diameter_mismatch_px=5.0)
    assert strict.process(render_target(FIREFLY, CRS, T, NOISY).image).status == 'ok'
    result = strict.process(misprinted)
    assert result.reason.startswith('pose failed: pose reprojection error')
    assert result.pose is None and result.lost.all()
