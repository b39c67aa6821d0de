"""Dot tracker: detect the target's dots, measure their centres, order them, track them, estimate the pose.

One frame (`DotTracker.process`):
1. check the image (type, size, encoding; exposure: all black, saturated, flat) -> 'bad_image' with a
   reason; when tracking, the exposure is checked only if the whole frame has to be searched;
2. find the dots: when tracking, each one in a search window around its predicted position
   (constant velocity in the image), reading only the windows' pixels; else, and when a window
   misses a dot that should be in the image, in the whole frame: adaptive threshold (local mean, for
   uneven lighting), external contours kept by area, circularity (area over that of the ellipse of
   equal second moments: 1 for any ellipse), convexity and axis ratio; blobs touching the image
   border (clipped) are rejected;
3. measure each dot's centroid on the background-subtracted patch: coverage c = (I - bg)/(fg - bg)
   over a disc around the dot, bg a plane fitted to the ring outside it and fg one fitted to the
   dot's interior, so lighting gradients do not bias it; a measurement that sees something else in
   the ring or in the disc outside the dot (another blob: it would bias the centroid) is not used;
   undistort it (cv2.undistortPoints, P = K);
4. order the dots like the target model: by the prediction (previous frame or pose hint) when there
   is one, else by size (dots of distinct diameters), checked against the pose's predicted sizes;
5. estimate the pose and remove the perspective bias of each centroid (the centre of a circle's image
   ellipse is not the image of the circle's centre): when tracking, the bias at the last pose, then
   a Levenberg-Marquardt refinement from it (`refine_pose`); else `pose_estimation.estimate_pose`.
A dot that is not found is reported lost (NaN), never replaced by a guess.
"""
import math
import statistics
import time
from dataclasses import dataclass, fields, replace
from itertools import permutations
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_points
from socovs_ros.vision.pose_estimation import POSE_METHODS, PoseEstimate, estimate_pose, refine_pose
from socovs_ros.vision.projected_circle import circle_conics, conic_areas, perspective_bias
from socovs_ros.vision.target import DotTarget

TRACK_STATUSES = ('ok', 'lost', 'ambiguous', 'bad_image')
IMAGE_ENCODINGS = ('mono8', 'bgr8', 'rgb8')
#: Order candidates tried when the sizes alone do not give a consistent order (all n! orders).
MAX_POINTS_FOR_ORDER_SEARCH = 5
#: The dot's interior level is fitted by a plane over a disc at least this wide, else by a constant.
MIN_PLANE_RADIUS_PX = 3
#: Measurement stencils kept for reuse (a 40 px dot's takes about 0.1 MB).
STENCIL_CACHE_BYTES = 16 * 2 ** 20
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
    min_convexity: float = 0.8              # area / area of the convex hull (pixel steps of thin dots: ~0.85)
    max_axis_ratio: float = 4.0             # of that ellipse (4: a dot seen 75° off its normal)
    max_candidates: int = 64                # more dot-like blobs than this: the image is reported cluttered
    max_foreign_coverage: float = 0.5       # a ring pixel, or one 1.5 px outside the dot, this far towards
    #                                         the dot's level (a fraction of its contrast): something else is
    #                                         in the measurement, which would bias it: the dot is not used
    edge_px: int = 3                        # the centroid disc reaches this far beyond the dot (edge, blur)
    ring_px: int = 3                        # width of the background ring around that disc
    search_margin_px: float = 1.5           # tracking: how far a dot may be off its predicted position
    max_reprojection_error: float = 0.15    # RMS, over the dots' RMS distance from their centroid (image):
    #                                         above it the order or a detection is wrong (a 30 % anisotropic
    #                                         focal error on a square gives about 0.08)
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
    semi_axes: tuple       # (a, b) of the ellipse of equal second moments, pixels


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
        edge = 2 * self.options.edge_px + 1
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (edge, edge))
        self._stencils, self._stencil_bytes = {}, 0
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
        self._axes = None           # (n, 2) semi-axes of the dots, px
        self._areas = None          # (n,) coverage areas, px²
        self._pose = None           # last T_camera_target

    # ------------------------------------------------------------------ frame
    def process(self, image: np.ndarray, encoding: str = 'mono8', pose_hint=None) -> TrackResult:
        """Track one image. `pose_hint` (T_camera_target 4x4) replaces the previous frame as the prior."""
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
                blobs, reason = self._order_by_prior(self._detect(gray)[0], predicted)
        else:
            reason = self._check_exposure(gray)
            if reason:
                return self._result('bad_image', reason, start)
            candidates, clutter = self._detect(gray)
            if pose_hint is not None:
                hint = np.asarray(pose_hint, dtype=float)
                blobs, reason = self._order_by_prior(candidates, self.project(hint))
            elif clutter or not candidates:
                return self._result('lost', clutter or 'no dot found', start)
            elif len(candidates) != n:
                status = 'lost' if len(candidates) < n else 'ambiguous'
                return self._result(status, f'found {len(candidates)} dot-like blobs for {n} target dots '
                                    'and no prior to tell which is which', start)
            elif not self.target.distinct_sizes:
                return self._result('ambiguous', 'the dots have identical sizes: their order needs a '
                                    'previous frame or a pose hint', start)
            else:
                blobs, start_pose, reason = self._order_by_size(candidates)
        if blobs is None:
            self.reset()
            return self._result('ambiguous', reason, start)
        return self._finish(blobs, start, start_pose)

    def _finish(self, blobs: list, start: float, start_pose: Optional[np.ndarray]) -> TrackResult:
        """Pose (from start_pose, else the last one, else from scratch), checks and the new track state."""
        n = len(self.target.points)
        found = np.array([b is not None for b in blobs])
        image_px = np.array([b.centroid if b is not None else (np.nan, np.nan) for b in blobs])
        points, pose, limit = self._measure_pose(image_px, found,
                                                 self._pose if start_pose is None else start_pose)
        if pose is not None and pose.reprojection_error_px > limit:
            self.reset()
            return self._result('ambiguous', f'reprojection error {pose.reprojection_error_px:.2f} px above '
                                f'{limit:.2f} px: the dot order or a detection is wrong', start)
        found_count = int(found.sum())
        if found_count < min(3, n) or (found_count == n and pose is None):
            self.reset()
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
            return TrackResult('lost', reason, points, lost, pose, _ms(start), image_px)
        return TrackResult('ok', '', points, lost, pose, _ms(start), image_px)

    def _result(self, status: str, reason: str, start: float) -> TrackResult:
        n = len(self.target.points)
        nan = np.full((n, 2), np.nan)
        return TrackResult(status, reason, nan, np.ones(n, dtype=bool), None, _ms(start), nan.copy())

    # ------------------------------------------------------------------ image checks
    def _check_image(self, image, encoding: str):
        """The image as one uint8 channel, or (None, reason): its type, encoding and size."""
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
        return np.ascontiguousarray(gray), ''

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

    # ------------------------------------------------------------------ detection and measurement
    def _detect(self, gray: np.ndarray):
        """Dot-like blobs of the whole frame, and a reason if the frame is too cluttered to use."""
        o = self.options
        block = o.block_size or (min(gray.shape) // 2) | 1
        dark = self.target.polarity == 'dark_on_light'
        binary = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                       cv2.THRESH_BINARY_INV if dark else cv2.THRESH_BINARY, block,
                                       o.threshold_offset if dark else -o.threshold_offset)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        shapes = [shape for shape in map(self._dot_shape, contours) if shape is not None]
        if len(shapes) > o.max_candidates:
            return [], f'more than {o.max_candidates} dot-like blobs: cluttered or noisy image'
        if not shapes:
            return [], ''
        # a blob is crowded when another one's bounding square comes within reach of its measurement
        centres = np.array([centre for centre, _, _ in shapes])
        major = np.array([a for _, a, _ in shapes])
        apart = np.abs(centres[:, None, :] - centres[None, :, :]).max(axis=2)
        np.fill_diagonal(apart, np.inf)
        crowded = (apart < (major + o.edge_px + o.ring_px + 2)[:, None] + major[None, :]).any(axis=1)
        blobs = [self._measure(gray, centre, a, b, 1.0, binary if crowd else None)
                 for (centre, a, b), crowd in zip(shapes, crowded)]
        return [blob for blob in blobs if blob is not None], ''

    def _dot_shape(self, contour: np.ndarray):
        """(centre, semi-axes a >= b) of a contour that passes area, axis ratio, circularity and convexity
        and does not touch the image border (a clipped dot is not measurable); else None."""
        o = self.options
        x, y, w, h = cv2.boundingRect(contour)
        if x == 0 or y == 0 or x + w == self.camera.width or y + h == self.camera.height:
            return None
        m = cv2.moments(contour)
        area = m['m00']
        if area < o.min_area_px or area > o.max_area_fraction * self.camera.width * self.camera.height:
            return None
        # eigenvalues of the covariance of the blob (times its area): the ellipse of equal moments
        half_trace, det = (m['mu20'] + m['mu02']) / 2, m['mu20'] * m['mu02'] - m['mu11'] ** 2
        root = np.sqrt(max(half_trace ** 2 - det, 0.0))
        low, high = half_trace - root, half_trace + root
        if low <= 0 or high > o.max_axis_ratio ** 2 * low:
            return None
        if area * area / (4.0 * np.pi * np.sqrt(det)) < o.min_circularity:
            return None
        if area < o.min_convexity * cv2.contourArea(cv2.convexHull(contour)):
            return None
        return np.array([m['m10'], m['m01']]) / area, 2 * np.sqrt(high / area), 2 * np.sqrt(low / area)

    def _measure(self, gray: np.ndarray, centre: np.ndarray, a: float, b: float, margin: float,
                 exclude: Optional[np.ndarray] = None):
        """Sub-pixel centroid, coverage area and semi-axes of the dot near `centre` (semi-axes a, b
        known to within `margin` px of its position); None if no such dot is there, whole and contrasted.

        Coverage c = (I - bg)/(fg - bg) summed over the disc of radius a + margin + edge_px around the
        centre, bg a plane fitted to the ring outside it (minus `exclude`d blobs), fg one fitted to the
        disc of radius b - margin - 1.5 inside the dot. When the result is farther than `margin` from
        `centre`, measured again around the result (3 tries). Only the stencil's pixels are read.
        """
        o = self.options
        sign = -1.0 if self.target.polarity == 'dark_on_light' else 1.0
        height, width = gray.shape
        x, y = float(centre[0]), float(centre[1])
        expected = a + 1.0        # the largest semi-axis the dot may have grown to
        for _ in range(3):
            reach = a + margin + 1.0
            if x < reach or y < reach or x + reach > width - 1 or y + reach > height - 1:
                return None       # the dot may be clipped by the image border
            r_weight = math.ceil(a + margin + o.edge_px)
            stencil = self._stencil(r_weight, max(int(b - margin - 1.5), 1), r_weight + o.ring_px, width)
            R, cx, cy = stencil.R, round(x), round(y)
            values = gray.ravel().take(stencil.offsets + (cy * width + cx), mode='clip').astype(np.float32)
            if exclude is None and R <= cx < width - R and R <= cy < height - R:
                planes, usable, weight = (stencil.fit @ values[:stencil.n_fit]).reshape(2, 3), None, None
            else:
                planes, usable = self._partial_fit(stencil, values, cx, cy, exclude)
                if planes is None:
                    return None
                weight = usable[stencil.n_ring:].astype(np.float32)
            planes[1] -= planes[0]                    # background and contrast planes, a + b·u + c·v
            if sign * planes[1, 0] < o.min_contrast:  # at the stencil's centre
                return None
            background, contrast = planes @ stencil.moments[:3]     # over the weight disc
            coverage = values[stencil.n_ring:]
            coverage -= background
            coverage /= contrast
            if weight is not None:
                coverage *= weight
            m00, m10, m01, m20, m11, m02 = (stencil.moments @ coverage).tolist()
            if m00 <= 0:
                return None
            u, v = m10 / m00, m01 / m00
            mu20, mu11, mu02 = m20 / m00 - u * u, m11 / m00 - u * v, m02 / m00 - v * v
            half_trace = (mu20 + mu02) / 2
            root = math.sqrt(max(half_trace ** 2 - (mu20 * mu02 - mu11 ** 2), 0.0))
            if half_trace + root <= 0:
                return None       # the 'dot' is noise
            semi_axes = 2 * math.sqrt(half_trace + root), 2 * math.sqrt(max(half_trace - root, 0.0))
            shift = max(abs(cx + u - x), abs(cy + v - y))
            x, y = cx + u, cy + v
            if shift <= margin:
                if not self._only_the_dot(stencil, values, planes, coverage, usable, (u, v),
                                          min(semi_axes[0], expected)):
                    return None   # another blob in the disc or the ring: the centroid would be biased
                return _Blob(np.array([x, y]), m00, semi_axes)
            # the dot is not where it was assumed to be (and may have been cut): measure again there
            a, b, margin = max(a, semi_axes[0]), max(b, semi_axes[1]), shift
        return None

    def _only_the_dot(self, stencil: '_Stencil', values: np.ndarray, planes: np.ndarray, coverage: np.ndarray,
                      usable: Optional[np.ndarray], centre: tuple, radius: float) -> bool:
        """True when the measurement saw the dot alone: the ring is background (no pixel farther than
        max_foreign_coverage of the contrast from the background plane) and so is the weight disc
        beyond `radius` + 1.5 px from the centroid (radius: the dot's major semi-axis, at most the one
        expected, so that a blob touching the dot, which stretches the measured one, is seen too).
        Pixels outside the image or excluded (not `usable`) are not judged (their coverage is 0)."""
        n_ring, limit = stencil.n_ring, self.options.max_foreign_coverage
        ring = values[:n_ring] - planes[0] @ stencil.ring_basis      # off the background plane
        if usable is not None:
            ring *= usable[:n_ring]
        if np.abs(ring).max(initial=0.0) > limit * abs(planes[1, 0]):
            return False
        # |p - centre|² > (radius + 1.5)², as r² - 2 u·cu - 2 v·cv > (radius + 1.5)² - |centre|²
        cu, cv = centre
        far = np.array([1.0, -2.0 * cu, -2.0 * cv], np.float32) @ stencil.annulus_basis \
            > (radius + 1.5) ** 2 - cu * cu - cv * cv
        judged = coverage[stencil.n_inner:][far]
        return judged.size == 0 or max(float(judged.max()), -float(judged.min())) <= limit

    def _stencil(self, r_weight: int, r_inner: int, R: int, width: int) -> '_Stencil':
        """The measurement stencil of these radii in images of this width; the ones used last are
        kept, up to STENCIL_CACHE_BYTES."""
        key = (r_weight, r_inner, R, width)
        stencil = self._stencils.pop(key, None)
        if stencil is None:
            stencil = _Stencil.of(r_weight, r_inner, R, width)
            self._stencil_bytes += stencil.nbytes
        self._stencils[key] = stencil            # the dict keeps them in the order of their last use
        while self._stencil_bytes > STENCIL_CACHE_BYTES and len(self._stencils) > 1:
            self._stencil_bytes -= self._stencils.pop(next(iter(self._stencils))).nbytes
        return stencil

    def _partial_fit(self, stencil: '_Stencil', values: np.ndarray, cx: int, cy: int,
                     exclude: Optional[np.ndarray]):
        """(background and foreground planes (2, 3), the stencil's usable pixels (N,) bool) of a stencil
        cut by the image border or with `exclude`d blobs (dilated by edge_px) near its ring, from its
        usable pixels only; (None, None) when too few are left."""
        height, width = self.camera.height, self.camera.width
        x, y = stencil.u + cx, stencil.v + cy
        usable = (x >= 0) & (y >= 0) & (x < width) & (y < height)
        n_ring, n_inner = stencil.n_ring, stencil.n_inner
        if exclude is not None:
            R = stencil.R
            x0, y0 = max(cx - R, 0), max(cy - R, 0)
            clear = cv2.dilate(exclude[y0:cy + R + 1, x0:cx + R + 1], self._kernel) == 0
            ring = np.flatnonzero(usable[:n_ring])
            usable[ring] = clear[y[ring] - y0, x[ring] - x0]
        ring = np.flatnonzero(usable[:n_ring])
        inner = np.flatnonzero(usable[n_ring:n_ring + n_inner]) + n_ring
        background_fit = _plane_fit(stencil.u[ring], stencil.v[ring])
        foreground_fit = _plane_fit(stencil.u[inner], stencil.v[inner], stencil.inner_planar)
        if background_fit is None or foreground_fit is None:
            return None, None
        planes = np.stack((background_fit @ values[ring], foreground_fit @ values[inner]))
        return planes, usable

    def _track_dots(self, gray: np.ndarray, predicted: np.ndarray) -> list:
        """Each dot measured around its predicted position (its search window); None when it is not
        there, or when another dot is so close that the windows overlap (then the whole frame is searched)."""
        o = self.options
        gates = _gates(predicted)
        axes = self._axes if np.isfinite(self._axes).all() else \
            np.where(np.isfinite(self._axes), self._axes, np.nanmax(self._axes, axis=0))
        largest = float(axes[:, 0].max())
        blobs = []
        for (x, y), (a, b), gate, area in zip(predicted.tolist(), axes.tolist(), gates, self._areas.tolist()):
            reach = a + o.search_margin_px + o.edge_px + o.ring_px + 1
            blob = None
            if 2 * gate >= reach + largest and math.isfinite(x):
                blob = self._measure(gray, (x, y), a, b, o.search_margin_px)
            if blob is not None:
                grown = blob.area / area      # NaN when the dot was lost in the last frame
                far = math.hypot(blob.centroid[0] - x, blob.centroid[1] - y) >= gate
                if far or (math.isfinite(grown) and not 0.5 < grown < 2.0):
                    blob = None
            blobs.append(blob)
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
        """(blobs in target order, their pose T_camera_target, '') from their sizes, checked against
        the sizes the pose predicts; (None, None, reason) when no order or several fit."""
        n = len(self.target.points)
        diameters = self.target.dot_diameters
        by_area = sorted(range(n), key=lambda k: candidates[k].area)
        first = [None] * n
        for model_index, blob_index in zip(np.argsort(diameters), by_area):
            first[model_index] = candidates[blob_index]
        pose = self._pose_of_order(first)
        if pose is not None:
            return first, pose, ''
        if n > MAX_POINTS_FOR_ORDER_SEARCH:
            return None, None, 'the dot sizes do not fit the target in size order'
        fitting = [(list(order), pose) for order in permutations(candidates)
                   for pose in [self._pose_of_order(list(order))] if pose is not None]
        if len(fitting) == 1:
            return fitting[0][0], fitting[0][1], ''
        if not fitting:
            return None, None, 'no order of the dots fits the target (sizes and geometry)'
        return None, None, f'{len(fitting)} orders of the dots fit the target'

    def _pose_of_order(self, blobs: list) -> Optional[np.ndarray]:
        """The pose T_camera_target of blobs in this order if it reprojects them well and predicts their
        relative areas within half a size step; else None."""
        centroids = np.array([b.centroid for b in blobs])
        points, jacobian_det = self._undistort(centroids, with_area_scale=True)
        pose = estimate_pose(points, self.target.points, self.camera, method=self.options.pose_method,
                             planar=self.target.planar, refine=False)     # refined once the order is known
        if pose is None or pose.reprojection_error_px > self._error_limit(points):
            return None
        predicted = self._predicted_areas(points, pose.T_camera_target)
        if predicted is None:
            return None
        # relative sizes only: a common scale (blur, threshold, focal length errors) cancels
        mismatch = np.log(np.array([b.area for b in blobs]) * jacobian_det / predicted)
        mismatch -= statistics.median(mismatch.tolist())
        return pose.T_camera_target if np.all(np.abs(mismatch) < self._size_tolerance()) else None

    def _predicted_areas(self, points: np.ndarray, T_camera_target: np.ndarray) -> Optional[np.ndarray]:
        """Image areas (px², undistorted) of the dots for points in target order. Planar target: from
        the plane-to-image homography of the points (area scale det H / w³), which needs no intrinsics,
        so a miscalibrated camera still orders the dots; otherwise from the pose (image conics)."""
        areas = np.pi * (self.target.dot_diameters / 2) ** 2
        if self.target.planar:
            H, _ = cv2.findHomography(self.target.plane_coordinates, points, 0)
            if H is None:
                return None
            w = H[2, :2] @ self.target.plane_coordinates.T + H[2, 2]
            return areas * np.abs(np.linalg.det(H)) / np.abs(w) ** 3
        conics = circle_conics(self.camera.matrix, T_camera_target, self.target.points, self.target.dot_axes,
                               self.target.dot_diameters / 2)
        return conic_areas(conics) if np.all(np.isfinite(conics)) else None

    def _error_limit(self, points: np.ndarray) -> float:
        """Largest acceptable RMS reprojection error (px) for these image points."""
        centred = points - points.sum(axis=0) / len(points)
        return self.options.max_reprojection_error * math.sqrt(np.vdot(centred, centred) / len(points))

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
            return image_px.copy(), np.ones(len(image_px)) if with_area_scale else None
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
        target, every = self.target, found.all()
        bias = perspective_bias(self.camera.matrix, T_camera_target,
                                target.points if every else target.points[found],
                                target.normals if every else target.normals[found],
                                (target.dot_diameters if every else target.dot_diameters[found]) / 2)
        return bias if np.isfinite(bias).all() else np.zeros_like(bias)

    def _measure_pose(self, image_px: np.ndarray, found: np.ndarray, start_pose: Optional[np.ndarray]):
        """Undistorted points (perspective bias removed), the pose from the found dots and the largest
        acceptable reprojection error (`_error_limit`).

        With a start pose (the last frame's, or the one that ordered the dots): the bias at that pose,
        then Levenberg-Marquardt from it. Otherwise (or if that does not fit): `estimate_pose`, then
        `bias_iterations` rounds of bias removal and refinement.
        """
        n = len(self.target.points)
        if not found.any():
            return np.full((n, 2), np.nan), None, 0.0
        every = found.all()
        measured, _ = self._undistort(image_px if every else image_px[found])
        model = self.target.points if every else self.target.points[found]
        limit = self._error_limit(measured)
        pose = None
        if start_pose is not None:
            corrected = measured - self._bias(start_pose, found)
            pose = refine_pose(corrected, model, self.camera, start_pose)
            if pose is not None and pose.reprojection_error_px > limit:
                pose = None
        if pose is None:
            corrected = measured
            pose = estimate_pose(measured, model, self.camera, self._pose, self.options.pose_method,
                                 planar=self.target.planar)
            for _ in range(self.options.bias_iterations if pose is not None else 0):
                corrected = measured - self._bias(pose.T_camera_target, found)
                pose = refine_pose(corrected, model, self.camera, pose.T_camera_target)
        if every:
            return corrected, pose, limit
        points = np.full((n, 2), np.nan)
        points[found] = corrected
        return points, pose, limit


@dataclass(frozen=True)
class _Stencil:
    """The pixels of a dot's measurement around an integer centre: the ring r_weight + 1 < r <= R
    (the background plane), then the weight disc (radius r_weight), the inner disc (radius r_inner:
    the foreground plane) first; float32 matrices (a few tens of kB: they stay in the cache)."""

    R: int
    inner_planar: bool    # the foreground is a plane (else a constant): r_inner >= MIN_PLANE_RADIUS_PX
    n_ring: int
    n_inner: int
    n_fit: int            # n_ring + n_inner
    u: np.ndarray         # (N,) column offsets from the centre
    v: np.ndarray         # (N,) row offsets
    offsets: np.ndarray   # (N,) flat offsets in a row-major image of the stencil's width
    fit: np.ndarray       # (6, n_fit): @ values[:n_fit] = background plane (a, b, c), foreground plane
    moments: np.ndarray   # (6, N - n_ring): 1, u, v, u², uv, v² over the weight disc
    ring_basis: np.ndarray  # (3, n_ring): 1, u, v over the ring (a plane there: plane @ ring_basis)
    annulus_basis: np.ndarray  # (3, N - n_fit): u² + v², u, v over the weight disc outside the inner one

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.u, self.v, self.offsets, self.fit, self.moments, self.ring_basis,
                                      self.annulus_basis))

    @staticmethod
    def of(r_weight: int, r_inner: int, R: int, width: int) -> '_Stencil':
        side = np.arange(-R, R + 1, dtype=np.int32)
        u, v = np.tile(side, 2 * R + 1), np.repeat(side, 2 * R + 1)
        r2 = u * u + v * v
        inner, weight = r2 <= r_inner ** 2, r2 <= r_weight ** 2
        ring = (r2 > (r_weight + 1) ** 2) & (r2 <= R ** 2)
        order = np.concatenate((np.flatnonzero(ring), np.flatnonzero(inner), np.flatnonzero(weight & ~inner)))
        u, v = u[order], v[order]
        n_ring, n_inner = int(ring.sum()), int(inner.sum())
        inner_planar = r_inner >= MIN_PLANE_RADIUS_PX
        fit = np.zeros((6, n_ring + n_inner), dtype=np.float32)
        fit[:3, :n_ring] = _plane_fit(u[:n_ring], v[:n_ring])
        fit[3:, n_ring:] = _plane_fit(u[n_ring:n_ring + n_inner], v[n_ring:n_ring + n_inner], inner_planar)
        uw, vw = u[n_ring:].astype(np.float32), v[n_ring:].astype(np.float32)
        moments = np.stack((np.ones_like(uw), uw, vw, uw * uw, uw * vw, vw * vw))
        ring_basis = np.stack((np.ones(n_ring), u[:n_ring], v[:n_ring])).astype(np.float32)
        return _Stencil(R, inner_planar, n_ring, n_inner, n_ring + n_inner, u, v,
                        v.astype(np.intp) * width + u, fit, moments, ring_basis,
                        np.ascontiguousarray(np.stack((uw * uw + vw * vw, uw, vw))[:, n_inner:]))


def _plane_fit(u: np.ndarray, v: np.ndarray, planar: bool = True) -> Optional[np.ndarray]:
    """(3, N) float32 matrix F such that F @ values is the least-squares plane (a, b, c), a + b·u + c·v,
    through the values at pixels (u, v); a constant (their mean) when not planar or the pixels lie on
    a line; None for fewer than 3 pixels."""
    n = len(u)
    if n < 3:
        return None
    design = np.stack((np.ones(n), u, v))
    normal = design @ design.T
    if planar and np.linalg.det(normal) > 1e-9 * n * normal[1, 1] * normal[2, 2]:
        return (np.linalg.inv(normal) @ design).astype(np.float32)
    return np.concatenate((np.full((1, n), 1.0 / n), np.zeros((2, n)))).astype(np.float32)


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _gates(predicted: np.ndarray) -> list:
    """Half the distance from each predicted dot to its nearest neighbour: a blob within it is unique
    (inf for a dot without a finite prediction or neighbour). A few points: plain Python."""
    points = predicted.tolist()
    gates = []
    for i, (x, y) in enumerate(points):
        distances = [math.hypot(u - x, v - y) for j, (u, v) in enumerate(points) if j != i]
        finite = [d for d in distances if math.isfinite(d)]     # NaN: this dot or the other one is lost
        gates.append(0.5 * min(finite) if finite else math.inf)
    return gates


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
