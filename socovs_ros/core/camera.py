"""Pinhole camera with the distortion models of ROS's CameraInfo: projection, normalised <-> pixel.

plumb_bob [k1, k2, p1, p2, k3] and rational_polynomial [k1, k2, p1, p2, k3, k4, k5, k6] are OpenCV's
standard model (the latter with CALIB_RATIONAL_MODEL); equidistant [k1, k2, k3, k4] is OpenCV's
fisheye model (cv2.fisheye), as image_pipeline and camera_calibration use them.
"""
from dataclasses import dataclass, field, replace

import numpy as np

from socovs_ros.core.errors import ConfigError

#: The coefficients of each distortion model, in CameraInfo's order.
DISTORTION_COEFFICIENTS = {'plumb_bob': ('k1', 'k2', 'p1', 'p2', 'k3'),
                           'rational_polynomial': ('k1', 'k2', 'p1', 'p2', 'k3', 'k4', 'k5', 'k6'),
                           'equidistant': ('k1', 'k2', 'k3', 'k4')}


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a pinhole camera; `distortion` holds the coefficients of `distortion_model`
    (plumb_bob: 5, rational_polynomial: 8, equidistant: 4; shorter lists are padded with zeros)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    distortion_model: str = 'plumb_bob'

    def __post_init__(self):
        if not (self.width > 0 and self.height > 0):
            raise ConfigError(
                f'camera: width and height must be positive, got {self.width}x{self.height}')
        for name in ('fx', 'fy'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f'camera: {name} must be a positive number, got {value}')
        for name in ('cx', 'cy'):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f'camera: {name} must be finite')
        names = DISTORTION_COEFFICIENTS.get(self.distortion_model)
        if names is None:
            raise ConfigError(f'camera: distortion_model {self.distortion_model!r} is not one of '
                              f'{", ".join(DISTORTION_COEFFICIENTS)}')
        d = tuple(float(v) for v in self.distortion)
        if len(d) < len(names):
            d = d + (0.0,) * (len(names) - len(d))
        if len(d) != len(names) or not all(np.isfinite(d)):
            raise ConfigError(f'camera: distortion must be {len(names)} finite {self.distortion_model} '
                              f'coefficients [{", ".join(names)}], got {len(d)}')
        object.__setattr__(self, 'distortion', d)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(v != 0.0 for v in self.distortion)

    def with_intrinsics(self, **changes) -> 'PinholeCamera':
        """A copy with some of fx, fy, cx, cy, distortion replaced (e.g. a miscalibrated belief)."""
        return replace(self, **changes)

    def normalized_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates (n, 2) to pixels (n, 2), without distortion."""
        return np.asarray(xy, dtype=float).reshape(-1, 2) * (self.fx, self.fy) + (self.cx, self.cy)

    def pixel_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted pixels (n, 2) to normalised coordinates (n, 2)."""
        return (np.asarray(uv, dtype=float).reshape(-1, 2) - (self.cx, self.cy)) / (self.fx, self.fy)

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply the distortion to normalised coordinates (n, 2)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        if self.distortion_model == 'equidistant':
            r = np.sqrt(r2)
            theta = np.arctan(r)
            t2 = theta * theta
            k1, k2, k3, k4 = self.distortion
            theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            scale = np.divide(theta_d, r, out=np.ones_like(r), where=r > 1e-12)
            return xy * scale[:, None]
        k1, k2, p1, p2, k3 = self.distortion[:5]
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.distortion_model == 'rational_polynomial':
            k4, k5, k6 = self.distortion[5:]
            radial = radial / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.column_stack((xd, yd))

    def project(self, points_camera: np.ndarray, distort: bool = True) -> np.ndarray:
        """Project 3-D points in the optical frame (n, 3) to pixels (n, 2); depth must be positive."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        xy = p[:, :2] / p[:, 2:3]
        if distort and self.has_distortion:
            xy = self.distort_normalized(xy)
        return self.normalized_to_pixel(xy)

    @classmethod
    def from_dict(cls, data: dict, where: str = 'camera') -> 'PinholeCamera':
        """Build from a scenario mapping {width, height, fx, fy, cx, cy[, distortion]}."""
        if not isinstance(data, dict):
            raise ConfigError(f'{where}: expected a mapping with width, height, fx, fy, cx, cy')
        values = {}
        for key in ('width', 'height', 'fx', 'fy', 'cx', 'cy'):
            if key not in data:
                raise ConfigError(f'{where}.{key}: missing')
            value = data[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f'{where}.{key}: expected a number, got {value!r}')
            values[key] = value
        values['width'], values['height'] = int(values['width']), int(values['height'])
        distortion = data.get('distortion', (0.0,) * 5)
        if not isinstance(distortion, (list, tuple)):
            raise ConfigError(f'{where}.distortion: expected a list of 5 numbers')
        values.update({k: float(values[k]) for k in ('fx', 'fy', 'cx', 'cy')})
        return cls(distortion=tuple(distortion), **values)


def check_image_bounds(bounds, width: int, height: int, where: str = 'image_bounds') -> None:
    """ConfigError unless [u_min, v_min, u_max, v_max] is an ordered box inside the width x height image."""
    u0, v0, u1, v1 = (float(b) for b in bounds)
    if not (0.0 <= u0 < u1 <= width and 0.0 <= v0 < v1 <= height):
        raise ConfigError(f'{where} [{u0:g}, {v0:g}, {u1:g}, {v1:g}] do not lie inside the {width}x{height} '
                          'image of camera_info')
