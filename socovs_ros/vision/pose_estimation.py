"""Target pose from image points: solvePnP (IPPE for planar targets, SQPnP otherwise)."""
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import transform, transform_points


@dataclass
class PoseEstimate:
    """The target in the camera optical frame, with each point's depth and the RMS reprojection error."""

    T_camera_target: np.ndarray   # 4x4
    depths_m: np.ndarray          # (n,) Z of each target point in the camera frame
    reprojection_error_px: float


def is_planar(points: np.ndarray, tol: float = 1e-6) -> bool:
    """True when the points (n, 3) lie on one plane."""
    centred = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    return np.linalg.svd(centred, compute_uv=False)[-1] <= tol * max(1.0, np.abs(centred).max())


def estimate_pose(points_px: np.ndarray, target_points: np.ndarray, camera: PinholeCamera,
                  previous: Optional[np.ndarray] = None) -> Optional[PoseEstimate]:
    """Pose of the target from undistorted pixel points in target order; None if it cannot be estimated."""
    image = np.ascontiguousarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
    model = np.ascontiguousarray(target_points, dtype=np.float64).reshape(-1, 1, 3)
    if image.shape[0] < 4 or not np.all(np.isfinite(image)):
        return None
    flag = cv2.SOLVEPNP_IPPE if is_planar(model.reshape(-1, 3)) else cv2.SOLVEPNP_SQPNP
    ok, rvecs, tvecs, errors = cv2.solvePnPGeneric(model, image, camera.matrix, None, flags=flag)
    if not ok or len(rvecs) == 0:
        return None
    candidates = [transform(cv2.Rodrigues(r)[0], t.reshape(3)) for r, t in zip(rvecs, tvecs)]
    costs = [float(e) for e in np.asarray(errors).reshape(-1)]
    if previous is not None and len(candidates) > 1 and abs(costs[0] - costs[1]) < 0.1:
        # nearly equal reprojection: keep the solution continuous with the previous pose
        costs = [np.linalg.norm(c[:3, :3] - previous[:3, :3]) for c in candidates]
    best = candidates[int(np.argmin(costs))]
    depths = transform_points(best, model.reshape(-1, 3))[:, 2]
    projected = camera.project(transform_points(best, model.reshape(-1, 3)), distort=False)
    rms = float(np.sqrt(np.mean(np.sum((projected - image.reshape(-1, 2)) ** 2, axis=1))))
    return PoseEstimate(best, depths, rms)
