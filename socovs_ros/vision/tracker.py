"""Dot tracker: follow the target's dots from frame to frame and estimate the pose.

Size: one tracking loop over one frame's state (prediction, windows, reacquisition, pose); the
measuring and ordering of dots are their own modules.

Dots are found and measured by `dot_measurement.DotMeasurer` and ordered by `dot_order`; this module
is the tracking loop.

One frame (`DotTracker.process`):
1. check the image (type, size, encoding; exposure: all black, saturated, flat) -> 'bad_image' with a
   reason; when tracking, the exposure is checked only if the whole frame has to be searched;
2. find the dots: when tracking, each one in a search window around its predicted position
   (constant velocity in the image), reading only the windows' pixels; else, and when a window
   misses a dot that should be in the image, in the whole frame (`DotMeasurer.detect`);
3. measure each dot's sub-pixel centroid (`DotMeasurer.measure`) and undistort it
   (cv2.undistortPoints, P = K);
4. order the dots like the target model (`dot_order`): by the prediction (previous frame or pose
   hint) when there is one, else by size (dots of distinct diameters), checked against the pose's
   predicted sizes;
5. estimate the pose and remove the perspective bias of each centroid (the centre of a circle's image
   ellipse is not the image of the circle's centre): when tracking, the bias at the last pose, then
   a Levenberg-Marquardt refinement from it (`refine_pose`); else `pose_estimation.estimate_pose`.
A dot that is not found is reported lost (NaN), never replaced by a guess.
"""
import math
import statistics
import time
from dataclasses import dataclass, field, fields, replace
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_points
from socovs_ros.vision.dot_measurement import DotMeasurer
from socovs_ros.vision.dot_order import (SizeOrder, order_by_prior, predicted_areas, prediction_gates,
                                         shift_to_candidates)
from socovs_ros.vision.encodings import ImageFormatError, to_mono8
from socovs_ros.vision.pose_estimation import (MAX_RELATIVE_REPROJECTION_ERROR, POSE_METHODS, PoseEstimate,
                                               estimate_pose, refine_pose, undistort_pixels)
from socovs_ros.vision.projected_circle import perspective_bias
from socovs_ros.vision.target import DotTarget

TRACK_STATUSES = ('ok', 'lost', 'ambiguous', 'bad_image')


@dataclass(frozen=True)
class TrackerOptions:
    """Tunables of the tracker (keyword arguments of DotTracker)."""

    pose_method: str = 'auto'               # see pose_estimation.POSE_METHODS
    threshold_offset: float = 20.0          # adaptive threshold: dot pixels are this far above the local mean
    block_size: Optional[int] = None        # adaptive threshold window (odd); None: half the image height
    min_contrast: float = 20.0              # grey levels between a dot's interior and its surroundings
    min_area_px: float = 12.0               # pixels of a blob at the threshold (12: a dot 4 px across)
    max_area_fraction: float = 0.25         # of the image
    min_circularity: float = 0.96           # area / area of the ellipse of equal second moments
    min_convexity: float = 0.8              # area / area of the convex hull (pixel steps of thin dots: ~0.85)
    max_axis_ratio: float = 4.0             # of that ellipse (4: a dot seen 75° off its normal)
    max_candidates: int = 64                # more dot-like blobs than this: the image is reported cluttered
    max_foreign_coverage: float = 0.35      # a pixel of the centroid's disc 1.5 px outside the dot this far
    #                                         towards the dot's level (a fraction of its contrast): something
    #                                         else is in the measurement, which would bias it: not used
    max_background_deviation: float = 0.25  # a ring pixel this far from the background plane (a fraction
    #                                         of the contrast) is not background
    min_background_fraction: float = 0.25   # of the ring around a dot measured beside something else
    #                                         (dot_segmentation): fewer background pixels and the dot is not
    #                                         measured (occluded, cluttered; a dot in a print's corner: ~0.4)
    max_diameter_mismatch_px: float = 0.6   # a dot's equivalent diameter this far from the pose's (relative
    #                                         to the median dot): reported lost (cut by an occluder)
    focal_uncertainty_rel: float = 0.2      # |f / f_true - 1| bound of the focal length (as the controller's
    #                                         uncertainty_focal_rel), below 1: a target that is not planar
    #                                         keeps a dot whose area fits the pose at a focal length within it
    edge_px: int = 3                        # the centroid disc reaches this far beyond the dot (edge, blur)
    ring_px: int = 3                        # width of the background ring around that disc
    search_margin_px: float = 1.5           # tracking: how far a dot may be off its predicted position
    max_reprojection_error: float = MAX_RELATIVE_REPROJECTION_ERROR   # RMS, over the dots' RMS distance
    #                                         from their centroid (image): above it the pose fails (the order
    #                                         or a detection is wrong)
    correct_perspective_bias: bool = True
    bias_iterations: int = 1
    max_saturated_fraction: float = 0.5

    def validate(self) -> 'TrackerOptions':
        if self.pose_method not in POSE_METHODS:
            raise ConfigError(f'pose_method: expected one of {", ".join(POSE_METHODS)}, '
                              f'got {self.pose_method!r}')
        size = self.block_size
        if size is not None and (not _is_integer(size) or size < 3 or size % 2 == 0):
            raise ConfigError(f'block_size: expected an odd integer >= 3, got {size!r}')
        if not (isinstance(self.focal_uncertainty_rel, (int, float)) and 0 <= self.focal_uncertainty_rel < 1):
            raise ConfigError(f'focal_uncertainty_rel: expected a number in [0, 1), got '
                              f'{self.focal_uncertainty_rel!r}')
        if not isinstance(self.correct_perspective_bias, bool):
            raise ConfigError(f'correct_perspective_bias: expected true or false, got '
                              f'{self.correct_perspective_bias!r}')
        for f in fields(self):
            if f.name in ('pose_method', 'block_size', 'correct_perspective_bias'):
                continue
            value, integer = getattr(self, f.name), f.type is int
            number = _is_integer(value) if integer else _is_integer(value) or isinstance(value, float)
            if not number or not value >= 0:
                raise ConfigError(f'{f.name}: expected {"an integer" if integer else "a number"} >= 0, '
                                  f'got {value!r}')
        return self


def check_options(options: TrackerOptions, target: DotTarget) -> TrackerOptions:
    """The options, validated (ConfigError, one line) also against the target (a coplanar one for the
    pose methods that need it)."""
    options.validate()
    if options.pose_method in ('ippe', 'homography') and not target.planar:
        raise ConfigError(f'pose_method: {options.pose_method} needs a coplanar target')
    return options


@dataclass
class TrackResult:
    """Outcome of one frame. points_px: UNDISTORTED pixels in target order, NaN where lost."""

    status: str                      # one of TRACK_STATUSES
    reason: str
    points_px: np.ndarray            # (n, 2)
    lost: np.ndarray                 # (n,) bool
    pose: Optional[PoseEstimate]
    time_ms: float
    image_points_px: np.ndarray      # (n, 2) measured centroids in the (distorted) image, NaN where lost
    rejected: list = field(default_factory=list)   # (u, v, tag) distorted px of each blob that was not
    #                                                used as a dot, tag: dot_measurement.REJECTIONS

    @staticmethod
    def nothing(n: int, status: str, reason: str, time_ms: float = 0.0) -> 'TrackResult':
        """A result without any dot (every one lost) nor pose."""
        nan = np.full((n, 2), np.nan)
        return TrackResult(status, reason, nan, np.ones(n, dtype=bool), None, time_ms, nan.copy())


class DotTracker:
    """Tracks a DotTarget in successive images of one camera."""

    def __init__(self, target: DotTarget, camera: PinholeCamera, **options):
        names = {f.name for f in fields(TrackerOptions)}
        for key in options:
            if key not in names:
                raise ConfigError(f'tracker option {key}: unknown (expected one of '
                                  f'{", ".join(sorted(names))})')
        self.target = target
        self.camera = camera
        self.set_options(replace(TrackerOptions(), **options))
        self.reset()

    def set_options(self, options: TrackerOptions) -> None:
        """New options (validated, ConfigError if bad: `check_options`); the track survives."""
        self.options = check_options(options, self.target)
        self.measurer = DotMeasurer(options, self.target.polarity == 'dark_on_light')
        self._size_order = SizeOrder(self.target, options.pose_method, options.max_reprojection_error) \
            if self.target.distinct_sizes else None

    def set_camera(self, camera: PinholeCamera):
        """New intrinsics (e.g. from a CameraInfo); the track survives unless the image size changes."""
        if (camera.width, camera.height) != (self.camera.width, self.camera.height):
            self.reset()
        self.camera = camera

    @property
    def has_track(self) -> bool:
        """True when the last frame left a track to follow (a pose, some dots perhaps lost)."""
        return self._last_px is not None and self._pose is not None

    def reset(self):
        """Forget the track: the next frame is searched from scratch."""
        self._last_px = None        # (n, 2) distorted centroids of the last frame, NaN where lost
        self._velocity = None       # (n, 2) px per frame
        self._axes = None           # (n, 2) semi-axes of the dots, px
        self._areas = None          # (n,) coverage areas, px²
        self._pose = None           # last T_camera_target

    # ------------------------------------------------------------------ frame
    def process(self, image: np.ndarray, encoding: str = 'mono8', pose_hint=None) -> TrackResult:
        """Track one image. `pose_hint` (T_camera_target 4x4) replaces the previous frame as the prior.
        The result lists the blobs that were not used as dots and why (`TrackResult.rejected`)."""
        self._rejected, self._candidates, self._used = [], [], []
        result = self._process(image, encoding, pose_hint)
        used = {id(b) for b in self._used if b is not None}
        tag = 'extra' if self._used else 'unordered'
        result.rejected = self._rejected + [(*b.centroid.tolist(), tag) for b in self._candidates
                                            if id(b) not in used]
        return result

    def _detect(self, gray: np.ndarray):
        """`DotMeasurer.detect` of the whole frame; the frame's rejections and candidates kept."""
        candidates, clutter = self.measurer.detect(gray, self._rejected)
        self._candidates = candidates
        return candidates, clutter

    def _process(self, image: np.ndarray, encoding: str, pose_hint) -> TrackResult:
        start = time.perf_counter()
        gray, reason = self._check_image(image, encoding)
        if gray is None:
            return self._result('bad_image', reason, start)
        n = len(self.target.points)
        start_pose = None
        if pose_hint is None and self._last_px is not None:
            # tracking: only the windows are read; their contrast test stands in for the exposure checks
            # until the whole frame has to be searched
            predicted = self._predict()
            blobs, reason = self._track_dots(gray, predicted), ''
            missed = [b is None for b in blobs]
            if any(missed) and (np.array(missed) & self._inside(predicted)).any():
                reason = self._check_exposure(gray)
                if reason:
                    return self._result('bad_image', reason, start)
                blobs, start_pose, reason = self._order(gray, self._detect(gray)[0], predicted)
        else:
            reason = self._check_exposure(gray)
            if reason:
                return self._result('bad_image', reason, start)
            candidates, clutter = self._detect(gray)
            if pose_hint is not None:
                hint = np.asarray(pose_hint, dtype=float)
                blobs, start_pose, reason = self._order(gray, candidates, self.project(hint))
            elif clutter or not candidates:
                return self._result('lost', clutter or 'no dot found', start)
            elif len(candidates) < n or (len(candidates) > n and self._size_order is None):
                status = 'lost' if len(candidates) < n else 'ambiguous'
                return self._result(status, f'found {len(candidates)} dot-like blobs for {n} target dots '
                                    'and no prior to tell which is which', start)
            elif self._size_order is None:
                return self._result('ambiguous', 'the dots have identical sizes: their order needs a '
                                    'previous frame or a pose hint', start)
            else:
                blobs, start_pose, reason = self._size_order.order(candidates, self.camera)
        if blobs is None:
            self.reset()
            return self._result('ambiguous', reason, start)
        return self._finish(blobs, start, start_pose)

    def _order(self, gray: np.ndarray, candidates: list, predicted: np.ndarray):
        """(blobs, pose or None, reason) by the prior (`order_by_prior`), and when that is ambiguous (the
        prior is off, a blob is near a dot) by size if the dots' sizes tell them apart. A dot the
        detection missed (merged at the threshold with a neighbour) is measured at its predicted position.
        The prior is first moved onto the blobs (`shift_to_candidates`: the target moved while lost)."""
        predicted = shift_to_candidates(candidates, predicted, self._inside(predicted))
        blobs, reason = order_by_prior(candidates, predicted)
        if blobs is not None and any(b is None for b in blobs):
            blobs = self._measure_missing(gray, blobs, predicted)
        if blobs is None and self._size_order is not None and len(candidates) >= len(self.target.points):
            ordered, pose, by_size = self._size_order.order(candidates, self.camera)
            if ordered is not None:
                return ordered, pose, ''
            reason += f'; by size: {by_size}'
        return blobs, None, reason

    def _measure_missing(self, gray: np.ndarray, blobs: list, predicted: np.ndarray) -> list:
        """The blobs with each missing dot that is predicted inside the image measured there (within
        twice search_margin_px and its gate; its semi-axes from `_expected_axes`)."""
        inside = self._inside(predicted)
        axes = self._expected_axes(blobs, predicted, inside)
        if axes is None:
            return blobs
        margin, gates = 2 * self.options.search_margin_px, prediction_gates(predicted)
        blobs = list(blobs)
        for i in np.flatnonzero([b is None for b in blobs] & inside):
            blob = self.measurer.measure(gray, predicted[i], *axes[i], margin)
            if blob is not None and np.linalg.norm(blob.centroid - predicted[i]) < gates[i]:
                blobs[i] = blob
        return blobs

    def _expected_axes(self, blobs: list, predicted: np.ndarray, inside: np.ndarray) -> Optional[list]:
        """Semi-axes (a, b) of every dot: those of the found dots, scaled by diameter; none found, those
        of a disc of the area that the homography of the predicted points gives it (planar targets,
        every dot predicted inside the image; a from 1.5, b from 0.7 times its radius: tilts); else None."""
        found = [(b, d) for b, d in zip(blobs, self.target.dot_diameters) if b is not None]
        if found:
            scale = statistics.median(b.semi_axes[0] / d for b, d in found)
            ratio = statistics.median(b.semi_axes[1] / b.semi_axes[0] for b, _ in found)
            return [(scale * d, scale * d * ratio) for d in self.target.dot_diameters]
        if not (self.target.planar and inside.all()):
            return None
        points = undistort_pixels(self.camera, predicted)[0]
        areas = predicted_areas(self.target, self.camera, points, None)
        return None if areas is None else [(1.5 * r, 0.7 * r) for r in np.sqrt(areas / np.pi)]

    def _finish(self, blobs: list, start: float, start_pose: Optional[np.ndarray]) -> TrackResult:
        """Pose (from start_pose, else the last one, else from scratch), checks and the new track state."""
        n = len(self.target.points)
        self._used = list(blobs)
        found = np.array([b is not None for b in blobs])
        image_px = np.array([b.centroid if b is not None else (np.nan, np.nan) for b in blobs])
        start_pose = self._pose if start_pose is None else start_pose
        points, pose = self._measure_pose(image_px, found, start_pose)
        occluded = self._occluded(blobs, image_px, points, pose) if found.all() and pose is not None \
            and not pose.failure else found & False
        if occluded.any():     # measured without the dots whose area the pose does not explain
            self._rejected.extend((*image_px[i].tolist(), 'area') for i in np.flatnonzero(occluded))
            blobs = [None if odd else b for b, odd in zip(blobs, occluded)]
            found, image_px[occluded] = found & ~occluded, np.nan
            points, pose = self._measure_pose(image_px, found, start_pose)
        if pose is not None and pose.failure:
            self.reset()
            return self._result('lost', f'pose failed: {pose.failure} (the dot order or a detection is '
                                'wrong)', start)
        found_count = int(found.sum())
        if found_count < max(min(3, n), (n + 1) // 2) or (found_count == n and pose is None):
            self.reset()      # fewer than half the dots: perhaps another copy of the target, start again
            reason = 'pose estimation failed' if found_count == n else f'{n - found_count} of {n} dots lost'
            return self._result('lost', reason, start)
        previous = self._last_px
        self._last_px = image_px
        if previous is None:
            self._velocity = np.zeros((n, 2))
        else:
            velocity = image_px - previous
            self._velocity = velocity if found_count == n and np.isfinite(previous).all() else \
                np.where(np.isfinite(velocity), velocity, 0.0)
        self._axes = np.array([b.semi_axes if b is not None else (np.nan, np.nan) for b in blobs])
        self._areas = np.array([b.area if b is not None else np.nan for b in blobs])
        self._pose = pose.T_camera_target if pose is not None else None
        lost = ~found
        if found_count < n:
            reason = f'{n - found_count} of {n} dots lost: {", ".join(str(i) for i in np.flatnonzero(lost))}'
            if occluded.any():
                reason += ' (their area does not fit the pose: occluded?)'
            return TrackResult('lost', reason, points, lost, pose, _ms(start), image_px)
        return TrackResult('ok', '', points, lost, pose, _ms(start), image_px)

    def _occluded(self, blobs: list, image_px: np.ndarray, points: np.ndarray,
                  pose: PoseEstimate) -> np.ndarray:
        """(n,) bool: the dots whose coverage area differs from the one predicted, relative to the median
        dot, by more than a change of max_diameter_mismatch_px of their equivalent diameter (a dot cut by
        an occluder of the background's level: its centroid is biased, its area too). Planar targets: the
        prediction is the homography's, which needs no intrinsics. Others: the pose's, which a focal length
        error biases differently for each dot; a dot is occluded only if its area fits no focal length
        within focal_uncertainty_rel of the camera's (the pose estimated again at both ends)."""
        areas = np.array([b.area for b in blobs])
        if self.camera.has_distortion:
            areas = areas * undistort_pixels(self.camera, image_px, with_area_scale=True)[1]
        odd = self._area_mismatch(areas, points, pose.T_camera_target, self.camera)
        spread = self.options.focal_uncertainty_rel
        scales = (1 - spread, 1 + spread) if odd.any() and not self.target.planar and spread > 0 else ()
        for scale in scales:
            camera = self.camera.with_intrinsics(fx=self.camera.fx * scale, fy=self.camera.fy * scale)
            other = estimate_pose(points, self.target.points, camera, planar=False)
            if other is not None:
                odd &= self._area_mismatch(areas, points, other.T_camera_target, camera)
        return odd

    def _area_mismatch(self, areas: np.ndarray, points: np.ndarray, T_camera_target: np.ndarray,
                       camera: PinholeCamera) -> np.ndarray:
        """(n,) bool: the dots whose areas (undistorted px²) differ from those predicted for this pose and
        camera by more than max_diameter_mismatch_px (see `_occluded`)."""
        predicted = predicted_areas(self.target, camera, points, T_camera_target)
        if predicted is None:
            return np.zeros(len(areas), dtype=bool)
        # plain Python for a few dots: log(area / predicted) ≈ 2 δd / d for a change δd of the diameter d
        areas = areas.tolist()
        mismatch = [math.log(a / p) for a, p in zip(areas, predicted.tolist())]
        middle = statistics.median(mismatch)
        limit = self.options.max_diameter_mismatch_px
        return np.array([abs(m - middle) > limit / math.sqrt(a / math.pi) for m, a in zip(mismatch, areas)])

    def _result(self, status: str, reason: str, start: float) -> TrackResult:
        return TrackResult.nothing(len(self.target.points), status, reason, _ms(start))

    # ------------------------------------------------------------------ image checks
    def _check_image(self, image, encoding: str):
        """The image as one uint8 channel (`encodings.to_mono8`, as cv_bridge converts it), or (None,
        reason): its type, encoding and size."""
        try:
            gray = to_mono8(image, encoding)
        except ImageFormatError as error:
            return None, str(error)
        height, width = gray.shape
        if (width, height) != (self.camera.width, self.camera.height):
            return None, (f'image is {width}x{height} but the camera is '
                          f'{self.camera.width}x{self.camera.height}')
        return gray, ''

    def _check_exposure(self, gray: np.ndarray) -> str:
        """Why the image cannot show the dots (all black, saturated, no contrast), or ''."""
        sample = gray[::4, ::4]
        low, high = cv2.minMaxLoc(sample)[:2]
        if high <= 10:
            return 'image is all black'
        if high == 255:
            saturated = np.count_nonzero(sample == 255) / sample.size
            if saturated > self.options.max_saturated_fraction:
                return f'image is saturated ({100 * saturated:.0f}% of the pixels at 255)'
        if high - low < self.options.min_contrast:
            return 'image has no contrast'
        return ''

    def _track_dots(self, gray: np.ndarray, predicted: np.ndarray) -> list:
        """Each dot measured around its predicted position (its search window); None when it is not
        there, or when another dot is so close that the windows overlap (then the whole frame is searched)."""
        o = self.options
        gates = prediction_gates(predicted)
        # a dot lost in the last frame: the largest major and the smallest minor semi-axis of the others
        # (its disc covers it, its interior disc stays inside it)
        axes = self._axes if np.isfinite(self._axes).all() else np.where(
            np.isfinite(self._axes), self._axes, [np.nanmax(self._axes[:, 0]), np.nanmin(self._axes[:, 1])])
        largest = float(axes[:, 0].max())
        blobs = []
        for (x, y), (a, b), gate, area in zip(predicted.tolist(), axes.tolist(), gates, self._areas.tolist()):
            reach = a + o.search_margin_px + o.edge_px + o.ring_px + 1
            blob = None
            if 2 * gate >= reach + largest and math.isfinite(x):
                blob = self.measurer.measure(gray, (x, y), a, b, o.search_margin_px)
            if blob is not None:
                grown = blob.area / area      # NaN when the dot was lost in the last frame
                far = math.hypot(blob.centroid[0] - x, blob.centroid[1] - y) >= gate
                if far or (math.isfinite(grown) and not 0.5 < grown < 2.0):
                    blob = None
            blobs.append(blob)
        return blobs

    # ------------------------------------------------------------------ prediction
    def project(self, T_camera_target: np.ndarray) -> np.ndarray:
        """Distorted pixel positions of the dots for a pose; NaN behind the camera."""
        camera_points = transform_points(T_camera_target, self.target.points)
        out = np.full((len(camera_points), 2), np.nan)
        front = camera_points[:, 2] > 0
        out[front] = self.camera.project(camera_points[front])
        return out

    def _predict(self) -> np.ndarray:
        """Where the dots should be now: constant velocity; lost dots from the pose or the found dots."""
        predicted = self._last_px + self._velocity
        if np.isfinite(predicted).all():
            return predicted
        missing = ~np.all(np.isfinite(predicted), axis=1)
        if self._pose is not None:
            predicted[missing] = self.project(self._pose)[missing]
        elif self.target.planar:
            predicted[missing] = self._affine_prediction(predicted, ~missing)[missing]
        return predicted

    def _affine_prediction(self, predicted: np.ndarray, found: np.ndarray) -> np.ndarray:
        """Image positions of all dots from an affine map of the target plane fitted to the found ones."""
        plane = self.target.plane_coordinates
        A = np.column_stack((plane, np.ones(len(plane))))
        undistorted, _ = undistort_pixels(self.camera, predicted[found])
        coefficients = np.linalg.lstsq(A[found], undistorted, rcond=None)[0]
        xy = self.camera.pixel_to_normalized(A @ coefficients)
        return self.camera.normalized_to_pixel(self.camera.distort_normalized(xy))

    def _inside(self, points: np.ndarray) -> np.ndarray:
        finite = np.all(np.isfinite(points), axis=1)
        safe = np.where(finite[:, None], points, -1.0)
        return finite & (safe[:, 0] >= 0) & (safe[:, 1] >= 0) & \
            (safe[:, 0] <= self.camera.width - 1) & (safe[:, 1] <= self.camera.height - 1)

    # ------------------------------------------------------------------ measurement and pose
    def _bias(self, T_camera_target: np.ndarray, found: np.ndarray) -> np.ndarray:
        """Perspective bias (n_found, 2) of the found dots' centroids: ellipse centre - projected centre."""
        if not self.options.correct_perspective_bias:
            return np.zeros((int(found.sum()), 2))
        target, every = self.target, found.all()
        bias = perspective_bias(self.camera.matrix, T_camera_target,
                                target.points if every else target.points[found],
                                target.normals if every else target.normals[found],
                                (target.dot_diameters if every else target.dot_diameters[found]) / 2)
        return bias if np.isfinite(bias).all() else np.zeros_like(bias)

    def _measure_pose(self, image_px: np.ndarray, found: np.ndarray, start_pose: Optional[np.ndarray]):
        """Undistorted points (perspective bias removed) and the pose from the found dots, checked
        against max_reprojection_error (`PoseEstimate.failure`).

        With a start pose (the last frame's, or the one that ordered the dots): the bias at that pose,
        then Levenberg-Marquardt from it. Otherwise (or if that does not fit): `estimate_pose`, then
        `bias_iterations` rounds of bias removal and refinement.
        """
        n = len(self.target.points)
        if not found.any():
            return np.full((n, 2), np.nan), None
        every = found.all()
        measured, _ = undistort_pixels(self.camera, image_px if every else image_px[found])
        model = self.target.points if every else self.target.points[found]
        fraction = self.options.max_reprojection_error
        pose = None
        if start_pose is not None:
            corrected = measured - self._bias(start_pose, found)
            pose = refine_pose(corrected, model, self.camera, start_pose, fraction)
            if pose is not None and pose.failure:
                pose = None
        if pose is None:
            corrected = measured
            pose = estimate_pose(measured, model, self.camera, self._pose, self.options.pose_method,
                                 planar=self.target.planar, max_relative_error=fraction)
            for _ in range(self.options.bias_iterations if pose is not None else 0):
                corrected = measured - self._bias(pose.T_camera_target, found)
                pose = refine_pose(corrected, model, self.camera, pose.T_camera_target, fraction)
        if every:
            return corrected, pose
        points = np.full((n, 2), np.nan)
        points[found] = corrected
        return points, pose


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
