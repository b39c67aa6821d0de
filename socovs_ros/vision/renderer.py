"""Synthetic camera images of a dot target, with the ground truth of every image.

Each dot is the exact image of a circle (the conic of `projected_circle`), drawn with analytic
anti-aliasing: a pixel's coverage is the area of the unit pixel square on the inside of the tangent
line of the ellipse boundary (the edge's signed distance and direction, computed in the distorted
image through the Jacobian of the undistortion map). Lens distortion (any model of core.camera) is rendered by
inverse-mapping every pixel of a dot's bounding box to undistorted coordinates. The scene is
radiometric: image = lighting (a gradient, vignetting) × reflectance, blurred (defocus, then motion),
plus Gaussian noise, clipped to 8 bits, optionally JPEG-compressed; pixels outside the image are
simply not seen. What is printed around the dots (the print's edge, digits, a logo, a second target:
`print_layout.PrintLayout`) is sampled from its texture in the target plane through the plane's
homography, 4 samples per pixel. Without a print layout the background (lighting, texture, blur)
is cached, so a frame costs the dots' bounding boxes and the noise.

A fiducial marker (vision.fiducial) is drawn the same way as a print: its bits
(cv2.aruco.generateImageMarker, MARKER_TEXELS_PER_CELL texels a cell, the quiet zone around) are a
texture of the tag plane (texel edges on the cell edges) sampled through the exact homography at the
MARKER_SAMPLES points of each pixel.
Pixel centres are at integer coordinates (OpenCV's convention, that of core.camera and the tracker).
"""
from collections import OrderedDict
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_points
from socovs_ros.vision.camera_info import undistort_points
from socovs_ros.vision.fiducial import QUIET_ZONE_CELLS, FiducialTarget
from socovs_ros.vision.print_layout import PrintLayout, PrintTexture, draw_print, print_frame
from socovs_ros.vision.projected_circle import circle_boundaries, circle_conics
from socovs_ros.vision.target import DotTarget

ENCODINGS = ('mono8', 'bgr8')
#: Default grey levels (background, dot) for each polarity.
DEFAULT_LEVELS = {'dark_on_light': (200.0, 40.0), 'light_on_dark': (40.0, 220.0)}
#: A marker's texture: texels across one cell of its bits ...
MARKER_TEXELS_PER_CELL = 64
#: Sample points of a pixel (offsets from its centre) for a print layout: a 2 x 2 grid ...
PRINT_SAMPLES = ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25))
#: ... and for a marker a 4 x 4 grid (its texture interpolated linearly: each sample is the mean over
#: about a texel, so that an edge's coverage is not quantised in steps of the samples).
MARKER_SAMPLES = tuple((du, dv) for dv in np.arange(-0.375, 0.5, 0.25) for du in np.arange(-0.375, 0.5, 0.25))
_CACHE_SIZE = 8
_cache = OrderedDict()


@dataclass(frozen=True)
class RenderOptions:
    """How the scene looks. Grey levels are those of the print under unit lighting."""

    encoding: str = 'mono8'
    background_level: Optional[float] = None   # None: 200 dark_on_light, 40 light_on_dark
    dot_level: Optional[float] = None          # None: 40 dark_on_light, 220 light_on_dark
    texture_amplitude: float = 0.0             # relative std of the background's reflectance
    texture_scale_px: float = 6.0              # correlation length of the texture
    lighting_gradient: float = 0.0             # relative change of the lighting across the image width
    lighting_direction_deg: float = 0.0        # direction of the gradient in the image (0: along +u)
    noise_sigma: float = 0.0                   # Gaussian noise, grey levels
    blur_sigma: float = 0.0                    # Gaussian blur (defocus), pixels
    motion_blur_px: float = 0.0                # length of a linear motion blur (box along a line), pixels
    motion_direction_deg: float = 0.0          # its direction in the image (0: along +u)
    vignetting: float = 0.0                    # relative loss of light in the image corners (quadratic in r)
    jpeg_quality: Optional[int] = None         # JPEG-compress the image at this quality (1-100)
    print_layout: PrintLayout = PrintLayout()  # what is printed around the dots
    seed: Optional[int] = None                 # noise realisation; None: a new one every call

    def levels(self, polarity: str) -> tuple:
        background, dot = DEFAULT_LEVELS[polarity]
        return (background if self.background_level is None else float(self.background_level),
                dot if self.dot_level is None else float(self.dot_level))

    def validate(self) -> 'RenderOptions':
        if self.encoding not in ENCODINGS:
            raise ConfigError(f'encoding: expected one of {", ".join(ENCODINGS)}, got {self.encoding!r}')
        for name in ('texture_amplitude', 'noise_sigma', 'blur_sigma', 'lighting_gradient', 'motion_blur_px',
                     'vignetting'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ConfigError(f'{name}: must be a number >= 0, got {value!r}')
        if not self.texture_scale_px > 0:
            raise ConfigError(f'texture_scale_px: must be positive, got {self.texture_scale_px!r}')
        if self.lighting_gradient >= 2.0:
            raise ConfigError('lighting_gradient: must be below 2 (the lighting would turn negative)')
        if self.vignetting >= 1.0:
            raise ConfigError('vignetting: must be below 1 (the corners would get no light)')
        quality = self.jpeg_quality
        if quality is not None and not (isinstance(quality, int) and 1 <= quality <= 100):
            raise ConfigError(f'jpeg_quality: must be an integer in 1..100, got {quality!r}')
        self.print_layout.validate()
        return self


@dataclass
class RenderedImage:
    """An image and its ground truth."""

    image: np.ndarray                   # (H, W) mono8 or (H, W, 3) bgr8, uint8
    centres_px: np.ndarray              # (n, 2) projected dot centres as they appear in the (distorted) image
    centres_undistorted_px: np.ndarray  # (n, 2) the same without lens distortion
    visible: np.ndarray                 # (n,) bool: the whole dot is in front of the camera and in the image
    T_camera_target: np.ndarray         # 4x4


def _cached(key, build):
    if key not in _cache:
        _cache[key] = build()
        if len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return _cache[key]


def _undistortion_map(camera: PinholeCamera) -> np.ndarray:
    """Undistorted pixel coordinates (H, W, 2) of every pixel centre of the distorted image."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    pixels = np.stack((u, v), axis=-1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    undistorted = undistort_points(camera, pixels.reshape(-1, 2), criteria)
    return undistorted.reshape(camera.height, camera.width, 2)


def _background(width: int, height: int, options: RenderOptions, level: float) -> dict:
    """Lighting L (H, W), the paper's grain (1 + texture), background radiance L·ρ_bg, and its blurred
    version."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    angle = np.radians(options.lighting_direction_deg)
    along = u * np.cos(angle) + v * np.sin(angle)
    lighting = 1.0 + options.lighting_gradient * (along - along.mean()) / width
    if options.vignetting > 0:
        r2 = ((u - (width - 1) / 2) ** 2 + (v - (height - 1) / 2) ** 2) / ((width ** 2 + height ** 2) / 4)
        lighting *= 1.0 - options.vignetting * r2
    grain = np.ones((height, width), dtype=np.float32)
    if options.texture_amplitude > 0:
        white = np.random.default_rng(1).standard_normal((height, width)).astype(np.float32)
        texture = cv2.GaussianBlur(white, (0, 0), options.texture_scale_px)
        grain += options.texture_amplitude * texture / texture.std()
    radiance = lighting * grain * level
    return {'lighting': lighting, 'grain': grain, 'radiance': radiance, 'blurred': _blur(radiance, options)}


def _blur(radiance: np.ndarray, options: RenderOptions, border: int = cv2.BORDER_REFLECT_101) -> np.ndarray:
    """Defocus (Gaussian) then motion blur (a centred box along a line: the centroid stays)."""
    if options.blur_sigma > 0:
        radiance = cv2.GaussianBlur(radiance, (0, 0), options.blur_sigma, borderType=border)
    if options.motion_blur_px > 0:
        kernel = _motion_kernel(options.motion_blur_px, options.motion_direction_deg)
        radiance = cv2.filter2D(radiance, -1, kernel, borderType=border)
    return radiance


def _motion_kernel(length: float, direction_deg: float) -> np.ndarray:
    """Normalised kernel of a line `length` px long through the centre (anti-aliased by supersampling)."""
    half = int(np.ceil(length / 2)) + 1
    kernel = np.zeros((2 * half + 1, 2 * half + 1), np.float32)
    angle = np.radians(direction_deg)
    for t in np.linspace(-length / 2, length / 2, 8 * int(np.ceil(length)) + 1):
        x, y = half + t * np.cos(angle), half + t * np.sin(angle)
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        kernel[y0, x0] += (1 - fx) * (1 - fy)
        kernel[y0, x0 + 1] += fx * (1 - fy)
        kernel[y0 + 1, x0] += (1 - fx) * fy
        kernel[y0 + 1, x0 + 1] += fx * fy
    return kernel / kernel.sum()


def _print_reflectance(camera: PinholeCamera, print_texture: PrintTexture, T_camera_plane: np.ndarray,
                       umap: Optional[np.ndarray], samples: tuple = PRINT_SAMPLES,
                       window: Optional[tuple] = None) -> np.ndarray:
    """Reflectance (H, W) of the print seen through the camera, or of its `window` (x0, y0, x1, y1) of the
    image: the mean over the sample points (du, dv) of each pixel (offsets from its centre) of the
    texture, each through the plane-to-image homography (rays missing the plane see the surround)."""
    K = camera.matrix
    H_image_plane = K @ np.column_stack((T_camera_plane[:3, 0], T_camera_plane[:3, 1], T_camera_plane[:3, 3]))
    H_plane_image = np.linalg.inv(H_image_plane)
    x0, y0, x1, y1 = window or (0, 0, camera.width, camera.height)
    if umap is None:
        u, v = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
    else:
        u, v = umap[y0:y1, x0:x1, 0].astype(np.float64), umap[y0:y1, x0:x1, 1].astype(np.float64)
    total = np.zeros(u.shape, np.float32)
    s, (x0, y0) = print_texture.texel_m, print_texture.origin
    for du, dv in samples:
        X = H_plane_image[:, 0, None, None] * (u + du) + H_plane_image[:, 1, None, None] * (v + dv) \
            + H_plane_image[:, 2, None, None]
        behind = X[2] <= 0
        w = np.where(behind, 1.0, X[2])
        map_x = np.where(behind, -1e6, (X[0] / w - x0) / s).astype(np.float32)
        map_y = np.where(behind, -1e6, (X[1] / w - y0) / s).astype(np.float32)
        total += cv2.remap(print_texture.reflectance, map_x, map_y, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=print_texture.outside_level)
    return total / len(samples)


def _warped_reflectance(camera: PinholeCamera, print_texture: PrintTexture, T_camera_plane: np.ndarray,
                        samples: tuple, window: tuple) -> Optional[np.ndarray]:
    """`_print_reflectance` without lens distortion by cv2.warpPerspective (one homography per sample
    point, about 4 times faster); None when a ray of the window misses the plane (then a homography
    does not describe the image)."""
    K = camera.matrix
    H_image_plane = K @ np.column_stack((T_camera_plane[:3, 0], T_camera_plane[:3, 1], T_camera_plane[:3, 3]))
    x0, y0, x1, y1 = window
    corners = np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x0, y1, 1.0], [x1, y1, 1.0]])
    if not (np.linalg.solve(H_image_plane, corners.T)[2] > 0).all():     # w is affine in the pixel
        return None
    s, (ox, oy) = print_texture.texel_m, print_texture.origin
    plane_to_texel = np.array([[1 / s, 0.0, -ox / s], [0.0, 1 / s, -oy / s], [0.0, 0.0, 1.0]])
    total = np.zeros((y1 - y0, x1 - x0), np.float32)
    for du, dv in samples:
        shift = np.array([[1.0, 0.0, x0 + du], [0.0, 1.0, y0 + dv], [0.0, 0.0, 1.0]])
        M = plane_to_texel @ np.linalg.solve(H_image_plane, shift)
        total += cv2.warpPerspective(print_texture.reflectance, M, (x1 - x0, y1 - y0),
                                     flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=print_texture.outside_level)
    return total / len(samples)


def marker_texture(target: FiducialTarget, print_level: float, ink_level: float) -> PrintTexture:
    """The marker and its quiet zone as a texture of the tag plane (x right, y up: the printed top row
    at y = +size / 2); texel edges fall on the cell edges, so the black square's edge is exact."""
    k = MARKER_TEXELS_PER_CELL
    bits = np.pad(target.bits(k), QUIET_ZONE_CELLS * k, constant_values=255)[::-1]
    reflectance = ink_level + (print_level - ink_level) * bits.astype(np.float32) / 255.0
    texel = target.size / (target.cells * k)
    origin = np.full(2, -bits.shape[0] / 2 * texel + texel / 2)
    return PrintTexture(np.ascontiguousarray(reflectance, dtype=np.float32), origin, texel, print_level)


def _noise_field(width: int, height: int) -> np.ndarray:
    """Unit Gaussian noise, twice the image size: each frame uses a random window of it."""
    return np.random.default_rng(2).standard_normal((2 * height, 2 * width), dtype=np.float32)


def pixel_coverage(distance: np.ndarray, nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """Area of a unit pixel inside a straight edge at signed `distance` (> 0 outside) from its centre.

    (nx, ny) is the edge's unit normal. The pixel's extent along the normal is the sum of two uniform
    variables of widths |nx| and |ny|, so the area is the CDF of their trapezoidal density at -distance.
    """
    a = np.maximum(np.maximum(np.abs(nx), np.abs(ny)), 0.5)    # >= 1/√2 for a unit normal
    b = np.maximum(np.minimum(np.abs(nx), np.abs(ny)), 1e-9)
    h, k, t = (a + b) / 2, (a - b) / 2, -distance
    ramp_up = (t + h) ** 2 / (2 * a * b)
    flat = b / (2 * a) + (t + k) / a
    ramp_down = 1.0 - (h - t) ** 2 / (2 * a * b)
    coverage = np.where(t < -k, ramp_up, np.where(t <= k, flat, ramp_down))
    return np.where(t <= -h, 0.0, np.where(t >= h, 1.0, coverage))


def _dot_coverage(conic: np.ndarray, x0: int, y0: int, x1: int, y1: int, umap: Optional[np.ndarray]):
    """Coverage (y1 - y0, x1 - x0) of pixels by the ellipse `conic` (undistorted pixels)."""
    if umap is None:
        u, v = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
        du_dx = dv_dy = 1.0
        du_dy = dv_dx = 0.0
    else:
        # one pixel of margin for the Jacobian's central differences
        xa, ya = max(x0 - 1, 0), max(y0 - 1, 0)
        window = umap[ya:min(y1 + 1, umap.shape[0]), xa:min(x1 + 1, umap.shape[1])]
        du_dy, du_dx = np.gradient(window[..., 0])
        dv_dy, dv_dx = np.gradient(window[..., 1])
        inner = (slice(y0 - ya, y0 - ya + y1 - y0), slice(x0 - xa, x0 - xa + x1 - x0))
        u, v = window[inner + (0,)], window[inner + (1,)]
        du_dx, du_dy, dv_dx, dv_dy = du_dx[inner], du_dy[inner], dv_dx[inner], dv_dy[inner]
    (a, b, d), (_, c, e), (_, _, f) = conic
    q = a * u * u + 2 * b * u * v + c * v * v + 2 * d * u + 2 * e * v + f
    gu, gv = 2 * (a * u + b * v + d), 2 * (b * u + c * v + e)
    gx, gy = gu * du_dx + gv * dv_dx, gu * du_dy + gv * dv_dy
    norm = np.maximum(np.hypot(gx, gy), 1e-12)
    return pixel_coverage(q / norm, gx / norm, gy / norm)


def _sensor(image: np.ndarray, options: RenderOptions) -> np.ndarray:
    """The sensor's side of a radiance image: noise, 8-bit quantisation, JPEG, the output encoding."""
    height, width = image.shape[:2]
    if options.noise_sigma > 0:
        rng = np.random.default_rng(options.seed)
        noise = _cached(('noise', width, height), lambda: _noise_field(width, height))
        oy, ox = rng.integers(0, height + 1), rng.integers(0, width + 1)
        image += options.noise_sigma * noise[oy:oy + height, ox:ox + width]
    np.clip(image, 0.0, 255.0, out=image)
    image = cv2.convertScaleAbs(image)
    if options.jpeg_quality is not None:
        image = cv2.imdecode(cv2.imencode('.jpg', image, [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality])[1],
                             cv2.IMREAD_GRAYSCALE)
    if options.encoding == 'bgr8':
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return image


def render_target(camera: PinholeCamera, target, T_camera_target: np.ndarray,
                  options: RenderOptions = RenderOptions()) -> RenderedImage:
    """Render the target (a DotTarget or a FiducialTarget) seen from T_camera_target (the target in the
    camera optical frame)."""
    options.validate()
    T = np.asarray(T_camera_target, dtype=float)
    width, height = camera.width, camera.height
    levels = options.levels(target.polarity)
    scene = _cached(('background', width, height, levels[0], options.texture_amplitude,
                     options.texture_scale_px, options.lighting_gradient, options.lighting_direction_deg,
                     options.vignetting, options.blur_sigma, options.motion_blur_px,
                     options.motion_direction_deg),
                    lambda: _background(width, height, options, levels[0]))
    umap = None if not camera.has_distortion else \
        _cached(('undistortion', camera), lambda: _undistortion_map(camera))
    if isinstance(target, FiducialTarget):
        image, visible = _marker_image(camera, target, T, scene, umap, options, levels)
    else:
        image, visible = _dot_image(camera, target, T, scene, umap, options, levels)
    image = _sensor(image, options)
    centres_camera = transform_points(T, target.points)
    in_front = centres_camera[:, 2] > 0
    centres = np.full((len(target.points), 2), np.nan)
    centres_undistorted = np.full((len(target.points), 2), np.nan)
    centres[in_front] = camera.project(centres_camera[in_front])
    centres_undistorted[in_front] = camera.project(centres_camera[in_front], distort=False)
    return RenderedImage(image, centres, centres_undistorted, visible, T.copy())


def _marker_image(camera: PinholeCamera, target: FiducialTarget, T: np.ndarray, scene: dict,
                  umap: Optional[np.ndarray], options: RenderOptions, levels: tuple) -> tuple:
    """Radiance (H, W) of a marker and its quiet zone, and which corners are in the image (4,)."""
    if not options.print_layout.empty:
        raise ConfigError('print_layout: not drawn around a fiducial marker')
    texture = _cached(('marker', target, levels), lambda: marker_texture(target, *levels))
    reflectance = np.full((camera.height, camera.width), texture.outside_level, np.float32)
    window = _texture_window(camera, texture, T)
    if window is not None:
        warped = None if umap is not None else _warped_reflectance(camera, texture, T, MARKER_SAMPLES, window)
        reflectance[window[1]:window[3], window[0]:window[2]] = \
            _print_reflectance(camera, texture, T, umap, MARKER_SAMPLES, window) if warped is None else warped
    image = _blur(scene['lighting'] * scene['grain'] * reflectance, options)
    corners = transform_points(T, target.points)
    visible = corners[:, 2] > 0
    corners_px = camera.project(corners[visible])
    visible[visible] = (corners_px >= 0).all(axis=1) & (corners_px[:, 0] <= camera.width - 1) & \
        (corners_px[:, 1] <= camera.height - 1)
    return image, visible


def _texture_window(camera: PinholeCamera, texture: PrintTexture, T_camera_plane: np.ndarray):
    """(x0, y0, x1, y1) of the image that holds the texture's image (its outline projected, 2 px around:
    lens distortion bends the outline between the points), the whole image when part of it is behind
    the camera, None when it is not in the image."""
    rows, cols = texture.reflectance.shape
    s, (x0, y0) = texture.texel_m, texture.origin - texture.texel_m / 2
    t = np.linspace(0.0, 1.0, 17)[:, None]
    corners = np.array([[x0, y0], [x0 + cols * s, y0], [x0 + cols * s, y0 + rows * s], [x0, y0 + rows * s]])
    outline = np.concatenate([a + t * (b - a) for a, b in zip(corners, np.roll(corners, -1, axis=0))])
    points = transform_points(T_camera_plane, np.column_stack((outline, np.zeros(len(outline)))))
    if not (points[:, 2] > 0).all():
        return 0, 0, camera.width, camera.height
    px = camera.project(points)
    low = np.clip(np.floor(px.min(axis=0)) - 2, 0, (camera.width, camera.height)).astype(int)
    high = np.clip(np.ceil(px.max(axis=0)) + 3, 0, (camera.width, camera.height)).astype(int)
    return None if (high <= low).any() else (low[0], low[1], high[0], high[1])


def _dot_image(camera: PinholeCamera, target: DotTarget, T: np.ndarray, scene: dict,
               umap: Optional[np.ndarray], options: RenderOptions, levels: tuple) -> tuple:
    """Radiance (H, W) of the dots (exact conics) on the scene or the print layout, and which dots are
    wholly in the image (n,)."""
    width, height = camera.width, camera.height
    background_level, dot_level = levels
    layout = options.print_layout
    if layout.empty:
        image = scene['blurred'].copy()
    else:
        print_texture = _cached(('print', layout, target.points.tobytes(), target.dot_diameters.tobytes(),
                                 background_level, dot_level),
                                lambda: draw_print(layout, target, background_level, dot_level))
        reflectance = _print_reflectance(camera, print_texture, T @ print_frame(target), umap)
        scene = dict(scene, radiance=scene['lighting'] * scene['grain'] * reflectance)
        image = _blur(scene['radiance'], options)

    radii = target.dot_diameters / 2
    conics = circle_conics(camera.matrix, T, target.points, target.dot_axes, radii)
    boundaries = circle_boundaries(T, target.points, target.dot_axes, radii)
    visible = np.zeros(len(radii), dtype=bool)
    margin = 2 + int(np.ceil(4 * options.blur_sigma + options.motion_blur_px / 2))
    for i, conic in enumerate(conics):
        if not np.all(np.isfinite(conic)):
            continue
        boundary_px = camera.project(boundaries[i])
        low, high = np.floor(boundary_px.min(axis=0)), np.ceil(boundary_px.max(axis=0))
        visible[i] = low[0] >= 0 and low[1] >= 0 and high[0] <= width - 1 and high[1] <= height - 1
        x0, y0 = max(int(low[0]) - margin, 0), max(int(low[1]) - margin, 0)
        x1, y1 = min(int(high[0]) + margin + 1, width), min(int(high[1]) + margin + 1, height)
        if x1 <= x0 or y1 <= y0:
            continue
        coverage = _dot_coverage(conic, x0, y0, x1, y1, umap)
        region = (slice(y0, y1), slice(x0, x1))
        change = (scene['lighting'][region] * dot_level - scene['radiance'][region]) * coverage
        image[region] += _blur(change.astype(np.float32), options, cv2.BORDER_CONSTANT)

    return image, visible
