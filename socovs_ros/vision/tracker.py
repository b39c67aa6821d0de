"""Dot tracker: detect the target's dots, measure their centres, order them, track them, estimate the pose.

One frame (`DotTracker.process`):
1. check the image (type, size, encoding, exposure) -> 'bad_image' with a reason;
2. find the dots: in search windows around the predicted positions when tracking, else (and when a
   window misses a dot that should be in the image) in the whole frame with an adaptive threshold;
   blobs are kept by area, circularity (area over that of the ellipse of equal second moments: 1 for
   any ellipse), convexity and axis ratio; blobs clipped by the image border are rejected;
3. measure each dot's centroid on the background-subtracted patch: coverage c = (I - bg)/(fg - bg),
   with bg and fg planes fitted to the ring around the blob and to its interior, so lighting
   gradients do not bias it; undistort it (cv2.undistortPoints with P = K);
4. order the dots like the target model: by the prediction (previous frame or pose hint) when there
   is one, else by size (dots of distinct diameters), checked against the pose's predicted sizes;
5. estimate the pose (`pose_estimation.estimate_pose`) and remove the perspective bias of each
   centroid (the centre of a circle's image ellipse is not the image of the circle's centre).
A dot that is not found is reported lost (NaN), never replaced by a guess.
"""
import time
from dataclasses import dataclass, fields, replace
from itertools import permutations
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, transform_points
from socovs_ros.vision.pose_estimation import (POSE_METHODS, PoseEstimate, estimate_pose, plane_frame,
                                               refine_pose)
from socovs_ros.vision.projected_circle import circle_conics, conic_areas, conic_centres
from socovs_ros.vision.target import DotTarget

TRACK_STATUSES = ('ok', 'lost', 'ambiguous', 'bad_image')
IMAGE_ENCODINGS = ('mono8', 'bgr8', 'rgb8')
#: Order candidates tried when the sizes alone do not give a consistent order (all n! orders).
MAX_POINTS_FOR_ORDER_SEARCH = 5
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-12)


@dataclass(frozen=True)
class TrackerOptions:
    """Tunables of the tracker (keyword arguments of DotTracker)."""

    pose_method: str = 'auto'               # see pose_estimation.POSE_METHODS
    threshold_offset: float = 20.0          # adaptive threshold: dot pixels are this far above the local mean
    block_size: Optional[int] = None        # adaptive threshold window (odd); None: half the image height
    min_contrast: float = 20.0              # grey levels between a dot's interior and its surroundings
    min_area_px: float = 12.0
    max_area_fraction: float = 0.25         # of the image
    min_circularity: float = 0.96           # area / area of the ellipse of equal second moments
    min_convexity: float = 0.92             # area / area of the convex hull
    max_axis_ratio: float = 4.0             # of that ellipse (4: a dot seen 75° off its normal)
    max_candidates: int = 64                # more dot-like blobs than this: the image is reported cluttered
    edge_px: int = 3                        # the centroid mask grows this far around the blob (edge, blur)
    ring_px: int = 3                        # width of the background ring around that mask
    search_margin_px: float = 12.0          # tracking window margin around the dot and its motion
    max_reprojection_error_px: float = 4.0  # above it the order or a detection is taken to be wrong
    correct_perspective_bias: bool = True
    bias_iterations: int = 1
    max_saturated_fraction: float = 0.5

    def validate(self) -> 'TrackerOptions':
        if self.pose_method not in POSE_METHODS:
            raise ConfigError(f'pose_method: expected one of {", ".join(POSE_METHODS)}, '
                              f'got {self.pose_method!r}')
        if self.block_size is not None and (self.block_size < 3 or self.block_size % 2 == 0):
            raise ConfigError(f'block_size: expected an odd integer >= 3, got {self.block_size!r}')
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name not in ('pose_method', 'block_size', 'correct_perspective_bias') and not value >= 0:
                raise ConfigError(f'{f.name}: must be >= 0, got {value!r}')
        return self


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


@dataclass
class _Blob:
    centroid: np.ndarray   # (2,) distorted image pixels
    area: float            # coverage area, pixels²
    size: float            # largest side of the bounding box, pixels


class DotTracker:
    """Tracks a DotTarget in successive images of one camera."""

    def __init__(self, target: DotTarget, camera: PinholeCamera, **options):
        names = {f.name for f in fields(TrackerOptions)}
        for key in options:
            if key not in names:
                raise ConfigError(f'tracker option {key}: unknown (expected one of '
                                  f'{", ".join(sorted(names))})')
        self.target = target
        self.options = replace(TrackerOptions(), **options).validate()
        if self.options.pose_method in ('ippe', 'homography') and not target.planar:
            raise ConfigError(f'pose_method: {self.options.pose_method} needs a coplanar target')
        self.camera = camera
        self._kernels = {r: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                         for r in {self.options.edge_px, 2}}
        self.reset()

    def set_camera(self, camera: PinholeCamera):
        """New intrinsics (e.g. from a CameraInfo); the track survives unless the image size changes."""
        if (camera.width, camera.height) != (self.camera.width, self.camera.height):
            self.reset()
        self.camera = camera

    def reset(self):
        """Forget the track: the next frame is searched from scratch."""
        self._last_px = None        # (n, 2) distorted centroids of the last frame, NaN where lost
        self._velocity = None       # (n, 2) px per frame
        self._sizes = None          # (n,) blob sizes, px
        self._pose = None           # last T_camera_target

    # ------------------------------------------------------------------ frame
    def process(self, image: np.ndarray, encoding: str = 'mono8', pose_hint=None) -> TrackResult:
        """Track one image. `pose_hint` (T_camera_target 4x4) replaces the previous frame as the prior."""
        start = time.perf_counter()
        gray, reason = self._check_image(image, encoding)
        if gray is None:
            return self._result('bad_image', reason, start)
        if self.target.polarity == 'dark_on_light':
            gray = cv2.bitwise_not(gray)      # from here on the dots are bright
        n = len(self.target.points)
        if pose_hint is not None:
            blobs, reason = self._order_by_prior(self._detect(gray)[0],
                                                 self.project(np.asarray(pose_hint, dtype=float)))
        elif self._last_px is not None:
            predicted = self._predict()
            blobs, reason = self._search_windows(gray, predicted), ''
            inside = self._inside(predicted)
            if any(b is None and inside[i] for i, b in enumerate(blobs)):
                blobs, reason = self._order_by_prior(self._detect(gray)[0], predicted)
        else:
            candidates, clutter = self._detect(gray)
            if clutter or not candidates:
                return self._result('lost', clutter or 'no dot found', start)
            if len(candidates) != n:
                status = 'lost' if len(candidates) < n else 'ambiguous'
                return self._result(status, f'found {len(candidates)} dot-like blobs for {n} target dots '
                                    'and no prior to tell which is which', start)
            if not self.target.distinct_sizes:
                return self._result('ambiguous', 'the dots have identical sizes: their order needs a '
                                    'previous frame or a pose hint', start)
            blobs, reason = self._order_by_size(candidates)
        if blobs is None:
            self.reset()
            return self._result('ambiguous', reason, start)
        return self._finish(blobs, start)

    def _finish(self, blobs: list, start: float) -> TrackResult:
        n = len(self.target.points)
        found = np.array([b is not None for b in blobs])
        image_px = np.full((n, 2), np.nan)
        if found.any():
            image_px[found] = [b.centroid for b in blobs if b is not None]
        points, pose = self._measure_pose(image_px, found)
        if pose is not None and pose.reprojection_error_px > self.options.max_reprojection_error_px:
            self.reset()
            return self._result('ambiguous', f'reprojection error {pose.reprojection_error_px:.2f} px above '
                                f'{self.options.max_reprojection_error_px:g} px: the dot order or a '
                                'detection is wrong', start)
        if found.sum() < min(3, n) or (found.all() and pose is None):
            self.reset()
            reason = 'pose estimation failed' if found.all() else f'{n - found.sum()} of {n} dots lost'
            return self._result('lost', reason, start)
        previous = self._last_px
        self._last_px = image_px
        self._velocity = np.where(np.isfinite(previous - image_px), image_px - previous, 0.0) \
            if previous is not None else np.zeros((n, 2))
        self._sizes = np.array([b.size if b is not None else np.nan for b in blobs])
        self._pose = pose.T_camera_target if pose is not None else None
        lost = ~found
        if lost.any():
            reason = f'{lost.sum()} of {n} dots lost: {", ".join(str(i) for i in np.flatnonzero(lost))}'
            return TrackResult('lost', reason, points, lost, pose, _ms(start), image_px)
        return TrackResult('ok', '', points, lost, pose, _ms(start), image_px)

    def _result(self, status: str, reason: str, start: float) -> TrackResult:
        n = len(self.target.points)
        nan = np.full((n, 2), np.nan)
        return TrackResult(status, reason, nan, np.ones(n, dtype=bool), None, _ms(start), nan.copy())

    # ------------------------------------------------------------------ image checks
    def _check_image(self, image, encoding: str):
        """The image as one uint8 channel, or (None, reason)."""
        if encoding not in IMAGE_ENCODINGS:
            return None, f'unsupported encoding {encoding!r} (expected {", ".join(IMAGE_ENCODINGS)})'
        if not isinstance(image, np.ndarray):
            return None, f'expected a numpy array, got {type(image).__name__}'
        if image.size == 0:
            return None, f'empty image (shape {image.shape})'
        if image.dtype != np.uint8:
            return None, f'expected 8-bit pixels for {encoding}, got {image.dtype}'
        channels = 1 if image.ndim == 2 else (image.shape[2] if image.ndim == 3 else 0)
        if channels != (1 if encoding == 'mono8' else 3):
            return None, f'image of shape {image.shape} does not match encoding {encoding}'
        height, width = image.shape[:2]
        if (width, height) != (self.camera.width, self.camera.height):
            return None, (f'image is {width}x{height} but the camera is '
                          f'{self.camera.width}x{self.camera.height}')
        if encoding == 'mono8':
            gray = image.reshape(height, width)
        else:
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if encoding == 'bgr8' else cv2.COLOR_RGB2GRAY)
        sample = gray[::4, ::4]
        low, high = cv2.minMaxLoc(sample)[:2]
        if high <= 10:
            return None, 'image is all black'
        if high == 255:
            saturated = np.count_nonzero(sample == 255) / sample.size
            if saturated > self.options.max_saturated_fraction:
                return None, f'image is saturated ({100 * saturated:.0f}% of the pixels at 255)'
        if high - low < self.options.min_contrast:
            return None, 'image has no contrast'
        return np.ascontiguousarray(gray), ''

    # ------------------------------------------------------------------ detection
    def _detect(self, gray: np.ndarray):
        """Dot-like blobs of the whole frame, and a reason if the frame is too cluttered to use."""
        o = self.options
        block = o.block_size or (min(gray.shape) // 2) | 1
        binary = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY,
                                       block, -o.threshold_offset)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        blobs = []
        for contour in contours:
            if self._dot_like(contour, gray.shape, gray.size):
                blob = self._measure(gray, binary, contour, (0, 0))
                if blob is not None:
                    blobs.append(blob)
                    if len(blobs) > o.max_candidates:
                        return [], f'more than {o.max_candidates} dot-like blobs: cluttered or noisy image'
        return blobs, ''

    def _dot_like(self, contour: np.ndarray, region_shape: tuple, image_area: int) -> bool:
        """Area, circularity, convexity, axis ratio, and not clipped by the edge of its region."""
        o = self.options
        x, y, w, h = cv2.boundingRect(contour)
        if x == 0 or y == 0 or x + w == region_shape[1] or y + h == region_shape[0]:
            return False      # clipped by the image border or the search window: not measurable
        m = cv2.moments(contour)
        area = m['m00']
        if area < o.min_area_px or area > o.max_area_fraction * image_area:
            return False
        # eigenvalues of the covariance of the blob (times its area): the ellipse of equal moments
        half_trace, det = (m['mu20'] + m['mu02']) / 2, m['mu20'] * m['mu02'] - m['mu11'] ** 2
        root = np.sqrt(max(half_trace ** 2 - det, 0.0))
        low, high = half_trace - root, half_trace + root
        if low <= 0 or high > o.max_axis_ratio ** 2 * low:
            return False
        if area * area / (4.0 * np.pi * np.sqrt(det)) < o.min_circularity:
            return False
        return area >= o.min_convexity * cv2.contourArea(cv2.convexHull(contour))

    def _measure(self, gray: np.ndarray, binary: np.ndarray, contour: np.ndarray, offset: tuple):
        """Sub-pixel centroid and coverage area of one blob; `binary` covers gray from `offset` (x, y)."""
        o = self.options
        x, y, w, h = cv2.boundingRect(contour)
        pad = o.edge_px + o.ring_px
        xa, ya = max(x - pad, 0), max(y - pad, 0)
        xb, yb = min(x + w + pad, binary.shape[1]), min(y + h + pad, binary.shape[0])
        own = np.zeros((yb - ya, xb - xa), dtype=np.float32)     # float32 masks: fast cv2.moments
        cv2.drawContours(own, [contour], -1, 1.0, cv2.FILLED, offset=(-xa, -ya))
        edge = cv2.dilate(own, self._kernels[o.edge_px])
        clear = cv2.threshold(cv2.dilate(binary[ya:yb, xa:xb], self._kernels[o.edge_px]), 0, 1,
                              cv2.THRESH_BINARY_INV)[1].astype(np.float32)
        interior = cv2.erode(own, self._kernels[2])
        ox, oy = offset
        patch = gray[oy + ya:oy + yb, ox + xa:ox + xb].astype(np.float32)
        background = _plane(patch, clear)
        foreground = _plane(patch, interior if cv2.countNonZero(interior) >= 10 else own)
        if background is None or foreground is None:
            return None
        contrast = [foreground[0] - background[0] + (foreground[1] - background[1]) * u
                    + (foreground[2] - background[2]) * v for u in (0, xb - xa - 1) for v in (0, yb - ya - 1)]
        if min(contrast) < o.min_contrast:      # a plane's minimum over a rectangle is at a corner
            return None
        u = np.arange(xb - xa, dtype=np.float32)[None, :]
        v = np.arange(yb - ya, dtype=np.float32)[:, None]
        bg = background[0] + background[1] * u + background[2] * v
        weight = (patch - bg) / (foreground[0] + foreground[1] * u + foreground[2] * v - bg)
        m = cv2.moments(weight * edge)
        if m['m00'] <= 0:
            return None
        centroid = np.array([m['m10'] / m['m00'] + ox + xa, m['m01'] / m['m00'] + oy + ya])
        return _Blob(centroid, float(m['m00']), float(max(w, h)))

    def _search_windows(self, gray: np.ndarray, predicted: np.ndarray) -> list:
        """For each predicted dot, the dot-like blob nearest to the prediction in a window around it."""
        o = self.options
        height, width = gray.shape
        gates = _gates(predicted)
        blobs = []
        for i, p in enumerate(predicted):
            size = self._sizes[i] if np.isfinite(self._sizes[i]) else np.nanmax(self._sizes)
            half = 0.75 * size + o.search_margin_px + np.abs(self._velocity[i]).max()
            x0, y0 = int(max(p[0] - half, 0)), int(max(p[1] - half, 0))
            x1, y1 = int(min(p[0] + half + 1, width)), int(min(p[1] + half + 1, height))
            if not np.all(np.isfinite(p)) or x1 - x0 < 5 or y1 - y0 < 5:
                blobs.append(None)
                continue
            window = gray[y0:y1, x0:x1]
            _, binary = cv2.threshold(window, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
            contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            best = None
            for contour in contours:
                if not self._dot_like(contour, binary.shape, gray.size):
                    continue
                blob = self._measure(gray, binary, contour, (x0, y0))
                if blob is None:
                    continue
                distance = np.linalg.norm(blob.centroid - p)
                if distance < gates[i] and (best is None or distance < best[0]):
                    best = (distance, blob)
            blobs.append(best[1] if best else None)
        return blobs

    # ------------------------------------------------------------------ ordering
    def _order_by_prior(self, candidates: list, predicted: np.ndarray):
        """(blobs in target order, None where not found, '') from predicted positions; (None, reason)
        when a prediction has several blobs near it."""
        gates = _gates(predicted)
        blobs = []
        for i, p in enumerate(predicted):
            near = [b for b in candidates if np.linalg.norm(b.centroid - p) < gates[i]]
            if len(near) > 1:
                return None, f'{len(near)} blobs near the predicted position of dot {i}'
            blobs.append(near[0] if near else None)
        return blobs, ''

    def _order_by_size(self, candidates: list):
        """(blobs in target order, '') from their sizes, checked against the sizes the pose predicts;
        (None, reason) when no order or several fit."""
        n = len(self.target.points)
        diameters = self.target.dot_diameters
        by_area = sorted(range(n), key=lambda k: candidates[k].area)
        first = [None] * n
        for model_index, blob_index in zip(np.argsort(diameters), by_area):
            first[model_index] = candidates[blob_index]
        if self._fits(first):
            return first, ''
        if n > MAX_POINTS_FOR_ORDER_SEARCH:
            return None, 'the dot sizes do not fit the target in size order'
        fitting = [order for order in permutations(candidates) if self._fits(list(order))]
        if len(fitting) == 1:
            return list(fitting[0]), ''
        if not fitting:
            return None, 'no order of the dots fits the target (sizes and geometry)'
        return None, f'{len(fitting)} orders of the dots fit the target'

    def _fits(self, blobs: list) -> bool:
        """Small reprojection error, and measured areas within half a size step of the predicted ones."""
        centroids = np.array([b.centroid for b in blobs])
        points, jacobian_det = self._undistort(centroids, with_area_scale=True)
        pose = estimate_pose(points, self.target.points, self.camera, method=self.options.pose_method,
                             planar=self.target.planar)
        if pose is None or pose.reprojection_error_px > self.options.max_reprojection_error_px:
            return False
        conics = circle_conics(self.camera.matrix, pose.T_camera_target, self.target.points,
                               self.target.dot_axes, self.target.dot_diameters / 2)
        if not np.all(np.isfinite(conics)):
            return False
        measured = np.array([b.area for b in blobs]) * jacobian_det
        mismatch = np.abs(np.log(measured / conic_areas(conics)))
        return bool(np.all(mismatch < self._size_tolerance()))

    def _size_tolerance(self) -> float:
        d = np.sort(self.target.dot_diameters)
        return float(np.log(np.min(d[1:] / d[:-1])))   # half the smallest step of log(area)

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
        missing = ~np.all(np.isfinite(predicted), axis=1)
        if missing.any():
            if self._pose is not None:
                predicted[missing] = self.project(self._pose)[missing]
            elif self.target.planar:
                predicted[missing] = self._affine_prediction(predicted, ~missing)[missing]
        return predicted

    def _affine_prediction(self, predicted: np.ndarray, found: np.ndarray) -> np.ndarray:
        """Image positions of all dots from an affine map of the target plane fitted to the found ones."""
        plane = transform_points(invert_transform(plane_frame(self.target.points)), self.target.points)[:, :2]
        A = np.column_stack((plane, np.ones(len(plane))))
        undistorted, _ = self._undistort(predicted[found])
        coefficients = np.linalg.lstsq(A[found], undistorted, rcond=None)[0]
        xy = self.camera.pixel_to_normalized(A @ coefficients)
        return self.camera.normalized_to_pixel(self.camera.distort_normalized(xy))

    def _inside(self, points: np.ndarray) -> np.ndarray:
        finite = np.all(np.isfinite(points), axis=1)
        safe = np.where(finite[:, None], points, -1.0)
        return finite & (safe[:, 0] >= 0) & (safe[:, 1] >= 0) & \
            (safe[:, 0] <= self.camera.width - 1) & (safe[:, 1] <= self.camera.height - 1)

    # ------------------------------------------------------------------ measurement and pose
    def _undistort(self, image_px: np.ndarray, with_area_scale: bool = False):
        """Undistorted pixels of distorted ones (n, 2); optionally the local area scale of the mapping."""
        if not self.camera.has_distortion:
            return image_px.copy(), np.ones(len(image_px))
        K, D = self.camera.matrix, np.asarray(self.camera.distortion)
        pts = image_px if not with_area_scale else np.concatenate(
            (image_px, image_px + [1.0, 0.0], image_px + [0.0, 1.0]))
        out = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, P=K, criteria=_UNDISTORT_CRITERIA)
        out = out.reshape(-1, 2)
        n = len(image_px)
        if not with_area_scale:
            return out, None
        du, dv = out[n:2 * n] - out[:n], out[2 * n:] - out[:n]
        return out[:n], np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0])

    def _bias(self, T_camera_target: np.ndarray, found: np.ndarray) -> np.ndarray:
        """Perspective bias (n_found, 2) of the found dots' centroids: ellipse centre - projected centre."""
        if not self.options.correct_perspective_bias:
            return np.zeros((int(found.sum()), 2))
        model = self.target.points[found]
        axes = (self.target.dot_axes[0][found], self.target.dot_axes[1][found])
        conics = circle_conics(self.camera.matrix, T_camera_target, model, axes,
                               self.target.dot_diameters[found] / 2)
        if not np.all(np.isfinite(conics)):
            return np.zeros((len(model), 2))
        return conic_centres(conics) - self.camera.project(transform_points(T_camera_target, model),
                                                           distort=False)

    def _measure_pose(self, image_px: np.ndarray, found: np.ndarray):
        """Undistorted points (perspective bias removed) and the pose from the found dots.

        Tracking: the bias at the last pose, then Levenberg-Marquardt from it. Otherwise (or if that
        does not fit): `estimate_pose`, then `bias_iterations` rounds of bias removal and refinement.
        """
        n = len(self.target.points)
        points = np.full((n, 2), np.nan)
        if not found.any():
            return points, None
        measured, _ = self._undistort(image_px[found])
        model = self.target.points[found]
        if self._pose is not None:
            points[found] = measured - self._bias(self._pose, found)
            pose = refine_pose(points[found], model, self.camera, self._pose)
            if pose is not None and pose.reprojection_error_px <= self.options.max_reprojection_error_px:
                return points, pose
        points[found] = measured
        pose = estimate_pose(measured, model, self.camera, self._pose, self.options.pose_method,
                             planar=self.target.planar)
        for _ in range(self.options.bias_iterations if pose is not None else 0):
            points[found] = measured - self._bias(pose.T_camera_target, found)
            pose = refine_pose(points[found], model, self.camera, pose.T_camera_target)
        return points, pose


def _plane(patch: np.ndarray, mask: np.ndarray):
    """Least-squares plane (a, b, c): a + b·u + c·v in patch coordinates, through the mask's pixels."""
    g = cv2.moments(mask)
    n, su, sv, suu, suv, svv = g['m00'], g['m10'], g['m01'], g['m20'], g['m11'], g['m02']
    if n < 3:
        return None
    i = cv2.moments(patch * mask)
    si, sui, svi = i['m00'], i['m10'], i['m01']
    # Cramer's rule on the 3x3 normal equations
    c00, c01, c02 = suu * svv - suv * suv, suv * sv - su * svv, su * suv - suu * sv
    det = n * c00 + su * c01 + sv * c02
    if det <= 1e-9 * n * suu * svv:
        return si / n, 0.0, 0.0     # pixels on a line: a constant level
    a = (si * c00 + sui * c01 + svi * c02) / det
    b = (si * c01 + sui * (n * svv - sv * sv) + svi * (su * sv - n * suv)) / det
    c = (si * c02 + sui * (sv * su - n * suv) + svi * (n * suu - su * su)) / det
    return a, b, c


def _gates(predicted: np.ndarray) -> np.ndarray:
    """Half the distance from each predicted dot to its nearest neighbour: a blob within it is unique."""
    distances = np.linalg.norm(predicted[:, None, :] - predicted[None, :, :], axis=2)
    np.fill_diagonal(distances, np.inf)
    nearest = np.nanmin(np.where(np.isfinite(distances), distances, np.inf), axis=1)
    return 0.5 * nearest


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
