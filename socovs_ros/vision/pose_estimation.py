"""Target pose from image points: solvePnP (IPPE for planar targets, SQPnP otherwise) or a homography.

Methods: 'auto' (IPPE if the target is planar, else SQPnP), 'ippe' (cv2.SOLVEPNP_IPPE_SQUARE for the
4 corners of a square marker in its tag frame: vision.fiducial), 'homography' (decomposition of
the plane-to-image homography, as the paper's PBVS does), 'sqpnp', 'iterative' (Levenberg-Marquardt
from the previous pose, or from SQPnP without one). Every method but 'homography' ends with a
Levenberg-Marquardt refinement of the chosen solution's reprojection error (`_refine`, on
cv2.projectPoints: cheaper than cv2.solvePnPRefineLM, which costs about 80 µs whatever the start).

Coplanar points may lie in any plane of the target frame (Corke's IBVS example has its square at
z = 3 m): IPPE and the homography work in the points' own plane frame (`plane_frame`: z = 0 there)
and the pose is mapped back to the target frame. Every returned pose is checked: its RMS reprojection
error must be at most MAX_RELATIVE_REPROJECTION_ERROR times the points' RMS distance from their
centroid; when IPPE's best solution fails it SQPnP's solutions are tried too, and a pose that still
fails says why in `PoseEstimate.failure` (the tracker reports it `lost`, the simulator `pose_failed`).
"""
import math
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, points_in_frame, theta_u, transform
from socovs_ros.vision.camera_info import undistort_points

POSE_METHODS = ('auto', 'ippe', 'homography', 'sqpnp', 'iterative')
#: IPPE's two solutions count as equally good (then continuity decides) when the second one's RMS
#: reprojection error is below 2 × the first one's + this many pixels.
IPPE_AMBIGUITY_PX = 0.1
#: Pose refinement stops when the steps still to come would move the image points by less than this
#: (RMS, pixels; estimated from the shrinking of the last two steps) ...
REFINE_REMAINING_PX = 1e-3
#: ... or after this many tries.
MAX_REFINE_STEPS = 10
#: A pose fails its check when its RMS reprojection error exceeds this fraction of the image points'
#: RMS distance from their centroid (0.15: a 30 % anisotropic focal error on a square gives about 0.08,
#: a wrong dot order or a pose in the wrong frame 0.3 and more).
MAX_RELATIVE_REPROJECTION_ERROR = 0.15
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)


@dataclass
class PoseEstimate:
    """The target in the camera optical frame, with each point's depth and the RMS reprojection error."""

    T_camera_target: np.ndarray   # 4x4
    depths_m: np.ndarray          # (n,) Z of each target point in the camera frame
    reprojection_error_px: float
    failure: str = ''             # why the pose fails its reprojection check ('' when it passes)


def is_planar(points: np.ndarray, tol: float = 1e-6) -> bool:
    """True when the points (n, 3) lie on one plane."""
    centred = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    return np.linalg.svd(centred, compute_uv=False)[-1] <= tol * max(1.0, np.abs(centred).max())


def is_ippe_square(points: np.ndarray) -> bool:
    """True for the 4 corners of a square in cv2.SOLVEPNP_IPPE_SQUARE's layout: (-h, h, 0), (h, h, 0),
    (h, -h, 0), (-h, -h, 0)."""
    if points.shape != (4, 3) or not points[0, 1] > 0:
        return False
    h = points[0, 1]
    return bool(np.allclose(points, [[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]], atol=1e-12))


def plane_frame(points: np.ndarray) -> np.ndarray:
    """T_target_plane: origin at the centroid of coplanar points (n, 3), z along their normal."""
    centroid = points.mean(axis=0)
    axes = np.linalg.svd(points - centroid)[2]
    R = axes.T
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    return transform(R, centroid)


def undistort_pixels(camera: PinholeCamera, image_px: np.ndarray, with_area_scale: bool = False):
    """Undistorted pixels of distorted ones (n, 2) (cv2.undistortPoints, P = K), and with_area_scale
    the local area scale of the mapping (n,) (else None)."""
    if not camera.has_distortion:
        return image_px.copy(), np.ones(len(image_px)) if with_area_scale else None
    pts = image_px if not with_area_scale else np.concatenate(
        (image_px, image_px + [1.0, 0.0], image_px + [0.0, 1.0]))
    out = undistort_points(camera, pts.reshape(-1, 2), _UNDISTORT_CRITERIA)
    n = len(image_px)
    if not with_area_scale:
        return out, None
    du, dv = out[n:2 * n] - out[:n], out[2 * n:] - out[:n]
    return out[:n], np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0])


def relative_error_limit(points_px: np.ndarray, fraction: float) -> float:
    """Largest acceptable RMS reprojection error (px) for these image points: `fraction` of their RMS
    distance from their centroid (so it scales with the target's size in the image)."""
    centred = points_px - points_px.sum(axis=0) / len(points_px)
    return fraction * math.sqrt(float(np.vdot(centred, centred)) / len(points_px))


def _evaluate(T: np.ndarray, model: np.ndarray, image: np.ndarray, camera: PinholeCamera):
    """Depths (n,) of the model points and their RMS reprojection error (px) for a pose."""
    p = model @ T[:3, :3].T + T[:3, 3]
    residual = p[:, :2] / p[:, 2:3] * (camera.fx, camera.fy) + (camera.cx, camera.cy) - image
    return p[:, 2], float(np.sqrt((residual * residual).sum() / len(image)))


def _pose_from_homography(model: np.ndarray, image: np.ndarray, camera: PinholeCamera):
    """Pose of a planar target from the homography of its plane (Zhang's decomposition)."""
    T_target_plane = plane_frame(model)
    plane_xy = points_in_frame(T_target_plane, model)[:, :2]
    H, _ = cv2.findHomography(plane_xy, camera.pixel_to_normalized(image), 0)
    if H is None:
        return []
    scale = 2.0 / (np.linalg.norm(H[:, 0]) + np.linalg.norm(H[:, 1]))
    if H[2, 2] < 0:     # the plane's origin must be in front of the camera
        scale = -scale
    r1, r2, t = H[:, 0] * scale, H[:, 1] * scale, H[:, 2] * scale
    U, _, Vt = np.linalg.svd(np.column_stack((r1, r2, np.cross(r1, r2))))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return [transform(R, t) @ invert_transform(T_target_plane)]


def _candidates(model, image, camera, method, previous):
    """Pose candidates (4x4) of a method, before refinement."""
    K = camera.matrix
    obj, img = model.reshape(-1, 1, 3), image.reshape(-1, 1, 2)
    if method == 'homography':
        return _pose_from_homography(model, image, camera)
    if method == 'iterative' and previous is not None:
        rvec = cv2.Rodrigues(previous[:3, :3])[0]
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, rvec, previous[:3, 3].reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        return [transform(cv2.Rodrigues(rvec)[0], tvec.reshape(3))] if ok else []
    if method == 'ippe' and is_ippe_square(model):
        return _solve_pnp(obj, img, K, cv2.SOLVEPNP_IPPE_SQUARE) or \
            _solve_pnp(obj, img, K, cv2.SOLVEPNP_SQPNP)
    if method == 'ippe':        # in the points' plane frame (z = 0 there, as IPPE requires), then back
        T_target_plane = plane_frame(model)
        plane_points = points_in_frame(T_target_plane, model)
        plane_points[:, 2] = 0.0
        poses = [T @ invert_transform(T_target_plane)
                 for T in _solve_pnp(plane_points.reshape(-1, 1, 3), img, K, cv2.SOLVEPNP_IPPE)]
        # IPPE gives NaN for exactly fronto-parallel views
        return poses or _candidates(model, image, camera, 'sqpnp', previous)
    return _solve_pnp(obj, img, K, cv2.SOLVEPNP_SQPNP)


def _solve_pnp(obj: np.ndarray, img: np.ndarray, K: np.ndarray, flag: int) -> list:
    """The finite solutions (4x4) of cv2.solvePnPGeneric with this flag."""
    try:
        ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, None, flags=flag)
    except cv2.error:
        return []
    return [transform(cv2.Rodrigues(r)[0], t.reshape(3)) for r, t in zip(rvecs, tvecs)
            if np.isfinite(r).all() and np.isfinite(t).all()] if ok else []


def _refine(T: np.ndarray, model, image, camera):
    """Levenberg-Marquardt on the reprojection error from T: (pose, depths, RMS error px).

    Steps of (rvec, tvec) from the Gauss-Newton normal equations (cv2.projectPoints gives the
    residual and its Jacobian in one call), damped by λ diag(JᵀJ): λ starts at 0 and grows tenfold
    whenever a step would not lower the error (the step is then not taken). Stops when the steps
    still to come would move the image points by less than REFINE_REMAINING_PX RMS: m²/(m' - m) for
    a step moving them by m after one moving them by m' (geometric convergence at the rate m/m'), or
    after MAX_REFINE_STEPS tries.
    """
    K, n = camera.matrix, len(model)
    rvec, tvec = cv2.Rodrigues(T[:3, :3])[0][:, 0], T[:3, 3].copy()
    observed = image.ravel()                                   # u0, v0, u1, v1, ...
    projected, jacobian = cv2.projectPoints(model, rvec, tvec, K, None)
    residual = projected.ravel() - observed
    cost, damping, normal, motion = float(residual @ residual), 0.0, None, None
    for _ in range(MAX_REFINE_STEPS):
        if normal is None:
            J = jacobian[:, :6]                                # d(residual)/d(rvec, tvec)
            normal, gradient = J.T @ J, J.T @ residual
        damped = normal + damping * np.diag(normal.diagonal()) if damping else normal
        solved, step = cv2.solve(damped, -gradient[:, None], flags=cv2.DECOMP_CHOLESKY)
        if not solved:
            break
        step = step[:, 0]
        candidate_r, candidate_t = rvec + step[:3], tvec + step[3:]
        projected, candidate_jacobian = cv2.projectPoints(model, candidate_r, candidate_t, K, None)
        candidate = projected.ravel() - observed
        candidate_cost = float(candidate @ candidate)
        if candidate_cost > cost:
            damping = max(10.0 * damping, 1e-3)
            continue
        rvec, tvec, residual, cost = candidate_r, candidate_t, candidate, candidate_cost
        jacobian, damping, normal = candidate_jacobian, 0.1 * damping, None
        last, motion = motion, math.sqrt(max(-(step @ gradient), 0.0) / n)   # -step·gradient = |J step|²
        if last is None:
            remaining = motion                                # no rate yet: as much again
        else:
            remaining = motion * motion / (last - motion) if motion < last else math.inf
        if remaining < REFINE_REMAINING_PX:
            break
    R = cv2.Rodrigues(rvec)[0]
    return transform(R, tvec), model @ R[2] + tvec[2], math.sqrt(cost / n)


def _inputs(points_px, target_points):
    image = np.ascontiguousarray(points_px, dtype=np.float64).reshape(-1, 2)
    model = np.ascontiguousarray(target_points, dtype=np.float64).reshape(-1, 3)
    usable = image.shape[0] >= 4 and image.shape[0] == model.shape[0] and np.all(np.isfinite(image))
    return image, model, usable


def estimate_pose(points_px: np.ndarray, target_points: np.ndarray, camera: PinholeCamera,
                  previous: Optional[np.ndarray] = None, method: str = 'auto',
                  planar: Optional[bool] = None, refine: bool = True,
                  max_relative_error: float = MAX_RELATIVE_REPROJECTION_ERROR) -> Optional[PoseEstimate]:
    """Pose of the target from undistorted pixel points in target order; None if it cannot be estimated.

    `previous` (T_camera_target of the last frame) resolves IPPE's two-fold ambiguity when both
    solutions reproject about equally well, and starts the 'iterative' method. `planar`: whether
    the target points are coplanar (None: find out). refine=False skips the final refinement. The
    returned pose's `failure` says why it fails the reprojection check (`pose_failure`), if it does.
    """
    if method not in POSE_METHODS:
        raise ConfigError(f'pose method: expected one of {", ".join(POSE_METHODS)}, got {method!r}')
    image, model, usable = _inputs(points_px, target_points)
    if not usable:
        return None
    planar = is_planar(model) if planar is None else planar
    if method == 'auto':
        method = 'ippe' if planar else 'sqpnp'
    if method in ('ippe', 'homography') and not planar:
        raise ConfigError(f'pose method: {method} needs coplanar target points')
    limit = relative_error_limit(image, max_relative_error)
    candidates = _ranked(_candidates(model, image, camera, method, previous), model, image, camera)
    if method == 'ippe' and (not candidates or candidates[0].reprojection_error_px > limit):
        candidates = _ranked(_candidates(model, image, camera, 'sqpnp', previous), model, image, camera) \
            + candidates
        candidates.sort(key=lambda c: c.reprojection_error_px)
    if not candidates:
        return None
    best = candidates[0]
    if previous is not None and len(candidates) > 1 and \
            candidates[1].reprojection_error_px < 2.0 * best.reprojection_error_px + IPPE_AMBIGUITY_PX:
        # both reproject about equally well: keep the solution continuous with the previous pose
        change = [np.linalg.norm(theta_u(previous[:3, :3].T @ c.T_camera_target[:3, :3]))
                  for c in candidates[:2]]
        best = candidates[0] if change[0] <= change[1] else candidates[1]
    if refine and method != 'homography':
        best = PoseEstimate(*_refine(best.T_camera_target, model, image, camera))
    best.failure = pose_failure(best, limit)
    return best


def _ranked(poses: list, model: np.ndarray, image: np.ndarray, camera: PinholeCamera) -> list:
    """PoseEstimates of the poses that put every point in front of the camera, best reprojection first."""
    candidates = []
    for T in poses:
        depths, error = _evaluate(T, model, image, camera)
        if np.all(depths > 0):
            candidates.append(PoseEstimate(T, depths, error))
    return sorted(candidates, key=lambda c: c.reprojection_error_px)


def pose_failure(estimate: PoseEstimate, limit_px: float) -> str:
    """Why a pose estimate is not to be used ('' when it is): not finite, or its RMS reprojection error
    above limit_px (`relative_error_limit`)."""
    if not math.isfinite(float(estimate.T_camera_target.sum()) + float(estimate.depths_m.sum())):
        return 'pose estimate is not finite'       # a NaN or an infinity anywhere makes the sum so
    if not estimate.reprojection_error_px <= limit_px:
        return (f'pose reprojection error {estimate.reprojection_error_px:.2f} px above '
                f'{limit_px:.2f} px')
    return ''


def refine_pose(points_px: np.ndarray, target_points: np.ndarray, camera: PinholeCamera,
                T_camera_target: np.ndarray,
                max_relative_error: float = MAX_RELATIVE_REPROJECTION_ERROR) -> Optional[PoseEstimate]:
    """Levenberg-Marquardt refinement (`_refine`) of a pose for new image points; None if unusable.
    Its `failure` is that of the reprojection check at max_relative_error (`pose_failure`)."""
    image, model, usable = _inputs(points_px, target_points)
    if not usable:
        return None
    refined = PoseEstimate(*_refine(T_camera_target, model, image, camera))
    refined.failure = pose_failure(refined, relative_error_limit(image, max_relative_error))
    return refined
