"""Marker tracker: the 4 corners and the pose of a fiducial target (vision.fiducial) in every image.

One frame (`FiducialTracker.process`), with the dot tracker's image checks, result and pose gates:
1. check the image (type, size, encoding, exposure) -> 'bad_image' with a reason;
2. detect the markers of the target's family (cv2.aruco.ArucoDetector, no corner refinement of its
   own) and keep those of the target's id: the id fixes the corner order, other markers are ignored.
   None -> 'lost'; several (copies of the target) -> the one nearest the prior (last frame or pose
   hint), without a prior 'ambiguous';
3. refine the 4 outer corners to sub-pixel: each as the intersection of two of the square's edges, each
   edge a line fitted to sub-pixel points of profiles across it (sampled at pixel coordinates whose
   pixel centres are integers: the convention of core.camera and of the renderer), undistorted.
   cv2.cornerSubPix was measured 0.3 px off on the renders of tilted markers (a convex corner's
   gradients are not those of two straight edges near its tip), the edge lines 0.02 px;
4. the pose by IPPE of the square (pose_estimation.estimate_pose: cv2.SOLVEPNP_IPPE_SQUARE for these
   4 points), the ambiguity resolved by the prior, with the same reprojection check as for dots.
"""
import time
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.vision.fiducial import FiducialTarget
from socovs_ros.vision.pose_estimation import estimate_pose, undistort_pixels
from socovs_ros.vision.tracker import DotTracker, TrackerOptions, TrackResult, _ms, check_options

#: Edge profiles reach this far to either side of the edge, in the marker's smallest cell in the image
#: (inside: the black border cell, no inner bit; outside: the quiet zone, at least a cell) ...
EDGE_WINDOW_CELLS = 0.6
#: ... sampled this far apart (px) ...
EDGE_STEP_PX = 0.25
#: ... between these fractions of the edge's length (away from the corners, where the other edge is) ...
EDGE_SPAN = (0.15, 0.85)
#: ... each profile's levels from this many samples at either end ...
EDGE_END_SAMPLES = 3
#: ... and only profiles with at least this contrast (grey levels) are used.
MIN_EDGE_CONTRAST = 20.0
#: Rounds of edge fitting: the first along the detected quadrilateral, the next along the fitted lines.
EDGE_PASSES = 2


class FiducialTracker(DotTracker):
    """Tracks a FiducialTarget; the interface and the results of DotTracker (TrackerOptions: only the
    exposure checks' and the pose's options apply)."""

    def set_options(self, options: TrackerOptions) -> None:
        self.options = check_options(options, self.target)
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self.detector = cv2.aruco.ArucoDetector(self.target.dictionary, parameters)

    def _process(self, image: np.ndarray, encoding: str, pose_hint) -> TrackResult:
        start = time.perf_counter()
        gray, reason = self._check_image(image, encoding)
        reason = reason or self._check_exposure(gray)
        if reason:
            return self._result('bad_image', reason, start)
        prior = self._pose if pose_hint is None else np.asarray(pose_hint, dtype=float)
        corners, status, reason = self._find(gray, prior)
        if corners is None:
            self.reset()
            return self._result(status, reason, start)
        image_px, points = self._refine(gray, corners)
        if image_px is None:
            self.reset()
            return self._result('lost', 'marker edges not measured (too little contrast)', start)
        pose = estimate_pose(points, self.target.points, self.camera, prior, self.options.pose_method,
                             planar=True, max_relative_error=self.options.max_reprojection_error)
        if pose is None or pose.failure:
            self.reset()
            why = 'pose estimation failed' if pose is None else f'pose failed: {pose.failure}'
            return self._result('lost', why, start)
        self._last_px, self._pose = image_px, pose.T_camera_target
        return TrackResult('ok', '', points, np.zeros(4, dtype=bool), pose, _ms(start), image_px)

    def _find(self, gray: np.ndarray, prior: Optional[np.ndarray]) -> tuple:
        """(corners (4, 2) of the target's marker as detected, '', '') or (None, status, reason); the
        other markers in view are listed as rejected ('extra')."""
        found, ids, _ = self.detector.detectMarkers(gray)
        ids = [] if ids is None else ids.ravel().tolist()
        mine = [c.reshape(4, 2).astype(np.float64) for c, i in zip(found, ids) if i == self.target.id]
        self._rejected.extend((*c.reshape(4, 2).mean(axis=0).tolist(), 'extra')
                              for c, i in zip(found, ids) if i != self.target.id)
        name = f'marker {self.target.family} id {self.target.id}'
        if not mine:
            return None, 'lost', f'{name} not found' + (f' ({len(ids)} other markers)' if ids else '')
        if len(mine) == 1:
            return mine[0], '', ''
        if prior is None:
            return None, 'ambiguous', f'{len(mine)} markers {self.target.family} id {self.target.id}'
        predicted = self.project(prior)
        return min(mine, key=lambda c: float(np.nanmean(np.linalg.norm(c - predicted, axis=1)))), '', ''

    def _refine(self, gray: np.ndarray, corners: np.ndarray) -> tuple:
        """(distorted (4, 2), undistorted (4, 2)) corners: the intersections of the square's 4 edge lines,
        each fitted to sub-pixel edge points (`_edge_points`) undistorted; twice, the second time along
        the lines of the first."""
        image = gray.astype(np.float32)
        for _ in range(EDGE_PASSES):
            cell = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min() / self.target.cells
            lines = []
            for k in range(4):
                points = _edge_points(image, corners[k], corners[(k + 1) % 4], EDGE_WINDOW_CELLS * cell)
                points = undistort_pixels(self.camera, points)[0] if len(points) else points
                if len(points) < 2:
                    return None, None
                centre = points.mean(axis=0)
                normal = np.linalg.eigh(np.cov(points.T))[1][:, 0]     # total least squares line
                lines.append(np.array([normal[0], normal[1], -normal @ centre]))
            homogeneous = np.array([np.cross(lines[k - 1], lines[k]) for k in range(4)])
            undistorted = homogeneous[:, :2] / homogeneous[:, 2:3]
            xy = self.camera.pixel_to_normalized(undistorted)
            corners = self.camera.normalized_to_pixel(self.camera.distort_normalized(xy))
        return corners, undistorted


def _edge_points(image: np.ndarray, a: np.ndarray, b: np.ndarray, reach: float) -> np.ndarray:
    """Sub-pixel points (m, 2) of the straight step edge from a to b (between EDGE_SPAN of its length):
    on each profile across it (bilinear samples within ±reach px, EDGE_STEP_PX apart) the edge is where
    the area between the normalised profile and a unit step vanishes, exact for any blur that is
    symmetric about the edge. Profiles of too little contrast are left out."""
    length = float(np.linalg.norm(b - a))
    direction = (b - a) / length
    normal = np.array([-direction[1], direction[0]])
    along = np.linspace(EDGE_SPAN[0], EDGE_SPAN[1], max(int(length / 2), 4))
    across = np.arange(-reach, reach + EDGE_STEP_PX / 2, EDGE_STEP_PX)
    base = a + along[:, None] * (b - a)
    grid = base[:, None, :] + across[None, :, None] * normal
    profiles = cv2.remap(image, grid[..., 0].astype(np.float32), grid[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    ends = EDGE_END_SAMPLES
    first, last = profiles[:, :ends].mean(axis=1), profiles[:, -ends:].mean(axis=1)
    contrast = last - first
    keep = np.abs(contrast) >= MIN_EDGE_CONTRAST
    f = (profiles[keep] - first[keep, None]) / contrast[keep, None]
    area = ((f[:, 1:] + f[:, :-1]) / 2).sum(axis=1) * EDGE_STEP_PX      # ∫ f over the profile
    offset = across[-1] - area                                           # the step at s: ∫ f = s_end - s
    return base[keep] + offset[:, None] * normal


def make_tracker(target, camera: PinholeCamera, **options) -> DotTracker:
    """The tracker of a target: FiducialTracker for a marker, else DotTracker."""
    kind = FiducialTracker if isinstance(target, FiducialTarget) else DotTracker
    return kind(target, camera, **options)
