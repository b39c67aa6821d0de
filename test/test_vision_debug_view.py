"""The debug image: found dots, rejected blobs with their reason (colour-coded), desired features, the
image bounds of (3.22); asserted on the pixels where each must be drawn."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.vision.debug_view import (COLOURS, REJECTED_HALF_SIDE_PX, REJECTION_COLOURS, check_overlays,
                                          debug_image)
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import load_target
from socovs_ros.vision.tracker import DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIREFLY = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
DISTORTED = FIREFLY.with_intrinsics(distortion=(-0.4, 0.2, 0.001, -0.0005, 0.0))
CRS = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
NOISY = RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, lighting_direction_deg=30.0, seed=11)
T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])
DISTRACTOR, BAR = (80, 80), (540, 400)       # a fifth dot-like blob; an elongated one (axis ratio 6)
DESIRED = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
BOUNDS = [20.0, 30.0, 620.0, 460.0]


def scene(camera=FIREFLY):
    rendered = render_target(camera, CRS, T, NOISY)
    image = rendered.image.copy()
    cv2.circle(image, DISTRACTOR, 15, 40, -1, cv2.LINE_AA)
    cv2.ellipse(image, BAR, (30, 5), 0, 0, 360, 40, -1, cv2.LINE_AA)
    return rendered, image


def is_colour(canvas, colour) -> np.ndarray:
    return np.all(canvas == np.array(colour, dtype=np.uint8), axis=2)


def near_colour(canvas, colour, tolerance=60) -> np.ndarray:
    """Pixels within `tolerance` of the colour in every channel (text: OpenCV 5 anti-aliases it)."""
    return np.all(np.abs(canvas.astype(int) - np.array(colour)) <= tolerance, axis=2)


def square_drawn(canvas, centre, colour) -> bool:
    """The left edge of the rejection square around centre, every pixel in the colour."""
    x, y, r = centre[0], centre[1], REJECTED_HALF_SIDE_PX
    return bool(is_colour(canvas[y - r:y + r + 1, x - r:x - r + 1], colour).all())


def test_a_distractor_and_a_bar_are_drawn_as_rejected_with_their_reason_colour():
    rendered, image = scene()
    tracker = DotTracker(CRS, FIREFLY)
    result = tracker.process(image, pose_hint=rendered.T_camera_target)
    assert result.status == 'ok', result.reason
    tags = {tag: (u, v) for u, v, tag in result.rejected}
    assert np.hypot(*np.subtract(tags['extra'], DISTRACTOR)) < 1.0
    assert np.hypot(*np.subtract(tags['elongated'], BAR)) < 1.0
    canvas = debug_image(image, result, tracker)
    assert square_drawn(canvas, DISTRACTOR, REJECTION_COLOURS['extra'])
    assert square_drawn(canvas, BAR, REJECTION_COLOURS['elongated'])
    assert not square_drawn(canvas, DISTRACTOR, REJECTION_COLOURS['elongated'])
    # the found dots are not drawn as rejected: no rejection colour within 10 px of any dot
    for u, v in np.round(rendered.centres_px).astype(int):
        window = canvas[v - 10:v + 11, u - 10:u + 11]
        assert not any(is_colour(window, c).any() for c in REJECTION_COLOURS.values())
    # and the found dots are circled in green: a green pixel 6 px left of each dot's centre
    for u, v in np.round(rendered.centres_px).astype(int):
        assert canvas[v - 1:v + 2, u - 7:u - 4, 1].max() > 150


def test_without_a_prior_the_five_blobs_are_ordered_by_size_and_the_fifth_is_extra():
    _, image = scene()
    result = DotTracker(CRS, FIREFLY).process(image)
    assert result.status == 'ok' and ('extra' in {tag for *_, tag in result.rejected})


def test_desired_features_and_image_bounds_are_drawn_only_when_given():
    rendered, image = scene()
    tracker = DotTracker(CRS, FIREFLY)
    result = tracker.process(image, pose_hint=rendered.T_camera_target)
    plain = debug_image(image, result, tracker)
    canvas = debug_image(image, result, tracker, DESIRED.ravel().tolist(), BOUNDS)
    for x, y in DESIRED.astype(int):       # a diamond of half-size 6 around each desired point
        assert is_colour(canvas[y - 7:y + 8, x - 7:x + 8], COLOURS['desired']).sum() >= 12
        assert not is_colour(plain[y - 7:y + 8, x - 7:x + 8], COLOURS['desired']).any()
        assert not is_colour(canvas[y:y + 1, x:x + 1], COLOURS['desired']).any()      # hollow
    yellow = is_colour(canvas, COLOURS['bounds'])
    u0, v0, u1, v1 = (int(b) for b in BOUNDS)
    assert yellow[v0, 100:540].all() and yellow[v1, 100:540].all()
    assert yellow[100:400, u0].all() and yellow[100:400, u1].all()
    assert not yellow[v0 + 2:v1 - 1, u0 + 2:u0 + 40].any() and not is_colour(plain, COLOURS['bounds']).any()


def test_with_distortion_the_overlays_are_drawn_where_the_undistorted_points_appear():
    rendered, image = scene(DISTORTED)
    tracker = DotTracker(CRS, DISTORTED)
    result = tracker.process(image, pose_hint=rendered.T_camera_target)
    canvas = debug_image(image, result, tracker, None, BOUNDS)
    yellow = is_colour(canvas, COLOURS['bounds'])
    corner = DISTORTED.normalized_to_pixel(DISTORTED.distort_normalized(
        DISTORTED.pixel_to_normalized(np.array([[BOUNDS[0], BOUNDS[1]]]))))[0]
    assert np.hypot(*(corner - BOUNDS[:2])) > 5           # distortion moves the corner (9.6 px)
    x, y = np.round(corner).astype(int)
    assert yellow[y - 1:y + 2, x - 1:x + 2].any() and not yellow[28:33, 18:23].any()


@pytest.mark.parametrize('desired, bounds, message', [
    ([1.0, 2.0, 3.0], None, r'debug_desired_features: expected \[\] or 8'),
    (None, [10.0, 10.0, 5.0, 20.0], 'u_min < u_max'),
    (None, [10.0, 10.0, 20.0], 'debug_image_bounds'),
])
def test_bad_overlays_are_refused_in_one_line(desired, bounds, message):
    with pytest.raises(ConfigError, match=message):
        check_overlays(desired, bounds, 4)
    check_overlays(DESIRED.ravel().tolist(), BOUNDS, 4)
    check_overlays([], [], 4)


def test_a_busy_frame_frames_every_rejected_blob_and_counts_them_by_reason_on_the_bottom_line():
    rendered, image = scene()
    bars = [(40 + 40 * k, 460) for k in range(14)]             # 14 more elongated blobs along the bottom
    for centre in bars:
        cv2.ellipse(image, (centre[0], centre[1] - 20), (12, 2), 90, 0, 360, 40, -1, cv2.LINE_AA)
    tracker = DotTracker(CRS, FIREFLY)
    result = tracker.process(image, pose_hint=rendered.T_camera_target)
    elongated = [(u, v) for u, v, tag in result.rejected if tag == 'elongated']
    assert result.status == 'ok' and len(elongated) == 15, result.rejected
    canvas = debug_image(image, result, tracker)
    for u, v in elongated:
        assert square_drawn(canvas, (int(round(u)), int(round(v))), REJECTION_COLOURS['elongated'])
    legend, plain = canvas[-14:], image[-14:]
    assert near_colour(legend, REJECTION_COLOURS['elongated']).sum() > 20
    assert near_colour(legend, REJECTION_COLOURS['extra']).sum() > 5
    assert not near_colour(cv2.cvtColor(plain, cv2.COLOR_GRAY2BGR), REJECTION_COLOURS['extra']).any()
