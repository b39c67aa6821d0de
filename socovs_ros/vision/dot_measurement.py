"""Dot measurement: find dot-like blobs in a frame and measure each one's sub-pixel centre.

`DotMeasurer.detect` searches the whole frame: adaptive threshold (local mean, for uneven lighting),
external contours kept by area, circularity (area over that of the ellipse of equal second moments:
1 for any ellipse), convexity and axis ratio; blobs touching the image border (clipped) are
rejected. `DotMeasurer.measure` measures one dot near a given position (the tracker's search window,
or a detected blob): coverage c = (I - bg)/(fg - bg) over a disc around the dot, bg a plane fitted to
the ring outside it and fg one fitted to the dot's interior, so lighting gradients do not bias it.
When the ring is not all background (a ring pixel farther from the plane than
max_background_deviation of the contrast: the print's edge, text, another blob), or something else
is inside the disc outside the dot (it would bias the centroid), the dot is measured again with that
neighbour segmented out (`dot_segmentation`): left out, not the dot rejected; a blob touching the dot
or an occluder still rejects it there. Only the stencil's pixels are read (ViSP's vpDot2 is the model:
one dot, found and measured; the tracker orders and follows them).
"""
import math
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from socovs_ros.vision.dot_segmentation import SegmentedMeasurement

#: The dot's interior level is fitted by a plane over a disc at least this wide, else by a constant.
MIN_PLANE_RADIUS_PX = 3
#: A dot found farther than this from where it was measured is measured again around where it was found
#: (the interior of a thin ellipse read off-centre would be a wrong foreground level).
RECENTRE_PX = 0.5
#: Measurement stencils kept for reuse (a 40 px dot's takes about 0.1 MB).
STENCIL_CACHE_BYTES = 16 * 2 ** 20
#: Why a blob of the frame was not used as a dot, short enough to be drawn beside it (vision.debug_view):
#: by detection (area, clipped by the border, shape; measured: not whole or not contrasted) and by the
#: tracker (not one of the target's dots; its area does not fit the pose; unordered: no prior told which
#: dot it is).
REJECTIONS = ('small', 'large', 'border', 'elongated', 'not elliptic', 'not convex', 'unmeasured', 'extra',
              'area', 'unordered')
#: Blobs narrower than this (px) are speckles, not reported as rejected.
MIN_REPORTED_PX = 3
#: At most this many rejected blobs are reported per frame (a cluttered frame has thousands).
MAX_REPORTED = 200


@dataclass
class Blob:
    """One measured dot."""

    centroid: np.ndarray   # (2,) distorted image pixels
    area: float            # coverage area, pixels²
    semi_axes: tuple       # (a, b) of the ellipse of equal second moments, pixels


class DotMeasurer:
    """Detects and measures the dots of one polarity with the tracker's options (TrackerOptions)."""

    def __init__(self, options, dark: bool):
        self.options = options
        self.dark = dark      # dark dots on a light background
        self._stencils, self._stencil_bytes = {}, 0
        self._segmentation = SegmentedMeasurement(options, dark)

    def detect(self, gray: np.ndarray, rejected: Optional[list] = None):
        """Dot-like blobs of the whole frame, and a reason if the frame is too cluttered to use. A list
        given as `rejected` gets (u, v, tag) of each blob left out (tags: REJECTIONS; speckles of less
        than MIN_REPORTED_PX across and more than MAX_REPORTED blobs are not reported)."""
        o = self.options
        block = o.block_size or (min(gray.shape) // 2) | 1
        binary = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                       cv2.THRESH_BINARY_INV if self.dark else cv2.THRESH_BINARY, block,
                                       o.threshold_offset if self.dark else -o.threshold_offset)
        # the outer boundary of every blob, also of one inside a hole of another one (a dot on a print whose
        # surround passes the threshold too): contours without a parent in a two-level hierarchy, on the
        # binary image cleared of speckles (two rounds of a 3x3 majority vote: the noise along a
        # threshold's edge; of a print edge's 3,000 contours 270 are left after one round, 60 after two)
        cleared = cv2.medianBlur(cv2.medianBlur(binary, 3), 3)
        contours, hierarchy = cv2.findContours(cleared, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        height, width = gray.shape
        shapes, report = [], rejected if rejected is not None else []
        for contour, links in zip(contours, hierarchy[0] if hierarchy is not None else ()):
            if links[3] < 0 and len(contour) >= 4:     # a blob of min_area_px >= 4 px has 4 corners or more
                shape, tag = self._dot_shape(contour, width, height)
                if shape is not None:
                    shapes.append(shape)
                elif tag and len(report) < MAX_REPORTED:
                    report.append(tag)
        if len(shapes) > o.max_candidates:
            return [], f'more than {o.max_candidates} dot-like blobs: cluttered or noisy image'
        blobs = [self.measure(gray, centre, a, b, 1.0) for centre, a, b in shapes]
        if rejected is not None:
            rejected.extend((*shape[0], 'unmeasured') for shape, blob in zip(shapes, blobs) if blob is None)
        return [blob for blob in blobs if blob is not None], ''

    def _dot_shape(self, contour: np.ndarray, width: int, height: int):
        """((centre, semi-axes a >= b), None) of a contour that passes area, axis ratio, circularity and
        convexity and does not touch the image border (a clipped dot is not measurable); else (None,
        (u, v, tag) of why not (REJECTIONS), or None for a speckle below MIN_REPORTED_PX)."""
        o = self.options
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < o.min_area_px:       # too small even for its bounding box (a speckle)
            return None, (x + w / 2, y + h / 2, 'small') if min(w, h) >= MIN_REPORTED_PX else None
        if x == 0 or y == 0 or x + w == width or y + h == height:
            return None, (x + w / 2, y + h / 2, 'border')      # clipped
        m = cv2.moments(contour)
        area = m['m00']     # of the polygon through the boundary pixels' centres: the pixels' count by
        pixels = area + 0.5 * cv2.arcLength(contour, True) + 1     # Pick's theorem (a 4 px dot: 12, not 7)
        centre = (x + w / 2, y + h / 2) if area <= 0 else (m['m10'] / area, m['m01'] / area)
        if pixels < o.min_area_px or area > o.max_area_fraction * width * height:
            return None, (*centre, 'small' if pixels < o.min_area_px else 'large')
        # eigenvalues of the covariance of the blob (times its area): the ellipse of equal moments
        half_trace, det = (m['mu20'] + m['mu02']) / 2, m['mu20'] * m['mu02'] - m['mu11'] ** 2
        root = np.sqrt(max(half_trace ** 2 - det, 0.0))
        low, high = half_trace - root, half_trace + root
        if low <= 0 or high > o.max_axis_ratio ** 2 * low:
            return None, (*centre, 'elongated')
        if area * area / (4.0 * np.pi * np.sqrt(det)) < o.min_circularity:
            return None, (*centre, 'not elliptic')
        if area < o.min_convexity * cv2.contourArea(cv2.convexHull(contour)):
            return None, (*centre, 'not convex')
        return (np.array(centre), 2 * np.sqrt(high / area), 2 * np.sqrt(low / area)), None

    def measure(self, gray: np.ndarray, centre: np.ndarray, a: float, b: float, margin: float):
        """Sub-pixel centroid, coverage area and semi-axes of the dot near `centre` (semi-axes a, b
        known to within `margin` px of its position); None if no such dot is there, whole and contrasted.

        Coverage c = (I - bg)/(fg - bg) summed over the disc of radius a + margin + edge_px around the
        centre, bg a plane fitted to the ring outside it, fg one fitted to the disc of radius b - margin
        - 1.5 inside the dot; measured again around the result when it is farther than RECENTRE_PX (and
        `margin`) (3 tries). Only the stencil's pixels are read. Something else in the ring or the
        disc: `dot_segmentation` instead (the dot measured without it)."""
        o, sign, (height, width) = self.options, -1.0 if self.dark else 1.0, gray.shape
        x, y = float(centre[0]), float(centre[1])
        expected = a + 1.0        # the largest semi-axis the dot may have grown to
        given = (x, y), a, b, margin
        for _ in range(3):
            reach = a + margin + 1.0
            if x < reach or y < reach or x + reach > width - 1 or y + reach > height - 1:
                return None       # the dot may be clipped by the image border
            r_weight = math.ceil(a + margin + o.edge_px)
            stencil = self._stencil(r_weight, max(int(b - margin - 1.5), 1), r_weight + o.ring_px, width)
            R, cx, cy = stencil.R, round(x), round(y)
            values = gray.ravel().take(stencil.offsets + (cy * width + cx), mode='clip').astype(np.float32)
            if R <= cx < width - R and R <= cy < height - R:
                planes, usable, weight = (stencil.fit @ values[:stencil.n_fit]).reshape(2, 3), None, None
            else:
                planes, usable = self._partial_fit(stencil, values, cx, cy, gray.shape)
                if planes is None:
                    return self._segmented(gray, *given, expected)
                weight = usable[stencil.n_ring:].astype(np.float32)
            if not self._ring_is_background(stencil, values, planes, usable):
                return self._segmented(gray, *given, expected)   # measured without what else is there
            planes[1] -= planes[0]                    # background and contrast planes, a + b·u + c·v
            if sign * planes[1, 0] < o.min_contrast:  # at the stencil's centre
                return None if usable is None else self._segmented(gray, *given, expected)
            background, contrast = planes @ stencil.moments[:3]     # over the weight disc
            coverage = values[stencil.n_ring:]
            coverage -= background
            coverage /= contrast
            if weight is not None:
                coverage *= weight
            m00, m10, m01, m20, m11, m02 = (stencil.moments @ coverage).tolist()
            if m00 <= 0:
                break
            u, v = m10 / m00, m01 / m00
            mu20, mu11, mu02 = m20 / m00 - u * u, m11 / m00 - u * v, m02 / m00 - v * v
            half_trace = (mu20 + mu02) / 2
            root = math.sqrt(max(half_trace ** 2 - (mu20 * mu02 - mu11 ** 2), 0.0))
            if half_trace + root <= 0:
                break             # the 'dot' is noise, or something else is in the way
            semi_axes = 2 * math.sqrt(half_trace + root), 2 * math.sqrt(max(half_trace - root, 0.0))
            shift = max(abs(cx + u - x), abs(cy + v - y))
            x, y = cx + u, cy + v
            if shift <= min(margin, RECENTRE_PX):
                if not self._only_the_dot(stencil, coverage, (u, v), min(semi_axes[0], expected)):
                    # another blob in the disc, which would bias the centroid: measured without it
                    return self._segmented(gray, *given, expected)
                return Blob(np.array([x, y]), m00, semi_axes)
            # the dot is not where it was assumed to be (its interior level was read off-centre, it may have
            # been cut): measure again there
            a, b, margin = max(a, semi_axes[0]), max(b, semi_axes[1]), shift
        return self._segmented(gray, *given, expected)

    def _segmented(self, gray: np.ndarray, centre: tuple, a: float, b: float, margin: float,
                   expected: float) -> Optional[Blob]:
        """The dot measured with its neighbours segmented out (`dot_segmentation`), or None."""
        measured = self._segmentation.measure(gray, centre, a, b, margin, expected)
        return None if measured is None else Blob(*measured)

    def _ring_is_background(self, stencil: '_Stencil', values: np.ndarray, planes: np.ndarray,
                            usable: Optional[np.ndarray]) -> bool:
        """True when every (usable) ring pixel is within max_background_deviation of the contrast from
        the background plane (the usual case: one reduction); else something else is there."""
        n_ring = stencil.n_ring
        residual = np.abs(values[:n_ring] - planes[0] @ stencil.ring_basis)
        if usable is not None:
            residual = residual[usable[:n_ring]]
        limit = self.options.max_background_deviation * abs(planes[1, 0] - planes[0, 0])
        return residual.size > 0 and float(residual.max()) <= limit

    def _only_the_dot(self, stencil: '_Stencil', coverage: np.ndarray, centre: tuple, radius: float) -> bool:
        """True when the measurement saw the dot alone: the weight disc beyond `radius` + 1.5 px from the
        centroid is background, no pixel there farther than max_foreign_coverage of the contrast from it
        (radius: the dot's major semi-axis, at most the one expected, so that a blob touching the dot,
        which stretches the measured one, is seen too). Pixels outside the image (not usable) are not
        judged (their coverage is 0)."""
        limit = self.options.max_foreign_coverage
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

    def _partial_fit(self, stencil: '_Stencil', values: np.ndarray, cx: int, cy: int, shape: tuple):
        """(background and foreground planes (2, 3), the stencil's usable pixels (N,) bool) of a stencil
        cut by the image border, from its usable pixels only; (None, None) when too few are left."""
        height, width = shape
        x, y = stencil.u + cx, stencil.v + cy
        usable = (x >= 0) & (y >= 0) & (x < width) & (y < height)
        n_ring, n_inner = stencil.n_ring, stencil.n_inner
        ring = np.flatnonzero(usable[:n_ring])
        inner = np.flatnonzero(usable[n_ring:n_ring + n_inner]) + n_ring
        background_fit = _plane_fit(stencil.u[ring], stencil.v[ring])
        foreground_fit = _plane_fit(stencil.u[inner], stencil.v[inner], stencil.inner_planar)
        if background_fit is None or foreground_fit is None:
            return None, None
        planes = np.stack((background_fit @ values[ring], foreground_fit @ values[inner]))
        return planes, usable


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
