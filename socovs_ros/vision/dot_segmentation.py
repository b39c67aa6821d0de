"""A dot measured beside other things: the neighbours are segmented out of the measurement, not the dot.

`DotMeasurer.measure` reads a disc around the dot and a ring around that; when something else is
in them (a print edge, a printed digit, another blob, the bright clutter around a small target),
`SegmentedMeasurement.measure` measures the dot in a window of its own shape instead:
1. levels: the dot's (median of its interior) and the background's (median of a 2 px annulus just
   outside the dot's expected rim), so a neighbour 2 px or more from the rim moves neither;
2. coverage c = (I - bg)/(fg - bg); the dot's core is the connected region of c > 1/2 nearest the
   predicted centre, its region the connected pixels above max_background_deviation nearer to that
   core than to any other; every other pixel beyond that deviation, of either sign, is foreign;
3. the background is a plane fitted to a ring ring_px wide, NEAR_PX beyond the dot's region, without
   the foreign pixels dilated by 1 px; the dot's level is the median of its region 2 px inside its
   edge; 2 and 3 once more with these unless they moved by less than SETTLED;
4. the centroid, area and semi-axes are the coverage's moments over the dot's region dilated by
   NEAR_PX (its blur), minus the foreign pixels dilated by 1 px (not the dot's own) and minus their
   mirror image through the dot's centre (what is cut on one side is cut on the other: a symmetric
   dot's centroid stays unbiased).
The dot itself must be whole and solid: a core with a hole (a ring of a logo), a region that reaches
beyond the dot's expected size (a blob touching it, an occluder of the dot's level) is not measured
(None), nor one with less than
min_background_fraction of its ring left as background.
"""
import math

import cv2
import numpy as np

#: The background ring starts this far beyond the dot's region (c > max_background_deviation).
NEAR_PX = 2
#: The levels are settled (the segments are not computed again) when they moved by less than this
#: fraction of the contrast.
SETTLED = 0.02
#: Foreign regions are dilated by this structuring element before they are cut out (their blur).
_CUT = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
_DEEP = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


class SegmentedMeasurement:
    """`measure` of one polarity with the tracker's options (TrackerOptions); see the module's docstring."""

    def __init__(self, options, dark: bool):
        self.options = options
        self.sign = -1.0 if dark else 1.0
        self._outer = _disc(NEAR_PX + options.ring_px)
        self._inner = _disc(NEAR_PX)

    def measure(self, gray: np.ndarray, centre, a: float, b: float, margin: float, expected: float,
                again: bool = True):
        """(centroid (2,), coverage area, semi-axes) of the dot near `centre` (semi-axes a >= b, within
        `margin` px), or None (no whole, contrasted dot there, or too little background around it).
        A dot found farther than `margin` away is measured once `again` around where it was found (its
        window was cut)."""
        o = self.options
        x, y = float(centre[0]), float(centre[1])
        height, width = gray.shape
        R = int(math.ceil(a + margin + max(o.edge_px, NEAR_PX + o.ring_px) + 1))
        x0, y0, x1, y1 = max(round(x) - R, 0), max(round(y) - R, 0), \
            min(round(x) + R + 1, width), min(round(y) + R + 1, height)
        patch = gray[y0:y1, x0:x1].astype(np.float32) * self.sign
        u, v = np.arange(x0, x1, dtype=np.float32)[None, :], np.arange(y0, y1, dtype=np.float32)[:, None]
        r = np.hypot(u - x, v - y)
        interior = r <= max(b - margin - 1.0, 1.0)
        annulus = (r > a + margin + 0.5) & (r <= a + margin + 2.5)
        if not interior.any() or not annulus.any():
            return None
        foreground = float(np.median(patch[interior]))
        plane = np.full_like(patch, float(np.median(patch[annulus])))
        centre_index = min(round(y), y1 - 1) - y0, min(round(x), x1 - 1) - x0
        levels = None
        for step in range(3):
            contrast = foreground - float(plane[centre_index])
            if contrast < o.min_contrast:
                return None
            coverage = (patch - plane) / contrast
            if step == 2 or (levels is not None and max(abs(foreground - levels[0]), abs(
                    float(plane[centre_index]) - levels[1])) <= SETTLED * contrast):
                break             # the coverage of the last levels, in the last segments
            levels = foreground, float(plane[centre_index])
            segments = self._segments(coverage, r, b + margin)
            if segments is None:
                return None
            dot, region, ring, nominal = segments
            if np.count_nonzero(ring) < max(o.min_background_fraction * nominal, 6):
                return None       # too little background left around the dot: occluded, cluttered
            plane = _background_plane(patch, u - x, v - y, ring)
            foreground = _interior_level(patch, dot)
        measured = _moments(coverage * region, u, v, dot, expected, o.max_foreign_coverage)
        if again and measured is not None and max(abs(measured[0][0] - x), abs(measured[0][1] - y)) > margin:
            return self.measure(gray, measured[0], a, b, 1.0, expected, again=False)
        return measured

    def _segments(self, coverage: np.ndarray, r: np.ndarray, reach: float):
        """(the dot's region (uint8), the measurement region (float32 0/1), the background ring (bool),
        the ring's size before the foreign pixels are cut) of a coverage patch; None when no dot core
        (c > 1/2) is within `reach` of the centre, or when that core has a hole (a ring, not a dot).
        Each pixel above max_background_deviation belongs to the nearest core (a blurred neighbour 2 px
        away meets the dot below 1/2): the dot's, connected to it, are its region; the others and those
        darker than the background by that much are foreign."""
        o = self.options
        core = (coverage > 0.5).astype(np.uint8)
        near = np.where(core > 0, r, np.inf)
        nearest = np.unravel_index(int(np.argmin(near)), near.shape)
        if not near[nearest] <= reach:
            return None
        _, cores = cv2.connectedComponents(core, connectivity=4)
        own = (cores == cores[nearest]).astype(np.uint8)
        _, hierarchy = cv2.findContours(own, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if len(hierarchy[0]) > 1:
            return None           # the core has a hole: a ring (a logo), not a dot
        above = coverage > o.max_background_deviation
        dot = _component(above, nearest)
        if ((dot > 0) & (core > 0) & (cores != cores[nearest])).any():     # another core in the region
            _, labels = cv2.distanceTransformWithLabels(1 - core, cv2.DIST_L2, 3,
                                                        labelType=cv2.DIST_LABEL_CCOMP)
            dot = _component(above & (labels == labels[nearest]), nearest)
        foreign = (above & (dot == 0)) | (coverage < -o.max_background_deviation)
        cut = (cv2.dilate(foreign.astype(np.uint8), _CUT) > 0) & (dot == 0)
        grown = cv2.dilate(dot, self._inner) > 0
        region = grown & ~cut
        if (region != grown).any():    # something is cut out of the region: its mirror image too
            region &= ~_mirrored(cut & grown, dot)
        ring = (cv2.dilate(dot, self._outer) > 0) & ~grown
        return dot, region.astype(np.float32), ring & ~cut, int(np.count_nonzero(ring))


def _component(mask: np.ndarray, seed: tuple) -> np.ndarray:
    """The 4-connected region of `mask` holding `seed` (uint8 0/1)."""
    _, parts = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    return (parts == parts[seed]).astype(np.uint8)


def _interior_level(patch: np.ndarray, dot: np.ndarray) -> float:
    """The dot's level: the median of its region 2 px or more inside its edge (1 px for a small dot, its
    brightest pixel for a tiny one)."""
    for kernel in (_DEEP, _CUT):
        interior = cv2.erode(dot, kernel) > 0
        if interior.any():
            return float(np.median(patch[interior]))
    return float(patch[dot > 0].max())


def _mirrored(mask: np.ndarray, dot: np.ndarray) -> np.ndarray:
    """`mask` reflected through the centre of the dot's region (rounded to half a pixel)."""
    rows, cols = np.nonzero(dot)
    twice_r, twice_c = int(round(2 * rows.mean())), int(round(2 * cols.mean()))
    mr, mc = np.nonzero(mask)
    mr, mc = twice_r - mr, twice_c - mc
    inside = (mr >= 0) & (mc >= 0) & (mr < mask.shape[0]) & (mc < mask.shape[1])
    out = np.zeros_like(mask)
    out[mr[inside], mc[inside]] = True
    return out


def _background_plane(patch: np.ndarray, du: np.ndarray, dv: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """The least-squares plane a + b·du + c·dv through the ring's pixels, over the patch (their mean
    when they lie on a line)."""
    rows, cols = np.nonzero(ring)
    su, sv = np.broadcast_to(du, ring.shape)[rows, cols], np.broadcast_to(dv, ring.shape)[rows, cols]
    values = patch[rows, cols]
    design = np.stack((np.ones_like(su), su, sv))
    normal = design @ design.T
    if np.linalg.det(normal) > 1e-9 * len(values) * normal[1, 1] * normal[2, 2]:
        coefficients = np.linalg.solve(normal, design @ values)
    else:
        coefficients = np.array([float(values.mean()), 0.0, 0.0])
    return (coefficients[0] + coefficients[1] * du + coefficients[2] * dv).astype(np.float32)


def _moments(weights: np.ndarray, u: np.ndarray, v: np.ndarray, dot: np.ndarray, radius: float,
             limit: float):
    """(centroid, area, semi-axes) of coverage weights over pixel coordinates (u, v); None for noise or
    when the dot's region reaches beyond its major semi-axis (at most `radius`) + 1.5 px with a coverage
    above `limit` (something touches it)."""
    m00 = float(weights.sum())
    if m00 <= 0:
        return None
    cu, cv = float((weights * u).sum()) / m00, float((weights * v).sum()) / m00
    du, dv = u - cu, v - cv
    mu20, mu11, mu02 = (float((weights * p).sum()) / m00 for p in (du * du, du * dv, dv * dv))
    half_trace = (mu20 + mu02) / 2
    root = math.sqrt(max(half_trace ** 2 - (mu20 * mu02 - mu11 ** 2), 0.0))
    if half_trace + root <= 0:
        return None
    semi_axes = 2 * math.sqrt(half_trace + root), 2 * math.sqrt(max(half_trace - root, 0.0))
    reach = min(semi_axes[0], radius) + 1.5
    touching = (dot > 0) & (du * du + dv * dv > reach * reach) & (weights > limit)
    if touching.any():
        return None
    return np.array([cu, cv]), m00, semi_axes
