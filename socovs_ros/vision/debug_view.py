"""The tracker's result drawn on its image: what a user looks at first (socovs-track --debug-image, the
contact sheet, and the feature_tracker node's opt-in ~/debug_image in rqt_image_view or Foxglove).

Drawn (colours BGR, `COLOURS`): each found dot circled and numbered (its index in the target, green),
the model reprojected from the pose (+, red), each blob the frame did not use as a dot in a square with
its reason (`TrackResult.rejected`, one colour per reason: `REJECTION_COLOURS`; their counts by reason
along the bottom line), the desired features
s* when given (diamonds numbered like the dots, magenta), the image bounds of the visibility constraint
(3.22) when given (yellow), and the status with its reason on the first line (red). The desired features
and the bounds are undistorted pixels (as the controller uses them), drawn where they are in the
(distorted) image.
"""
from typing import Optional, Sequence

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.vision.dot_measurement import REJECTIONS
from socovs_ros.vision.tracker import DotTracker, TrackResult

COLOURS = {'found': (0, 200, 0), 'model': (0, 0, 255), 'status': (0, 0, 255), 'desired': (255, 0, 255),
           'bounds': (0, 255, 255)}
#: One colour per reason a blob was rejected: shape and size (oranges, cyans), by the tracker (blues).
REJECTION_COLOURS = dict(zip(REJECTIONS, (
    (0, 128, 255), (0, 64, 160), (128, 128, 128), (255, 255, 0), (160, 160, 0), (200, 200, 80),
    (255, 128, 128), (255, 0, 0), (128, 0, 255), (255, 160, 0))))
REJECTED_HALF_SIDE_PX = 5
#: Reasons the tracker gives (not the detection's shape tests): always tagged beside their blob.
TRACKER_REJECTIONS = ('unmeasured', 'extra', 'area', 'unordered')
#: More rejected blobs than this (a busy background): only those of TRACKER_REJECTIONS are tagged, the
#: others only framed; the counts by reason are along the bottom line.
MAX_TAGGED = 12
#: Points per edge of the bounds rectangle (a curve in a distorted image).
BOUNDS_SAMPLES = 16


def debug_image(image: np.ndarray, result: TrackResult, tracker: DotTracker,
                desired_px: Optional[Sequence[float]] = None,
                bounds_px: Optional[Sequence[float]] = None) -> np.ndarray:
    """The image with what the tracker found and rejected drawn on it, and the desired features
    ([u1, v1, ...]) and image bounds ([u_min, v_min, u_max, v_max]) when given (undistorted px)."""
    canvas = _colour_canvas(image)
    if bounds_px is not None and len(bounds_px) == 4:
        _draw_bounds(canvas, tracker.camera, bounds_px)
    few = len(result.rejected) <= MAX_TAGGED
    for u, v, tag in result.rejected:
        _draw_rejected(canvas, u, v, tag, few or tag in TRACKER_REJECTIONS)
    _draw_legend(canvas, result.rejected)
    if desired_px is not None and len(desired_px) >= 2:
        desired = _distorted(tracker.camera, np.asarray(desired_px, dtype=float).reshape(-1, 2))
        for i, point in enumerate(desired):
            _label(canvas, point, str(i), COLOURS['desired'], marker=cv2.MARKER_DIAMOND, offset=(8, 14))
    for i, (u, v) in enumerate(result.image_points_px):
        if not result.lost[i]:
            centre = (int(round(u)), int(round(v)))
            cv2.circle(canvas, centre, 6, COLOURS['found'], 1, cv2.LINE_AA)
            cv2.putText(canvas, str(i), (centre[0] + 8, centre[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        COLOURS['found'], 1, cv2.LINE_AA)
    if result.pose is not None:
        for u, v in tracker.project(result.pose.T_camera_target):
            cv2.drawMarker(canvas, (int(round(u)), int(round(v))), COLOURS['model'], cv2.MARKER_CROSS, 10, 1)
    cv2.putText(canvas, result.status + (f': {result.reason}' if result.reason else ''), (5, 15),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, COLOURS['status'], 1, cv2.LINE_AA)
    return canvas


def check_overlays(desired_px, bounds_px, n_points: int) -> None:
    """ConfigError (one line) unless the desired features are unset or 2 finite numbers per target point
    and the bounds unset or an ordered box [u_min, v_min, u_max, v_max]."""
    desired, bounds = list(desired_px or ()), list(bounds_px or ())
    if desired and (len(desired) != 2 * n_points or not np.isfinite(desired).all()):
        raise ConfigError(f'debug_desired_features: expected [] or {2 * n_points} finite numbers '
                          f'(u, v per target point), got {len(desired)}')
    if bounds and (len(bounds) != 4 or not np.isfinite(bounds).all() or not
                   (bounds[0] < bounds[2] and bounds[1] < bounds[3])):
        raise ConfigError(f'debug_image_bounds: expected [] or [u_min, v_min, u_max, v_max] with u_min < '
                          f'u_max and v_min < v_max, got {bounds}')


def _colour_canvas(image: np.ndarray) -> np.ndarray:
    """A bgr8 copy of a tracker input image (any depth; yuv422: its luma)."""
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)
    if image.ndim == 3 and image.shape[2] == 2:
        image = np.ascontiguousarray(image[..., 1])
    return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else \
        np.ascontiguousarray(image[..., :3])


def _draw_rejected(canvas: np.ndarray, u: float, v: float, tag: str, tagged: bool) -> None:
    """A square around a rejected blob and (`tagged`) its reason beside it, in the reason's colour."""
    colour = REJECTION_COLOURS.get(tag, (255, 255, 255))
    x, y, r = int(round(u)), int(round(v)), REJECTED_HALF_SIDE_PX
    cv2.rectangle(canvas, (x - r, y - r), (x + r, y + r), colour, 1, cv2.LINE_8)
    if tagged:
        cv2.putText(canvas, tag, (x + r + 2, y + r), cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1, cv2.LINE_AA)


def _draw_legend(canvas: np.ndarray, rejected: list) -> None:
    """The count of rejected blobs by reason, each in its colour, along the bottom line."""
    counts = {}
    for *_, tag in rejected:
        counts[tag] = counts.get(tag, 0) + 1
    x, y = 5, canvas.shape[0] - 6
    for tag in sorted(counts, key=lambda t: -counts[t]):
        text = f'{counts[tag]} {tag}'
        colour = REJECTION_COLOURS.get(tag, (255, 255, 255))
        cv2.putText(canvas, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1, cv2.LINE_8)
        x += cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.35, 1)[0][0] + 8


def _label(canvas: np.ndarray, point: np.ndarray, text: str, colour: tuple, marker: int,
           offset: tuple) -> None:
    if not np.isfinite(point).all():
        return
    x, y = int(round(point[0])), int(round(point[1]))
    cv2.drawMarker(canvas, (x, y), colour, marker, 12, 1, cv2.LINE_8)
    cv2.putText(canvas, text, (x + offset[0], y + offset[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1,
                cv2.LINE_AA)


def _draw_bounds(canvas: np.ndarray, camera: PinholeCamera, bounds_px: Sequence[float]) -> None:
    """The rectangle [u_min, v_min, u_max, v_max] (undistorted px) where it lies in the image."""
    u0, v0, u1, v1 = (float(b) for b in bounds_px)
    s = np.linspace(0.0, 1.0, BOUNDS_SAMPLES, endpoint=False)
    corners = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1], [u0, v0]])
    outline = np.vstack([a + s[:, None] * (b - a) for a, b in zip(corners[:-1], corners[1:])])
    points = _distorted(camera, outline)
    points = np.round(points[np.isfinite(points).all(axis=1)]).astype(np.int32)
    cv2.polylines(canvas, [points.reshape(-1, 1, 2)], True, COLOURS['bounds'], 1, cv2.LINE_8)


def _distorted(camera: PinholeCamera, points_px: np.ndarray) -> np.ndarray:
    """Undistorted pixels (n, 2) where they appear in the camera's (distorted) image."""
    if not camera.has_distortion:
        return points_px
    return camera.normalized_to_pixel(camera.distort_normalized(camera.pixel_to_normalized(points_px)))
