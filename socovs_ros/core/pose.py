"""Pose algebra of the paper: P = [x, y, z, φ, θ, ψ], R (2.6), T (2.7), G_c (2.9), rigid motion.

φ is yaw about z, θ pitch about y, ψ roll about x: R = Rz(φ)·Ry(θ)·Rx(ψ). Transforms are 4x4
homogeneous matrices `T_a_b` mapping coordinates in frame b to frame a. Twists are [v, ω] in the
moving (camera) frame, m/s and rad/s.
"""
import math

import numpy as np

from socovs_ros.core.errors import SingularOrientationError

#: |cos θ| below this makes T (eq. 2.7) numerically singular.
MIN_ABS_COS_PITCH = 1e-3


def wrap_angle(angle):
    """Wrap angles (radians) to (-π, π]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def rotation_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_ypr(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(φ)·Ry(θ)·Rx(ψ) (eq. 2.6)."""
    return np.array(_rotation_rows(phi, theta, psi))


def _rotation_rows(phi: float, theta: float, psi: float) -> list:
    """The rows of R(φ, θ, ψ) (eq. 2.6) as lists of floats."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return [[cf * ct, cf * st * sp - sf * cp, cf * st * cp + sf * sp],
            [sf * ct, sf * st * sp + cf * cp, sf * st * cp - cf * sp],
            [-st, ct * sp, ct * cp]]


def ypr_from_rotation(R: np.ndarray) -> np.ndarray:
    """[φ, θ, ψ] with R = Rz(φ)·Ry(θ)·Rx(ψ); θ in [-π/2, π/2]."""
    return np.array(_ypr(np.asarray(R, dtype=float).tolist()))


def _ypr(r) -> tuple:
    """(φ, θ, ψ) of the rotation whose rows start the nested list r (R or T as lists)."""
    theta = math.asin(min(1.0, max(-1.0, -r[2][0])))
    if abs(math.cos(theta)) > 1e-9:
        phi = math.atan2(r[1][0], r[0][0])
        psi = math.atan2(r[2][1], r[2][2])
    else:  # gimbal lock: put all of the rotation about z into φ
        phi = math.atan2(-r[0][1], r[1][1])
        psi = 0.0
    return phi, theta, psi


def transform(R: np.ndarray, t) -> np.ndarray:
    """4x4 homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    R, t = T[:3, :3], T[:3, 3]
    return transform(R.T, -R.T @ t)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid transform to points (n, 3)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return points @ T[:3, :3].T + T[:3, 3]


def points_in_frame(T_parent_frame: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (n, 3) given in the parent frame, expressed in the frame at pose T_parent_frame.

    With T_target_camera: the target points in the camera frame (their z are the depths)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    R, t = T_parent_frame[:3, :3], T_parent_frame[:3, 3]
    return (points - t) @ R


def transform_from_xyz_rpy_deg(xyz, rpy_deg) -> np.ndarray:
    """Scenario-format pose: xyz metres, rpy_deg = [roll, pitch, yaw] with R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    roll, pitch, yaw = np.radians(np.asarray(rpy_deg, dtype=float).reshape(3))
    return transform(rotation_from_ypr(yaw, pitch, roll), xyz)


def xyz_rpy_deg_from_transform(T: np.ndarray):
    """Inverse of `transform_from_xyz_rpy_deg`: (xyz, [roll, pitch, yaw] in degrees)."""
    phi, theta, psi = ypr_from_rotation(T[:3, :3])
    return T[:3, 3].copy(), np.degrees([psi, theta, phi])


def pose_vector(T: np.ndarray) -> np.ndarray:
    """The paper's pose P = [x, y, z, φ, θ, ψ] of a transform T_world_camera."""
    r = np.asarray(T, dtype=float).tolist()
    return np.array([r[0][3], r[1][3], r[2][3], *_ypr(r)])


def transform_from_pose_vector(P) -> np.ndarray:
    """Inverse of `pose_vector`."""
    P = np.asarray(P, dtype=float).reshape(6)
    return transform(rotation_from_ypr(*P[3:]), P[:3])


def pose_error(P, P_desired) -> np.ndarray:
    """Camera error e_c = P - P* (eq. 2.4) with the angle differences wrapped to (-π, π]."""
    x, y, z, phi, theta, psi = (np.asarray(P, dtype=float) - np.asarray(P_desired, dtype=float)).tolist()
    return np.array([x, y, z, _wrap(phi), _wrap(theta), _wrap(psi)])


def _wrap(angle: float) -> float:
    """wrap_angle of one float (the same arithmetic, without the array round trip)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


def transition_matrix(phi: float, theta: float) -> np.ndarray:
    """T(φ, θ) (eq. 2.7): maps [φ̇, θ̇, ψ̇] to the angular velocity in the reference frame."""
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    return np.array([[0.0, -sf, cf * ct], [0.0, cf, sf * ct], [1.0, 0.0, -st]])


def inverse_transition_matrix(phi: float, theta: float) -> np.ndarray:
    """T⁻¹(φ, θ) in closed form: maps the reference-frame angular velocity to [φ̇, θ̇, ψ̇]."""
    sf, cf, ct = math.sin(phi), math.cos(phi), math.cos(theta)
    tt = math.sin(theta) / ct
    return np.array([[cf * tt, sf * tt, 1.0], [-sf, cf, 0.0], [cf / ct, sf / ct, 0.0]])


def pose_jacobian(P) -> np.ndarray:
    """G_c (eq. 2.9): Ṗ = G_c v_c for a twist v_c = [v, ω] in the camera frame.

    G_c = [R 0; 0 T⁻¹R], and T⁻¹(φ, θ)·R(φ, θ, ψ) depends on θ and ψ only (the Euler rates of the
    body angular velocity): [[0, sψ/cθ, cψ/cθ], [0, cψ, -sψ], [1, sψ·tθ, cψ·tθ]].
    """
    _, _, _, phi, theta, psi = np.asarray(P, dtype=float).reshape(6).tolist()
    ct = math.cos(theta)
    if abs(ct) < MIN_ABS_COS_PITCH:
        raise SingularOrientationError(
            f'pitch θ = {math.degrees(theta):.2f}° makes T (eq. 2.7) singular '
            f'(|cos θ| < {MIN_ABS_COS_PITCH}); express the poses in another reference frame '
            '(e.g. the desired camera frame)')
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rotation_rows(phi, theta, psi)
    cp, sp, tt = math.cos(psi), math.sin(psi), math.sin(theta) / ct
    return np.array([r00, r01, r02, 0.0, 0.0, 0.0,
                     r10, r11, r12, 0.0, 0.0, 0.0,
                     r20, r21, r22, 0.0, 0.0, 0.0,
                     0.0, 0.0, 0.0, 0.0, sp / ct, cp / ct,
                     0.0, 0.0, 0.0, 0.0, cp, -sp,
                     0.0, 0.0, 0.0, 1.0, sp * tt, cp * tt]).reshape(6, 6)


def skew(w) -> np.ndarray:
    """Skew-symmetric matrix [w]x."""
    x, y, z = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def se3_exp(xi) -> np.ndarray:
    """Exponential of a twist ξ = [v, ω] (times its duration): the exact rigid motion it produces."""
    xi = np.asarray(xi, dtype=float).reshape(6)
    v, w = xi[:3], xi[3:]
    angle = np.linalg.norm(w)
    W = skew(w)
    if angle < 1e-9:
        R = np.eye(3) + W
        V = np.eye(3) + 0.5 * W
    else:
        a, b = np.sin(angle) / angle, (1.0 - np.cos(angle)) / angle ** 2
        c = (1.0 - a) / angle ** 2
        R = np.eye(3) + a * W + b * (W @ W)
        V = np.eye(3) + b * W + c * (W @ W)
    return transform(R, V @ v)


def integrate_twist(T_world_camera: np.ndarray, twist, dt: float) -> np.ndarray:
    """Exact rigid-body integration of a constant camera-frame twist over dt."""
    return T_world_camera @ se3_exp(np.asarray(twist, dtype=float) * dt)


def twist_adjoint(T_a_b: np.ndarray) -> np.ndarray:
    """6x6 adjoint: a twist [v; ω] of a rigid body expressed in frame b, re-expressed in frame a."""
    R, t = T_a_b[:3, :3], T_a_b[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[:3, 3:] = skew(t) @ R
    Ad[3:, 3:] = R
    return Ad


def theta_u(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector θu of a rotation matrix, with θ in [0, π]."""
    R = np.asarray(R, dtype=float)
    cos_angle = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    if angle < 1e-9:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if np.pi - angle < 1e-6:  # near π: axis from the symmetric part
        B = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        k = int(np.argmax(axis))
        axis = B[:, k] / np.sqrt(B[k, k])
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * np.array(
        [R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
