"""The uncertainty model of robust SOCO: bounds on what the controller does not know exactly.

`Uncertainty` holds the bounds (docs/robustness.md); `interaction_bounds` is the interval hull of the
TRUE pixel interaction matrix over every admissible error; `twist_map_radius` and `jacobian_radius` bound
what the arm adds (a hand-eye error, an error of the measured joints) to the map from the command to the
true camera twist, and `command_radius` carries both into the map from the command to the pixels;
`delay_pieces` says which commands act when a command acts `latency_s` after the image it answers (the
same model for the controller's prediction and for the simulated plant), and `pending_range` what
every latency from 0 up to `latency_s` leaves pending.
"""
import math
from dataclasses import dataclass, fields
from typing import Iterator, Optional, Tuple

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError


@dataclass(frozen=True)
class Uncertainty:
    """Bounds of the errors robust SOCO holds its constraints for; all zero is nominal SOCO.

    focal_rel: |f - f_true| <= focal_rel * f_true for fx and fy (f: the believed focal length), i.e.
    f_true in [f/(1 + focal_rel), f/(1 - focal_rel)]; principal_px: |c - c_true| <= principal_px for cx
    and cy; depth_rel: Z_true in [Z(1 - depth_rel), Z(1 + depth_rel)] for every point (Z: the depth
    the controller is given); noise_px: every measured coordinate within ±noise_px of the true one;
    latency_s: a command starts to act at most this long after the image it answers was taken (anything
    from 0 up to it; it acts Δt); hand_eye_deg, hand_eye_m: the angle and the distance between the
    believed and the true camera frame on the arm (the hand-eye rotation and translation error);
    joint_rad: |q_measured - q_true| of every joint (joint space: the Jacobian's error).
    """

    focal_rel: float = 0.0
    principal_px: float = 0.0
    depth_rel: float = 0.0
    noise_px: float = 0.0
    latency_s: float = 0.0
    hand_eye_deg: float = 0.0
    hand_eye_m: float = 0.0
    joint_rad: float = 0.0

    def validate(self) -> 'Uncertainty':
        """Self, or ConfigError naming the field (e.g. 'uncertainty.focal_rel: ...')."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0.0:
                raise ConfigError(f'uncertainty.{f.name}: must be a finite number >= 0, got {value!r}')
        for name, top in (('focal_rel', 1.0), ('depth_rel', 1.0), ('hand_eye_deg', 180.0)):
            if getattr(self, name) >= top:
                raise ConfigError(f'uncertainty.{name}: must be below {top:g}, got {getattr(self, name)!r}')
        return self

    @property
    def is_nominal(self) -> bool:
        """All bounds zero: the program is nominal SOCO's."""
        return not any(getattr(self, f.name) for f in fields(self))

    @property
    def model_free(self) -> bool:
        """No model error (every bound but the latency zero): the pixel map of the command is exact."""
        return not (self.focal_rel or self.principal_px or self.depth_rel or self.noise_px
                    or self.hand_eye_deg or self.hand_eye_m or self.joint_rad)


UNCERTAINTY_KEYS = tuple(f.name for f in fields(Uncertainty))


def interaction_bounds(camera: PinholeCamera, uv: np.ndarray, depths: np.ndarray,
                       uncertainty: Uncertainty) -> Tuple[np.ndarray, np.ndarray]:
    """(centre, radius), each (2n x 6): every true pixel L (eq. 2.1) lies in centre ± radius.

    In pixels, with ū = u - c_x, v̄ = v - c_y at the TRUE point, principal point and focal lengths:
        u̇ = [-f_x/Z, 0, ū/Z, ū v̄/f_y, -(f_x + ū²/f_x), f_x v̄/f_y] v_c
        v̇ = [0, -f_y/Z, v̄/Z, f_y + v̄²/f_y, -ū v̄/f_x, -f_y ū/f_x] v_c
    evaluated in interval arithmetic over ū ∈ u_measured - c ± (principal_px + noise_px),
    f_true ∈ [f/(1 + focal_rel), f/(1 - focal_rel)], 1/Z_true ∈ [1/(Z(1 + depth_rel)), 1/(Z(1 - depth_rel))]
    (each factor's interval taken independently: a safe, slightly loose hull). Plain floats, the signs
    of f and Z known (positive): a few dozen operations per point, the tick's hot path.
    """
    rf, rc, rz = uncertainty.focal_rel, uncertainty.principal_px + uncertainty.noise_px, uncertainty.depth_rel
    fx0, fx1 = camera.fx / (1.0 + rf), camera.fx / (1.0 - rf)
    fy0, fy1 = camera.fy / (1.0 + rf), camera.fy / (1.0 - rf)
    ifx0, ifx1, ify0, ify1 = 1.0 / fx1, 1.0 / fx0, 1.0 / fy1, 1.0 / fy0
    fx_fy0, fx_fy1, fy_fx0, fy_fx1 = fx0 * ify0, fx1 * ify1, fy0 * ifx0, fy1 * ifx1   # f_x/f_y, f_y/f_x
    lo, hi = [], []
    for (u, v), z in zip(np.asarray(uv, dtype=float).reshape(-1, 2).tolist(),
                         np.asarray(depths, dtype=float).reshape(-1).tolist()):
        iz0, iz1 = 1.0 / (z * (1.0 + rz)), 1.0 / (z * (1.0 - rz))
        u0, u1 = u - camera.cx - rc, u - camera.cx + rc
        v0, v1 = v - camera.cy - rc, v - camera.cy + rc
        # [a] [p] for p > 0: a0 p0 or a0 p1 (a0 < 0), a1 p1 or a1 p0 (a1 < 0)
        uz0, uz1 = u0 * (iz0 if u0 >= 0.0 else iz1), u1 * (iz1 if u1 >= 0.0 else iz0)
        vz0, vz1 = v0 * (iz0 if v0 >= 0.0 else iz1), v1 * (iz1 if v1 >= 0.0 else iz0)
        p, q, r, t = u0 * v0, u0 * v1, u1 * v0, u1 * v1
        uv0, uv1 = min(p, q, r, t), max(p, q, r, t)
        uv_fy0, uv_fy1 = uv0 * (ify0 if uv0 >= 0.0 else ify1), uv1 * (ify1 if uv1 >= 0.0 else ify0)
        uv_fx0, uv_fx1 = uv0 * (ifx0 if uv0 >= 0.0 else ifx1), uv1 * (ifx1 if uv1 >= 0.0 else ifx0)
        p, q = u0 * u0, u1 * u1
        u2_fx0, u2_fx1 = (0.0 if u0 < 0.0 < u1 else min(p, q)) * ifx0, max(p, q) * ifx1
        p, q = v0 * v0, v1 * v1
        v2_fy0, v2_fy1 = (0.0 if v0 < 0.0 < v1 else min(p, q)) * ify0, max(p, q) * ify1
        fvf0, fvf1 = v0 * (fx_fy0 if v0 >= 0.0 else fx_fy1), v1 * (fx_fy1 if v1 >= 0.0 else fx_fy0)
        fuf0, fuf1 = u0 * (fy_fx0 if u0 >= 0.0 else fy_fx1), u1 * (fy_fx1 if u1 >= 0.0 else fy_fx0)
        #         -f_x/Z        0    ū/Z  ū v̄/f_y  -(f_x + ū²/f_x)   f_x v̄/f_y
        lo.append((-fx1 * iz1, 0.0, uz0, uv_fy0, -(fx1 + u2_fx1), fvf0))
        hi.append((-fx0 * iz0, 0.0, uz1, uv_fy1, -(fx0 + u2_fx0), fvf1))
        #         0    -f_y/Z      v̄/Z  f_y + v̄²/f_y    -ū v̄/f_x  -f_y ū/f_x
        lo.append((0.0, -fy1 * iz1, vz0, fy0 + v2_fy0, -uv_fx1, -fuf1))
        hi.append((0.0, -fy0 * iz0, vz1, fy1 + v2_fy1, -uv_fx0, -fuf0))
    lo, hi = np.array(lo), np.array(hi)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def twist_map_radius(T: np.ndarray, B: Optional[np.ndarray], uncertainty: Uncertainty) -> np.ndarray:
    """K (2 x m): ‖(K_true - T)_v,j‖ ≤ K[0, j] and ‖(K_true - T)_ω,j‖ ≤ K[1, j] for every column j of the map
    K_true = Ad(E⁻¹)(T + ΔT) from the command x to the TRUE camera twist [v; ω], with B (2 x m, None: 0)
    the same norms of ΔT and E the hand-eye error (angle θ, distance ρ).

    Ad(E⁻¹) - I = [[Rᵀ - I, -Rᵀ[p]×], [0, Rᵀ - I]] with ‖Rᵀ - I‖ = 2 sin(θ/2) = c and ‖Rᵀ[p]×‖ = ‖p‖ ≤ ρ, and
    K_true - T = (Ad - I)(T + ΔT) + ΔT: K[0] = c (t_v + b_v) + ρ (t_ω + b_ω) + b_v and
    K[1] = c (t_ω + b_ω) + b_ω, t the norms of T's column parts."""
    c, rho = 2.0 * math.sin(0.5 * math.radians(uncertainty.hand_eye_deg)), uncertainty.hand_eye_m
    t = np.vstack((np.linalg.norm(T[:3], axis=0), np.linalg.norm(T[3:], axis=0)))
    b = np.zeros(t.shape) if B is None else B
    tb = t + b
    return np.vstack((c * tb[0] + rho * tb[1] + b[0], c * tb[1] + b[1]))


def jacobian_radius(reach: tuple, uncertainty: Uncertainty) -> np.ndarray:
    """B (2 x n): ‖ΔJ_v,j‖ ≤ B[0, j], ‖ΔJ_ω,j‖ ≤ B[1, j] for ΔJ = J(q_true) - J(q) when |q_true - q| ≤
    joint_rad per joint (revolute chain, tool-frame Jacobian). Column j depends on the joints k > j only, with
    ‖∂J_j/∂q_k‖ the Lie bracket of two unit-axis twists: (‖v‖, ‖ω‖) ≤ (D_j + D_k, 1) (D:
    core.visibility.joint_reach, plus hand_eye_m for the true camera's origin)."""
    eps, D = uncertainty.joint_rad, [d + uncertainty.hand_eye_m for d in reach]
    B = np.zeros((2, len(D)))
    for j in range(len(D)):
        after = D[j + 1:]
        B[0, j], B[1, j] = eps * sum(D[j] + d for d in after), eps * len(after)
    return B


def command_radius(L: np.ndarray, R: np.ndarray, T: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The pixel radius (2n x m) of the map from the command x to the true pixel motion L_true K_true,
    with L_true ∈ L ± R (`interaction_bounds`) and K the column norms of K_true - T (`twist_map_radius`):
    |L_true K_true - L T| ≤ R |T| + |L_true (K_true - T)|, the last row by row at most
    ‖(|L| + R)_i,v‖ K[0] + ‖(|L| + R)_i,ω‖ K[1] (Cauchy-Schwarz per part)."""
    return R @ np.abs(T) + part_radius(np.abs(L) + R, K)


def part_radius(M: np.ndarray, K: np.ndarray) -> np.ndarray:
    """|M δ| bound per row and column of δ (k x m), for a twist change δ whose columns have part norms
    K (2 x m): ‖M_i,v‖ K[0] + ‖M_i,ω‖ K[1] (the pixel rows of `command_radius`, the pose rows G_c)."""
    return np.outer(np.linalg.norm(M[:, :3], axis=1), K[0]) + np.outer(np.linalg.norm(M[:, 3:], axis=1), K[1])


def pending_range(history: list, latency_s: float, dt: float, width: int) -> Tuple[np.ndarray, np.ndarray]:
    """(D, Δ): D the displacement pending at latency_s (the commands already issued that act in the next
    latency_s, as `delay_pieces`), and Δ (k x width) the rows D(ℓ) - D at the latencies ℓ = 0, Δt, 2Δt, ...
    below latency_s: with latency ℓ the pending displacement is D(ℓ) = Σ_j h_j clip(ℓ - j Δt, 0, Δt) (h_0
    the last command, zero before the history), piecewise linear in ℓ, so any linear function of
    D(ℓ) - D over ℓ in [0, latency_s] has its extremes among these rows (or 0, at ℓ = latency_s)."""
    total, D_at = np.zeros(width), []
    whole = int(math.floor(latency_s / dt + 1e-12))
    for j in range(whole + 1):
        D_at.append(total.copy())
        h = history[-1 - j] if j < len(history) else np.zeros(width)
        total = total + (dt if j < whole else latency_s - whole * dt) * h
    return total, np.array(D_at) - total


def delay_pieces(k: int, latency_s: float, dt: float, start: float,
                 stop: float) -> Iterator[Tuple[int, float]]:
    """(j, seconds) for each command j <= k acting in [t_k + start, t_k + stop), in order of j.

    Command j is issued at t_j = j Δt and acts on [t_j + latency, t_{j+1} + latency): the latency
    model of docs/robustness.md. Commands j < 0 are the robot at rest before the run.
    """
    first = k + math.floor((start - latency_s) / dt)
    for j in range(first, k + 1):
        begin = (j - k) * dt + latency_s
        overlap = min(begin + dt, stop) - max(begin, start)
        if overlap > 1e-12 * dt:
            yield j, overlap
