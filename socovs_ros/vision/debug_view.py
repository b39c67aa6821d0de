"""The tracker's result drawn on its image: what a user looks at first (socovs-track --debug-image, the
contact sheet, and the feature_tracker node's opt-in ~/debug_image in rqt_image_view or Foxglove).

Each found dot circled and numbered (its index in the target), the model reprojected from the pose (+),
and the status with its reason on the first line.
"""
import cv2
import numpy as np

from socovs_ros.vision.tracker import DotTracker, TrackResult


def debug_image(image: np.ndarray, result: TrackResult, tracker: DotTracker) -> np.ndarray:
    """The image with each found dot circled and numbered, and the model reprojected from the pose (+)."""
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)
    if image.ndim == 3 and image.shape[2] == 2:      # yuv422: its luma
        image = np.ascontiguousarray(image[..., 1])
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else \
        np.ascontiguousarray(image[..., :3])
    for i, (u, v) in enumerate(result.image_points_px):
        if not result.lost[i]:
            centre = (int(round(u)), int(round(v)))
            cv2.circle(canvas, centre, 6, (0, 200, 0), 1, cv2.LINE_AA)
            cv2.putText(canvas, str(i), (centre[0] + 8, centre[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 200, 0), 1, cv2.LINE_AA)
    if result.pose is not None:
        for u, v in tracker.project(result.pose.T_camera_target):
            cv2.drawMarker(canvas, (int(round(u)), int(round(v))), (0, 0, 255), cv2.MARKER_CROSS, 10, 1)
    cv2.putText(canvas, result.status + (f': {result.reason}' if result.reason else ''), (5, 15),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1, cv2.LINE_AA)
    return canvas
