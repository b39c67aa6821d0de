"""The checks of a controller's inputs (core.controllers): a measurement's or a goal's features, depths,
pose and joints, each one a BadInput with a one-line reason naming what is wrong."""
import math
from typing import Optional

import numpy as np

from socovs_ros.core.robot import RobotModel

#: A pose whose rotation block is further than this from orthonormal (max |RᵀR - I|) is rejected.
ROTATION_TOLERANCE = 1e-6


class BadInput(ValueError):
    """A measurement or goal the controller cannot use; the message is the one-line reason."""


def checked_features(value, n: Optional[int], name: str) -> np.ndarray:
    a = _float_array(value, name)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
        raise BadInput(f'{name}: expected shape (n, 2), got {a.shape}')
    if n is not None and a.shape[0] != n:
        raise BadInput(f'{name}: {a.shape[0]} points but the goal has {n}')
    if not all_finite(a):
        raise BadInput(f'{name}: contains NaN or inf')
    return a


def checked_depths(value, n: int, name: str) -> np.ndarray:
    a = _float_array(value, name)
    if a.shape != (n,):
        raise BadInput(f'{name}: expected shape ({n},), got {a.shape}')
    if not all(0.0 < z < math.inf for z in a.tolist()):
        raise BadInput(f'{name}: every depth must be finite and positive')
    return a


def checked_pose(value, name: str) -> np.ndarray:
    T = _float_array(value, name)
    if T.shape != (4, 4):
        raise BadInput(f'{name}: expected a 4x4 transform, got shape {T.shape}')
    flat = T.ravel().tolist()
    if not all(map(math.isfinite, flat)):
        raise BadInput(f'{name}: contains NaN or inf')
    a, b, c, _, d, e, f, _, g, h, i, _ = flat[:12]
    # columns orthonormal and det = +1: a proper rotation
    gram = (a * a + d * d + g * g - 1.0, b * b + e * e + h * h - 1.0, c * c + f * f + i * i - 1.0,
            a * b + d * e + g * h, a * c + d * f + g * i, b * c + e * f + h * i,
            a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1.0)
    if max(map(abs, gram)) > ROTATION_TOLERANCE:
        raise BadInput(f'{name}: the rotation block is not a rotation matrix')
    return T


def checked_joints(value, robot: RobotModel) -> np.ndarray:
    if value is None:
        raise BadInput('joint_positions: missing (joint space needs the joint positions)')
    q = _float_array(value, 'joint_positions')
    if q.shape != (robot.n,):
        raise BadInput(f'joint_positions: expected {robot.n} values ({", ".join(robot.joint_names)}), '
                       f'got shape {q.shape}')
    if not all_finite(q):
        raise BadInput('joint_positions: contains NaN or inf')
    return q


def all_finite(a: np.ndarray) -> bool:
    """No NaN or inf in a (plain floats: faster than np.isfinite on a few numbers)."""
    return all(map(math.isfinite, a.ravel().tolist()))


def _float_array(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise BadInput(f'{name}: not numeric') from None
