"""What is printed around a dot target: the print's edge, digits, a logo, a large disc, a second target.

The renderer's test conditions for real prints (issue #10): a `PrintLayout` is drawn once into a
reflectance texture in the target's plane (`print_frame` coordinates, `TEXELS_PER_DOT` texels across
the smallest dot), which the renderer samples through the plane-to-image homography for every frame.
The dots themselves are not in the texture: the renderer draws them exactly, so that their ground
truth is exact; the clutter only needs to be there, with sharp edges. Distances are in diameters of
the largest dot, edge to edge.
"""
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import points_in_frame, transform
from socovs_ros.vision.target import DotTarget

#: Texture resolution: texels across the smallest dot (about 3 texels per image pixel for the paper's
#: 4 mm dot at 0.25 m).
TEXELS_PER_DOT = 64
#: Hershey simplex digits are about this many texels tall at font scale 1.
_DIGIT_HEIGHT = 22.0


@dataclass(frozen=True)
class PrintLayout:
    """Clutter printed around the dots. print_margin: the print's edge this far beyond the outer dots
    (None: the print fills the view); beyond it the surface has grey level surround_level (None: 70 %
    of the way from the print's level to the dots', so that it looks like a dot to a threshold)."""

    print_margin: Optional[float] = None
    surround_level: Optional[float] = None
    digits: bool = False                 # the dot's number (1, 2, ...) beside each dot, as tall as the dot
    logo: bool = False                   # a ring with a bar through it beside dot 0, 1.5 diameters wide
    second_target: bool = False          # a copy of the dots beside the target, along the plane's x
    disc: bool = False                   # a filled disc of the dots' level, 3 diameters wide, beside dot 0
    gap: float = 1.0                     # distance of the digits, the logo, the second target

    def validate(self) -> 'PrintLayout':
        for name in ('print_margin', 'gap'):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0.0):
                raise ConfigError(f'{name}: must be a number >= 0, got {value!r}')
        return self

    @property
    def empty(self) -> bool:
        return self.print_margin is None and not (self.digits or self.logo or self.second_target or self.disc)


@dataclass
class PrintTexture:
    """Reflectance (grey levels) over the plane: texel (row, col) is at plane (x0 + col·s, y0 + row·s)."""

    reflectance: np.ndarray    # (rows, cols) float32
    origin: np.ndarray         # (x0, y0), metres in the plane frame
    texel_m: float             # s
    outside_level: float       # beyond the texture


def _digit(text: str, height: float) -> np.ndarray:
    """Boolean ink mask of `text` in Hershey simplex, cropped to the ink, about `height` texels tall."""
    scale, thickness = height / _DIGIT_HEIGHT, max(int(round(3 * height / _DIGIT_HEIGHT)), 1)
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    canvas = np.zeros((h + base + 2 * thickness, w + 2 * thickness), np.uint8)
    cv2.putText(canvas, text, (thickness, h + thickness), cv2.FONT_HERSHEY_SIMPLEX, scale, 255, thickness)
    rows, cols = np.nonzero(canvas)
    return canvas[rows.min():rows.max() + 1, cols.min():cols.max() + 1] > 127


def print_frame(target: DotTarget) -> np.ndarray:
    """T_target_print of a planar target: origin at the dots' centroid, z along their normal, x along the
    target's x axis (y when x is normal to the plane), so that the print's edges run along the target's."""
    if not target.planar:
        raise ConfigError('print layout: needs a coplanar target')
    z = target.normals[0]
    x = np.eye(3)[0] if abs(z[0]) < 0.9 else np.eye(3)[1]
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    return transform(np.column_stack((x, np.cross(z, x), z)), target.points.mean(axis=0))


def draw_print(layout: PrintLayout, target: DotTarget, print_level: float, dot_level: float) -> PrintTexture:
    """The layout's reflectance texture for this target (planar) and these grey levels."""
    centres = points_in_frame(print_frame(target), target.points)[:, :2]
    radii = target.dot_diameters / 2
    d, s = float(target.dot_diameters.max()), float(target.dot_diameters.min()) / TEXELS_PER_DOT
    low, high = (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)
    span = high - low
    second_shift = np.array([span[0] + d * layout.gap, 0.0])
    reach = 2.5 * d * (1 + layout.gap) + (3.0 * d if layout.disc else 0.0)
    extent_low, extent_high = low - reach, high + reach
    if layout.second_target:
        extent_high = extent_high + second_shift
    if layout.print_margin is not None:
        reach = d * (layout.print_margin + 0.5)
        extent_low, extent_high = low - reach, high + reach
    shape = np.ceil((extent_high - extent_low) / s).astype(int)[::-1]
    texture = np.full(shape, int(round(print_level)), dtype=np.uint8)      # cv2.putText draws 8 bits only
    ink = int(round(dot_level))

    def texel(xy):
        return tuple(int(round(c)) for c in (np.asarray(xy) - extent_low) / s)

    if layout.digits:
        for i, (centre, radius) in enumerate(zip(centres, radii)):
            ink_mask = _digit(str(i + 1), 2 * radius / s)
            h, w = ink_mask.shape
            # beside the dot towards the target's centre line (x), its ink's near edge `gap` diameters away
            side = -1.0 if centre[0] > centres[:, 0].mean() else 1.0
            near = centre[0] + side * (radius + layout.gap * d)
            col, row = texel((near if side > 0 else near - w * s, centre[1] - h * s / 2))
            texture[row:row + h, col:col + w][ink_mask] = ink
    other = centres[1] if len(centres) > 1 else centres[0] + [d * 4, 0.0]
    direction = (other - centres[0]) / np.linalg.norm(other - centres[0])
    if layout.disc:      # on the far side of dot 0 from dot 1
        middle = centres[0] - direction * (radii[0] + layout.gap * d + 1.5 * d)
        cv2.circle(texture, texel(middle), int(round(1.5 * d / s)), ink, -1)
    if layout.logo:
        outer = 0.75 * d
        middle = centres[0] + direction * (radii[0] + layout.gap * d + outer)
        cv2.circle(texture, texel(middle), int(round(0.8 * outer / s)), ink,
                   max(int(round(0.3 * outer / s)), 1))
        bar = np.array([[-outer, -0.12 * outer], [outer, -0.12 * outer], [outer, 0.12 * outer],
                        [-outer, 0.12 * outer]]) + middle
        cv2.fillPoly(texture, [np.array([texel(p) for p in bar], dtype=np.int32)], ink)
    if layout.second_target:
        for centre, radius in zip(centres, radii):
            cv2.circle(texture, texel(centre + second_shift), int(round(radius / s)), ink, -1)
    outside = print_level
    if layout.print_margin is not None:
        outside = layout.surround_level if layout.surround_level is not None else \
            print_level + 0.7 * (dot_level - print_level)
        edge = int(round(0.5 * d / s))
        outside = float(np.clip(round(outside), 0, 255))
        texture[:edge] = texture[-edge:] = outside
        texture[:, :edge] = texture[:, -edge:] = outside
    return PrintTexture(texture.astype(np.float32), extent_low, s, float(outside))
