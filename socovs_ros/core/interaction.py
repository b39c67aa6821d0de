"""Interaction matrix of point features (eq. 2.1) in normalised and pixel form."""
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError

DEPTH_MODES = ('current', 'desired', 'mean')


def interaction_matrix(xy: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """L (2n x 6) of normalised points xy (n, 2) at depths Z (n,): ṡ = L v_c (eq. 2.1)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    Z = np.asarray(depths, dtype=float).reshape(-1)
    if Z.shape[0] != xy.shape[0]:
        raise ValueError(f'interaction_matrix: {xy.shape[0]} points but {Z.shape[0]} depths')
    x, y = xy[:, 0], xy[:, 1]
    inv_z = 1.0 / Z
    L = np.empty((2 * xy.shape[0], 6))
    L[0::2] = np.column_stack((-inv_z, np.zeros_like(x), x * inv_z, x * y, -(1.0 + x * x), y))
    L[1::2] = np.column_stack((np.zeros_like(x), -inv_z, y * inv_z, 1.0 + y * y, -x * y, -x))
    return L


def pixel_interaction_matrix(camera: PinholeCamera, uv: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """L in pixels per (m/s, rad/s): rows of the normalised L scaled by fx and fy."""
    L = interaction_matrix(camera.pixel_to_normalized(uv), depths)
    L[0::2] *= camera.fx
    L[1::2] *= camera.fy
    return L


def servo_interaction_matrix(camera: PinholeCamera, uv, depths, uv_desired, depths_desired,
                             depth_mode: str = 'current') -> np.ndarray:
    """Pixel L built at the current features, the desired ones, or the mean of the two."""
    if depth_mode == 'current':
        return pixel_interaction_matrix(camera, uv, depths)
    if depth_mode == 'desired':
        return pixel_interaction_matrix(camera, uv_desired, depths_desired)
    if depth_mode == 'mean':
        return 0.5 * (pixel_interaction_matrix(camera, uv, depths)
                      + pixel_interaction_matrix(camera, uv_desired, depths_desired))
    raise ConfigError(f'depth_mode: expected one of {", ".join(DEPTH_MODES)}, got {depth_mode!r}')
