"""The classical baselines of the paper: IBVS (section 2.1) and PBVS (section 2.2).

`config.gain` is a per-tick gain, as in the visual-servoing toolbox the paper used: in the linear
model each tick removes the fraction `gain` of the error, e_{k+1} = (1 - gain)·e_k, so the twist is
v = -(gain/Δt)·L⁺e (continuous rate gain/Δt in 1/s). The paper's simulations use gain 0.125 and
Δt = 0.1 s. Masked axes are left out of the least-squares inverse (the columns of the unmasked axes
only), and the twist is brought into the velocity box by the shared `limit_twist` of controllers.py.
"""
import numpy as np

from socovs_ros.core.controllers import VisualServoController
from socovs_ros.core.interaction import servo_interaction_matrix
from socovs_ros.core.pose import pose_error, pose_jacobian, pose_vector, skew, theta_u


class IbvsController(VisualServoController):
    """v = -(gain/Δt)·L⁺(s - s*), L from `servo_interaction_matrix` with config.depth_mode."""

    uses_pose = False

    def _twist(self, features, depths, pose):
        L = servo_interaction_matrix(self.camera, features, depths, self._goal_features,
                                     self._goal_depths, self.config.depth_mode)
        e = (features - self._goal_features).reshape(-1)
        return _least_squares_twist(L, e, self._free, self.config.gain / self.config.dt), 0


class PbvsController(VisualServoController):
    """Pose-based servo on the measured (estimated) camera pose.

    'rpy' (the paper, eq. 2.4): e_c = P - P* with roll-pitch-yaw angles and v = -(gain/Δt)·G_c⁻¹e_c,
    so that Ṗ = G_c v (eq. 2.8) makes every component of e_c decay at the same rate.

    'theta_u' (the classic law, Chaumette & Hutchinson 2006): with the current camera seen from the
    desired one, R = R*ᵀR and t = R*ᵀ(t - t*), the error is e = [t; θu(R)]. Its rate is
    ė = [R v; L_ω ω] (L_ω below), and L_ω θu = θu, so the law v = -(gain/Δt)·Rᵀ t = -(gain/Δt)·R_cᵀ(t_c - t*)
    and ω = -(gain/Δt)·θu moves the camera centre on the straight line to the goal and rotates it about
    the fixed axis u. With masked axes the free columns of [R 0; 0 L_ω] are inverted instead.
    """

    uses_features = False

    def _twist(self, features, depths, pose):
        goal = self._goal_pose
        gain = self.config.gain / self.config.dt
        if self.config.pbvs_rotation == 'rpy':
            P = pose_vector(pose)
            e = pose_error(P, pose_vector(goal))
            return _least_squares_twist(pose_jacobian(P), e, self._free, gain), 0
        R = goal[:3, :3].T @ pose[:3, :3]
        t = goal[:3, :3].T @ (pose[:3, 3] - goal[:3, 3])
        tu = theta_u(R)
        if len(self._free) == 6:
            return -gain * np.concatenate((R.T @ t, tu)), 0
        J = np.zeros((6, 6))
        J[:3, :3] = R
        J[3:, 3:] = theta_u_jacobian(tu)
        return _least_squares_twist(J, np.concatenate((t, tu)), self._free, gain), 0


def theta_u_jacobian(tu: np.ndarray) -> np.ndarray:
    """L_ω with d(θu)/dt = L_ω ω for θu of R*ᵀR and ω the camera-frame angular velocity.

    L_ω = I + (θ/2)[u]x + (1 - sinc θ / sinc²(θ/2))[u]x²; it satisfies L_ω θu = θu.
    """
    angle = float(np.linalg.norm(tu))
    if angle < 1e-12:
        return np.eye(3)
    S = skew(tu / angle)
    coefficient = 1.0 - np.sinc(angle / np.pi) / np.sinc(angle / (2.0 * np.pi)) ** 2
    return np.eye(3) + 0.5 * angle * S + coefficient * (S @ S)


def _least_squares_twist(J: np.ndarray, e: np.ndarray, free: np.ndarray, gain: float) -> np.ndarray:
    """-gain·J⁺e on the free axes (numpy pinv), zeros on the masked ones."""
    twist = np.zeros(6)
    if len(free) == 6:
        twist[:] = -gain * (np.linalg.pinv(J) @ e)
    else:
        twist[free] = -gain * (np.linalg.pinv(J[:, free]) @ e)
    return twist
