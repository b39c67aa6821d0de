"""Dot order: which measured blob is which target dot.

By a prior (`order_by_prior`: predicted image positions, from the previous frame or a pose hint,
first moved onto the blobs by `shift_to_candidates`): the nearest blob within half the distance to
the neighbouring prediction, when every other one there is clearly farther (a logo or another
target's dot beside a dot: the ratio test of feature matching).
By size (`SizeOrder`, dots of distinct diameters, no prior): blobs sorted by area, checked against
the sizes that the pose of that order predicts; when that fails, every order of up to
MAX_POINTS_FOR_ORDER_SEARCH dots is tried and only a unique fit is accepted. More blobs than dots (a
dot-like logo): every subset in size order, and only a unique fit is accepted (a second copy of the
target fits too: ambiguous).
"""
import math
import statistics
from itertools import combinations, permutations
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.vision.pose_estimation import estimate_pose, undistort_pixels
from socovs_ros.vision.projected_circle import circle_conics, conic_areas
from socovs_ros.vision.target import DotTarget

#: Order candidates tried when the sizes alone do not give a consistent order (all n! orders).
MAX_POINTS_FOR_ORDER_SEARCH = 5
#: More blobs than dots: every subset of the dots' number is tried in size order, up to this many
#: (15: 4 dots among 6 blobs, about 15 ms).
MAX_SUBSETS = 15
#: By a prior, the nearest blob is the dot when the second nearest is at least this many times farther
#: from the prediction, plus MATCH_SLACK_PX.
MATCH_RATIO = 2.0
MATCH_SLACK_PX = 3.0
#: A prior is moved onto the blobs by at most this many times the median half-spacing of its dots.
MAX_SHIFT_GATES = 6.0


def order_by_prior(candidates: list, predicted: np.ndarray):
    """(blobs in target order, None where not found, '') from predicted positions; (None, reason)
    when a prediction has several blobs about as near (a blob is within the gate of one prediction at
    most: the gates are half the distances between predictions)."""
    gates = prediction_gates(predicted)
    blobs = []
    for i, p in enumerate(predicted):
        near = sorted((float(np.linalg.norm(b.centroid - p)), k) for k, b in enumerate(candidates))
        near = [(d, k) for d, k in near if d < gates[i]]
        if len(near) > 1 and near[1][0] < MATCH_RATIO * near[0][0] + MATCH_SLACK_PX:
            return None, (f'{len(near)} blobs near the predicted position of dot {i} '
                          f'({near[0][0]:.1f} and {near[1][0]:.1f} px away)')
        blobs.append(candidates[near[0][1]] if near else None)
    return blobs, ''


def shift_to_candidates(candidates: list, predicted: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The predicted positions moved by the shortest translation that brings every one `inside` the
    image within its gate of a blob, if they are not there already (a prior a few frames old, the target
    moved since: unmoved, each prediction would take its neighbour's blob, the order shifted along the
    target's rows); unmoved when no translation does (the target is hidden: a part of another copy is
    not taken). Tried: the translations that put one predicted dot on one blob, at most MAX_SHIFT_GATES
    gates long."""
    if not candidates or inside.sum() < 2:
        return predicted
    points, blobs = predicted[inside], np.array([b.centroid for b in candidates])
    gates = np.array(prediction_gates(predicted))[inside]
    shifts = (blobs[None, :, :] - points[:, None, :]).reshape(-1, 2)
    shifts = np.vstack(([[0.0, 0.0]], shifts[np.hypot(*shifts.T) <= MAX_SHIFT_GATES * np.median(gates)]))
    inliers = np.concatenate([_inliers(points + chunk[:, None, :], blobs, gates)
                              for chunk in np.array_split(shifts, max(1, len(shifts) // 256))])
    if inliers.max() < len(points) or inliers[0] == len(points):
        return predicted  # no translation brings every dot onto a blob (the target is hidden), or none needed
    best = np.flatnonzero(inliers == inliers.max())
    return predicted + shifts[best[np.argmin(np.hypot(*shifts[best].T))]]


def _inliers(moved: np.ndarray, blobs: np.ndarray, gates: np.ndarray) -> np.ndarray:
    """(s,) how many of the s sets of moved points (s, n, 2) have a blob (m, 2) within their gate (n,)."""
    nearest = np.min(np.sum((moved[:, :, None, :] - blobs[None, None, :, :]) ** 2, axis=3), axis=2)
    return np.sum(nearest < gates[None, :] ** 2, axis=1)


def prediction_gates(predicted: np.ndarray) -> list:
    """Half the distance from each predicted dot to its nearest neighbour: a blob within it is unique
    (inf for a dot without a finite prediction or neighbour). A few points: plain Python."""
    points = predicted.tolist()
    gates = []
    for i, (x, y) in enumerate(points):
        distances = [math.hypot(u - x, v - y) for j, (u, v) in enumerate(points) if j != i]
        finite = [d for d in distances if math.isfinite(d)]     # NaN: this dot or the other one is lost
        gates.append(0.5 * min(finite) if finite else math.inf)
    return gates


def predicted_areas(target: DotTarget, camera: PinholeCamera, points: np.ndarray,
                    T_camera_target: Optional[np.ndarray]) -> Optional[np.ndarray]:
    """Image areas (px², undistorted) of the dots for points in target order. Planar target: from
    the plane-to-image homography of the points (area scale det H / w³), which needs no intrinsics
    nor pose, so a miscalibrated camera still orders the dots; otherwise from the pose (image conics)."""
    areas = np.pi * (target.dot_diameters / 2) ** 2
    if target.planar:
        if len(points) == 4:      # exactly determined: the direct solution, 10x cheaper
            H = cv2.getPerspectiveTransform(target.plane_coordinates.astype(np.float32),
                                            points.astype(np.float32))
        else:
            H, _ = cv2.findHomography(target.plane_coordinates, points, 0)
        if H is None:
            return None
        w = H[2, :2] @ target.plane_coordinates.T + H[2, 2]
        return areas * np.abs(np.linalg.det(H)) / np.abs(w) ** 3
    conics = circle_conics(camera.matrix, T_camera_target, target.points, target.dot_axes,
                           target.dot_diameters / 2)
    return conic_areas(conics) if np.all(np.isfinite(conics)) else None


class SizeOrder:
    """Orders blobs of a target with distinct dot sizes (`DotTarget.distinct_sizes`) by their areas."""

    def __init__(self, target: DotTarget, pose_method: str, max_reprojection_error: float):
        self.target = target
        self.pose_method = pose_method
        self.max_reprojection_error = max_reprojection_error
        d = np.sort(target.dot_diameters)
        self._size_tolerance = float(np.log(np.min(d[1:] / d[:-1])))   # half the smallest step of log(area)

    def order(self, candidates: list, camera: PinholeCamera):
        """(blobs in target order, their pose T_camera_target, '') from their sizes, checked against
        the sizes the pose predicts; (None, None, reason) when no order or several fit."""
        n = len(self.target.points)
        if len(candidates) > n:
            return self._subset(candidates, camera)
        by_area = sorted(range(n), key=lambda k: candidates[k].area)
        first = [None] * n
        for model_index, blob_index in zip(np.argsort(self.target.dot_diameters), by_area):
            first[model_index] = candidates[blob_index]
        pose = self._pose_of_order(first, camera)
        if pose is not None:
            return first, pose, ''
        if n > MAX_POINTS_FOR_ORDER_SEARCH:
            return None, None, 'the dot sizes do not fit the target in size order'
        fitting = [(list(order), pose) for order in permutations(candidates)
                   for pose in [self._pose_of_order(list(order), camera)] if pose is not None]
        if len(fitting) == 1:
            return fitting[0][0], fitting[0][1], ''
        if not fitting:
            return None, None, 'no order of the dots fits the target (sizes and geometry)'
        return None, None, f'{len(fitting)} orders of the dots fit the target'

    def _subset(self, candidates: list, camera: PinholeCamera):
        """`order` for more candidates than dots: the one subset whose size order fits."""
        n, m = len(self.target.points), len(candidates)
        if math.comb(m, n) > MAX_SUBSETS:
            return None, None, f'found {m} dot-like blobs for {n} target dots: too many sets to try'
        rank = np.argsort(np.argsort(self.target.dot_diameters))
        fitting = []
        for subset in combinations(sorted(candidates, key=lambda b: b.area), n):
            blobs = [subset[r] for r in rank]
            pose = self._pose_of_order(blobs, camera)
            if pose is not None:
                fitting.append((blobs, pose))
        if len(fitting) == 1:
            return fitting[0][0], fitting[0][1], ''
        return None, None, (f'found {m} dot-like blobs for {n} target dots: {len(fitting)} sets of them fit '
                            'the target')

    def _pose_of_order(self, blobs: list, camera: PinholeCamera) -> Optional[np.ndarray]:
        """The pose T_camera_target of blobs in this order if it reprojects them well and predicts their
        relative areas within half a size step; else None. (Planar targets: the sizes are checked
        first, they need no pose.)"""
        centroids = np.array([b.centroid for b in blobs])
        points, jacobian_det = undistort_pixels(camera, centroids, with_area_scale=True)
        areas = np.array([b.area for b in blobs]) * jacobian_det
        planar = self.target.planar
        if planar and not self._sizes_fit(areas, predicted_areas(self.target, camera, points, None)):
            return None
        pose = estimate_pose(points, self.target.points, camera, method=self.pose_method,    # refined once
                             planar=self.target.planar, refine=False,                  # the order is known
                             max_relative_error=self.max_reprojection_error)
        if pose is None or pose.failure:
            return None
        if not planar:
            predicted = predicted_areas(self.target, camera, points, pose.T_camera_target)
            if not self._sizes_fit(areas, predicted):
                return None
        return pose.T_camera_target

    def _sizes_fit(self, areas: np.ndarray, predicted: Optional[np.ndarray]) -> bool:
        """The measured areas are the predicted ones within half a size step, up to a common scale (blur,
        threshold, focal length errors cancel)."""
        if predicted is None:
            return False
        mismatch = np.log(areas / predicted)
        mismatch -= statistics.median(mismatch.tolist())
        return bool(np.all(np.abs(mismatch) < self._size_tolerance))
