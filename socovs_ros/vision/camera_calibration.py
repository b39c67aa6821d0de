"""Camera intrinsics from images of a dot grid or a chessboard (cv2.calibrateCamera), as ROS's
camera_calibration computes them, written in its YAML format (vision.camera_info reads it back).

Models: plumb_bob with two radial coefficients (k3 = 0: camera_calibration's default), or all three
(`radial: 3`); rational_polynomial (cv2.CALIB_RATIONAL_MODEL); equidistant (cv2.fisheye.calibrate).
The grid: `circles` (symmetric dot grid, cv2.findCirclesGrid: dark dots on white, centre spacing) or
`chessboard` (inner corners, cv2.findChessboardCorners refined by cv2.cornerSubPix, square size).
"""
from dataclasses import dataclass
from typing import List, Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError

PATTERNS = ('circles', 'chessboard')
MODELS = ('plumb_bob', 'rational_polynomial', 'equidistant')
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
MIN_VIEWS = 5


@dataclass(frozen=True)
class Grid:
    """The calibration grid: `cols` x `rows` dots (circles) or inner corners (chessboard), `spacing` m."""

    pattern: str
    cols: int
    rows: int
    spacing: float

    def validate(self) -> 'Grid':
        if self.pattern not in PATTERNS:
            raise ConfigError(f'grid: pattern must be one of {", ".join(PATTERNS)}, got {self.pattern!r}')
        if not (self.cols >= 3 and self.rows >= 3 and self.spacing > 0):
            raise ConfigError(f'grid: needs cols, rows >= 3 and spacing > 0, got {self.cols}, {self.rows}, '
                              f'{self.spacing}')
        return self

    def points(self) -> np.ndarray:
        """(cols·rows, 3) grid points in the grid's plane, in OpenCV's detection order."""
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack((c.ravel(), r.ravel(), np.zeros(c.size))) * self.spacing


@dataclass
class Calibration:
    camera: PinholeCamera
    rms_px: float                    # overall RMS reprojection error
    per_view_px: List[float]         # RMS of each used view
    used: List[int]                  # indices of the images the grid was found in


def find_grid(gray: np.ndarray, grid: Grid) -> Optional[np.ndarray]:
    """(n, 2) image points of the grid, or None when it is not found whole."""
    size = (grid.cols, grid.rows)
    if grid.pattern == 'circles':
        found, centres = cv2.findCirclesGrid(gray, size, flags=cv2.CALIB_CB_SYMMETRIC_GRID)
        return centres.reshape(-1, 2) if found else None
    found, corners = cv2.findChessboardCorners(gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), _SUBPIX).reshape(-1, 2)


def _solve(model: str, radial: int, objects, images, size):
    """(rms, K, D, rvecs, tvecs) of OpenCV's calibration for the model."""
    if model == 'equidistant':
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
            [o.reshape(-1, 1, 3) for o in objects], [i.reshape(-1, 1, 2) for i in images], size, None, None,
            flags=flags, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-10))
        return rms, K, D.reshape(-1), rvecs, tvecs
    flags = cv2.CALIB_RATIONAL_MODEL if model == 'rational_polynomial' else \
        (cv2.CALIB_FIX_K3 if radial == 2 else 0)
    rms, K, D, rvecs, tvecs = cv2.calibrateCamera(objects, images, size, None, None, flags=flags)
    return rms, K, D.reshape(-1)[:8 if model == 'rational_polynomial' else 5], rvecs, tvecs


def _view_errors(camera: PinholeCamera, objects, images, rvecs, tvecs) -> List[float]:
    errors = []
    for obj, img, r, t in zip(objects, images, rvecs, tvecs):
        R = cv2.Rodrigues(np.asarray(r, dtype=float).reshape(3))[0]
        projected = camera.project(obj.reshape(-1, 3) @ R.T + np.asarray(t, dtype=float).reshape(3))
        errors.append(float(np.sqrt(np.mean(np.sum((projected - img.reshape(-1, 2)) ** 2, axis=1)))))
    return errors


def calibrate(images: List[np.ndarray], grid: Grid, model: str = 'plumb_bob', radial: int = 2) -> Calibration:
    """Intrinsics from grey images of the grid (all of one size); ConfigError when too few show it."""
    grid.validate()
    if model not in MODELS:
        raise ConfigError(f'camera model: expected one of {", ".join(MODELS)}, got {model!r}')
    if radial not in (2, 3):
        raise ConfigError(f'radial: 2 or 3 coefficients, got {radial}')
    sizes = {image.shape[:2] for image in images}
    if len(sizes) != 1:
        raise ConfigError(f'images: all must have one size, got {sorted(sizes)}')
    found = [(k, find_grid(image, grid)) for k, image in enumerate(images)]
    found = [(k, points) for k, points in found if points is not None]
    if len(found) < MIN_VIEWS:
        raise ConfigError(f'the {grid.cols}x{grid.rows} {grid.pattern} grid was found in {len(found)} of '
                          f'{len(images)} images, at least {MIN_VIEWS} needed')
    height, width = sizes.pop()
    objects = [grid.points().astype(np.float32) for _ in found]
    points = [p.astype(np.float32) for _, p in found]
    rms, K, D, rvecs, tvecs = _solve(model, radial, objects, points, (width, height))
    camera = PinholeCamera(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                           tuple(float(d) for d in D), model)
    return Calibration(camera, float(rms), _view_errors(camera, objects, points, rvecs, tvecs),
                       [k for k, _ in found])


def calibration_yaml(camera: PinholeCamera, name: str = 'camera') -> str:
    """The camera_calibration YAML of a camera (R = I, P = [K | 0]: monocular)."""
    def matrix(rows: int, cols: int, values) -> str:
        return f'  rows: {rows}\n  cols: {cols}\n  data: [{", ".join(repr(float(v)) for v in values)}]'
    K = camera.matrix
    return '\n'.join([f'image_width: {camera.width}', f'image_height: {camera.height}',
                      f'camera_name: {name}', 'camera_matrix:', matrix(3, 3, K.ravel()),
                      f'distortion_model: {camera.distortion_model}', 'distortion_coefficients:',
                      matrix(1, len(camera.distortion), camera.distortion), 'rectification_matrix:',
                      matrix(3, 3, np.eye(3).ravel()), 'projection_matrix:',
                      matrix(3, 4, np.hstack((K, np.zeros((3, 1)))).ravel()), ''])
