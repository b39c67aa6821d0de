"""Interaction matrix of point features (eq. 2.1) in normalised and pixel form."""
from functools import lru_cache

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError

DEPTH_MODES = ('current', 'desired', 'mean')


def _l_of_products() -> np.ndarray:
    """C (12 x 12) with [L_u, L_v] of a point = [x, y, 1] ⊗ [x, y, 1, 1/Z] · C (eq. 2.1).

    L_u = [-1/Z, 0, x/Z, xy, -(1 + x²), y],  L_v = [0, -1/Z, y/Z, 1 + y², -xy, -x]; the product of
    the a-th factor of [x, y, 1] and the b-th of [x, y, 1, 1/Z] is entry 4a + b.
    """
    xx, xy, x1, xz, yx, yy, y1, yz, ox, oy, one, oz = range(12)
    C = np.zeros((12, 12))
    for row, col, value in ((oz, 0, -1.0), (xz, 2, 1.0), (xy, 3, 1.0), (one, 4, -1.0), (xx, 4, -1.0),
                            (y1, 5, 1.0),
                            (oz, 7, -1.0), (yz, 8, 1.0), (one, 9, 1.0), (yy, 9, 1.0), (yx, 10, -1.0),
                            (x1, 11, -1.0)):
        C[row, col] = value
    return C


_L_OF_PRODUCTS = _l_of_products()
_L_OF_PRODUCTS.flags.writeable = False


@lru_cache(maxsize=16)
def _pixel_l_of_products(fx: float, fy: float) -> np.ndarray:
    """C with the columns of L_u scaled by fx and those of L_v by fy (read-only, cached)."""
    C = _L_OF_PRODUCTS * np.repeat([fx, fy], 6)
    C.flags.writeable = False
    return C


def _interaction(xy: np.ndarray, depths, C: np.ndarray) -> np.ndarray:
    """(2n x 6) rows of [x, y, 1] ⊗ [x, y, 1, 1/Z] · C for points xy (n, 2) at depths Z (n,)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    Z = np.asarray(depths, dtype=float).reshape(-1)
    n = xy.shape[0]
    if Z.shape[0] != n:
        raise ValueError(f'interaction_matrix: {n} points but {Z.shape[0]} depths')
    a = np.ones((n, 3))
    a[:, :2] = xy
    b = np.empty((n, 4))
    b[:, :3] = a
    np.divide(1.0, Z, out=b[:, 3])
    return ((a[:, :, None] * b[:, None, :]).reshape(n, 12) @ C).reshape(2 * n, 6)


def interaction_matrix(xy: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """L (2n x 6) of normalised points xy (n, 2) at depths Z (n,): ṡ = L v_c (eq. 2.1)."""
    return _interaction(xy, depths, _L_OF_PRODUCTS)


def pixel_interaction_matrix(camera: PinholeCamera, uv: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """L in pixels per (m/s, rad/s): rows of the normalised L scaled by fx and fy."""
    return _interaction(camera.pixel_to_normalized(uv), depths, _pixel_l_of_products(camera.fx, camera.fy))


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
