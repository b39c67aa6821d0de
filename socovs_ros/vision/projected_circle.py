"""Image of a circle under perspective: the conic (an ellipse), its centre and its area.

A circle of radius r, centre c and unit normal n (camera frame) is the image of the unit circle
diag(1, 1, -1) under the plane-to-image homography H = K [r e1, r e2, c], with (e1, e2) a basis of
its plane. Its image conic is C = H^-T diag(1, 1, -1) H^-1, negative inside the ellipse. The
ellipse's centre is not the projection of the circle's centre: that difference is the perspective
bias of a centroid measurement, which the tracker subtracts. The centre is the pole of the line at
infinity, C^-1 (0, 0, 1) = H diag(1, 1, -1) H^T (0, 0, 1) = -K (c_z c - r² (e_z - n_z n)): closed
form, `perspective_bias`.
"""
import numpy as np

from socovs_ros.core.pose import transform_points

_UNIT_CIRCLE = np.diag([1.0, 1.0, -1.0])


def plane_basis(normals: np.ndarray) -> tuple:
    """Two unit vectors (n, 3) each spanning, with the other, the plane orthogonal to each normal."""
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(normals, e1)


def circle_boundaries(T_camera_target: np.ndarray, centres, axes, radii, samples: int = 48) -> np.ndarray:
    """Points on each circle in the camera frame, shape (n, samples, 3); axes = plane_basis(normals)."""
    R = T_camera_target[:3, :3]
    e1, e2 = axes
    angles = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    ring = (np.cos(angles)[None, :, None] * (e1 @ R.T)[:, None, :]
            + np.sin(angles)[None, :, None] * (e2 @ R.T)[:, None, :])
    centres_camera = transform_points(T_camera_target, centres)
    return centres_camera[:, None, :] + np.asarray(radii, dtype=float)[:, None, None] * ring


def circle_conics(K: np.ndarray, T_camera_target: np.ndarray, centres, axes, radii) -> np.ndarray:
    """Image conics (n, 3, 3) in undistorted pixels of circles given in the target frame.

    axes = plane_basis(normals) of the circles. Negative inside the ellipse. NaN for a circle not
    entirely in front of the camera (its image is then not an ellipse).
    """
    R, t = T_camera_target[:3, :3], T_camera_target[:3, 3]
    radii = np.asarray(radii, dtype=float).reshape(-1, 1)
    E1, E2 = axes[0] @ R.T, axes[1] @ R.T
    C = centres @ R.T + t
    H = K @ np.stack((radii * E1, radii * E2, C), axis=2)   # (n, 3, 3), columns
    in_front = C[:, 2] - radii[:, 0] * np.hypot(E1[:, 2], E2[:, 2]) > 1e-9
    if in_front.all():
        H_inv = np.linalg.inv(H)
        return np.transpose(H_inv, (0, 2, 1)) @ _UNIT_CIRCLE @ H_inv
    conics = np.full(H.shape, np.nan)
    if in_front.any():
        H_inv = np.linalg.inv(H[in_front])
        conics[in_front] = np.transpose(H_inv, (0, 2, 1)) @ _UNIT_CIRCLE @ H_inv
    return conics


def perspective_bias(K: np.ndarray, T_camera_target: np.ndarray, centres, normals, radii) -> np.ndarray:
    """Centre of each circle's image ellipse minus the image of its centre (n, 2), undistorted pixels;
    circles given in the target frame by centres (n, 3), unit normals (n, 3) and radii (n,). NaN for
    a circle not entirely in front of the camera."""
    R = T_camera_target[:3, :3]
    r2 = np.square(np.asarray(radii, dtype=float)).reshape(-1, 1)
    c = centres @ R.T + T_camera_target[:3, 3]
    normal = normals @ R.T
    d = c[:, 2:] * c + (r2 * normal[:, 2:]) * normal       # the ellipse centre's ray ...
    d[:, 2] -= r2[:, 0]                                      # ... c_z c - r² (e_z - n_z n)
    bias = (d[:, :2] / d[:, 2:] - c[:, :2] / c[:, 2:]) @ K[:2, :2].T
    bias[(c[:, 2] <= 0) | (d[:, 2] <= 0)] = np.nan          # the circle crosses the plane z = 0
    return bias


def conic_centres(conics: np.ndarray) -> np.ndarray:
    """Centres (n, 2) of ellipse conics (n, 3, 3)."""
    M, b = conics[:, :2, :2], conics[:, :2, 2]
    return -np.linalg.solve(M, b[:, :, None])[:, :, 0]


def conic_areas(conics: np.ndarray) -> np.ndarray:
    """Areas (n,) of ellipse conics (n, 3, 3), in squared pixels."""
    M, b, c = conics[:, :2, :2], conics[:, :2, 2], conics[:, 2, 2]
    k = np.einsum('ni,ni->n', b, np.linalg.solve(M, b[:, :, None])[:, :, 0]) - c
    return np.pi * k / np.sqrt(np.linalg.det(M))
