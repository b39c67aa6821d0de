"""Visibility along the whole motion (issue #15, docs/visibility.md): the exact image motion of a command
over the time it acts, and the check that tightens (3.22) or scales the command until it stays inside.

(3.22) bounds the first-order prediction s + L d at the tick's end. A `Window` predicts the image points
of the believed model exactly instead: the points p_i = Z_i K⁻¹ [u_i, v_i, 1] of the measurement, moved by
the rigid motion the command causes (camera space: exp(ξ t) of the constant twist after the pending
commands; joint space: T(q)⁻¹ T(q + q̇ t) of the arm's kinematics), at SAMPLES times over the window the
command acts (Δt, plus the joint delay), and compares them with the bounds less a sag margin for the
motion between samples (SAG_SAFETY × h²/8 |ü|, |ü| h² from the samples' second differences) and, robust,
less the worst-case model error of (3.22) (noise_px + R |D + v t|). `overshoot` is how far each
coordinate passes its bound; `keep_inside` (the controllers' step) tightens (3.22) by it and re-solves
at most ROUNDS times, then scales the command down along its own direction to the largest κ whose motion
is inside: a constant twist or q̇ scaled by κ moves along the same path, only slower, so the motion
of κ·command over the window is the motion of the command over κ of it (`first_exit`), and κ = 0 (no
motion of this command) is inside by construction (a coordinate already past its bound has the bound
relaxed to where it starts). So the step always ends, after at most ROUNDS + 1 + SCALE_STEPS checks.
"""
from typing import Callable, Optional

import numpy as np

from socovs_ros.core.controllers import ControlFailure

#: exact samples of the motion over the window a command acts (the simulator measures with 10 per tick)
SAMPLES = 12
#: the margin for the motion between two samples: this times h²/8 max|ü| (the chord-to-arc distance)
SAG_SAFETY = 2.0
#: pixels inside its bound a tightened coordinate is asked to end (the re-solve's own slack)
SAFETY_PX = 0.01
#: tighten-and-re-solve rounds before the command is scaled down
ROUNDS = 3
#: scale-down steps before the command is dropped (κ = 0)
SCALE_STEPS = 6


def camera_points(camera, features: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """The believed 3-D points (n, 3) in the camera frame: Z K⁻¹ [u, v, 1]."""
    xy = camera.pixel_to_normalized(features)
    return np.column_stack((xy * depths[:, None], depths))


def twist_motions(twist, times: np.ndarray, start: Optional[np.ndarray] = None) -> np.ndarray:
    """(N, 4, 4): T_start_now = start · exp(ξ t) of a constant camera twist ξ at each time t (exact)."""
    xi = np.asarray(twist, dtype=float).reshape(6)
    t = np.asarray(times, dtype=float)
    w = xi[3:]
    angle = float(np.linalg.norm(w))
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    W2 = W @ W
    if angle < 1e-9:     # R = I + t W + t²/2 W², V = ∫R = t I + t²/2 W + t³/6 W²
        r1, r2, b, c = t, 0.5 * t * t, 0.5 * t * t, t ** 3 / 6.0
    else:
        th = angle * t
        sin, cos = np.sin(th), np.cos(th)
        r1, r2 = sin / angle, (1.0 - cos) / angle ** 2
        b, c = r2, (th - sin) / angle ** 3
    R = np.eye(3) + r1[:, None, None] * W + r2[:, None, None] * W2
    V = t[:, None, None] * np.eye(3) + b[:, None, None] * W + c[:, None, None] * W2
    out = np.zeros((len(t), 4, 4))
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = R, V @ xi[:3], 1.0
    return out if start is None else start @ out


def joint_motions(robot, q: np.ndarray, qdot: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(N, 4, 4): T(q)⁻¹ T(q + q̇ t), the camera's motion under a constant q̇ (forward kinematics)."""
    inverse = np.linalg.inv(robot.forward(q))
    return np.array([inverse @ robot.forward(q + qdot * t) for t in times])


def image_track(camera, points: np.ndarray, motions: np.ndarray) -> np.ndarray:
    """(N, 2n) pixels of the points seen from each pose T_start_now (inf where behind the camera)."""
    R, t = motions[:, :3, :3], motions[:, :3, 3]
    local = np.einsum('kji,knj->kni', R, points[None, :, :] - t[:, None, :])   # Rᵀ (p - t)
    z = local[:, :, 2]
    with np.errstate(divide='ignore', invalid='ignore'):
        uv = np.stack((camera.fx * local[:, :, 0] / z + camera.cx, camera.fy * local[:, :, 1] / z + camera.cy),
                      axis=2)
    uv[z <= 1e-9] = np.inf
    return uv.reshape(len(motions), -1)


class Window:
    """One tick's exact prediction: the believed points, the bounds (s_lo, s_hi) tiled (2n,), the window
    `horizon` (s) a command acts, `motions(command, times)` -> (N, 4, 4) the camera's motion from the
    start of the command, and robust `worst(command, times)` -> (N, 2n) the model error (3.22) covers."""

    def __init__(self, camera, points: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray, horizon: float,
                 motions: Callable, worst: Optional[Callable] = None, start: Optional[np.ndarray] = None):
        self.camera, self.points, self.horizon = camera, points, horizon
        self.motions, self.worst = motions, worst
        origin = image_track(camera, points, (np.eye(4) if start is None else start)[None])[0]
        self.lo, self.hi = np.minimum(s_lo, origin), np.maximum(s_hi, origin)   # relaxed where outside
        self.origin = origin

    def excess(self, command, fraction: float = 1.0) -> np.ndarray:
        """(N, 2n, 2): how far each coordinate of each sample passes its upper / lower bound (px, > 0
        outside), the sag margin and the robust model error included; `fraction` scales the command."""
        command = np.asarray(command, dtype=float) * fraction
        times = np.linspace(0.0, self.horizon, SAMPLES + 1)
        track = image_track(self.camera, self.points, self.motions(command, times))
        if not np.all(np.isfinite(track)):
            bad = np.zeros((SAMPLES, track.shape[1], 2))
            bad[~np.isfinite(track[1:])] = np.inf
            return bad
        sag = np.zeros(track.shape[1])
        if SAMPLES > 1:
            sag = SAG_SAFETY / 8.0 * np.abs(np.diff(track, 2, axis=0)).max(axis=0)
        worst = 0.0 if self.worst is None else self.worst(command, times[1:])
        out = np.empty((SAMPLES, track.shape[1], 2))
        out[:, :, 0] = track[1:] + sag + worst - self.hi
        out[:, :, 1] = self.lo - track[1:] + sag + worst
        return out

    def overshoot(self, command) -> np.ndarray:
        """(2n, 2): the largest excess of each coordinate over the window (upper, lower)."""
        return self.excess(command).max(axis=0)

    def first_exit(self, command, fraction: float) -> Optional[int]:
        """The first sample (1..SAMPLES) of fraction·command that passes a bound, None if none does."""
        outside = np.flatnonzero(self.excess(command, fraction).max(axis=(1, 2)) > 0.0)
        return int(outside[0]) + 1 if outside.size else None

    def scale(self, command) -> float:
        """The largest κ found in SCALE_STEPS steps with κ·command inside over the window (0 if none):
        sample k of κ·command is the motion of the command at κ k/SAMPLES of the window."""
        kappa = 1.0
        for _ in range(SCALE_STEPS):
            exit_sample = self.first_exit(command, kappa)
            if exit_sample is None:
                return kappa
            kappa *= (exit_sample - 1) / SAMPLES
            if kappa <= 0.0:
                return 0.0
        return kappa if self.first_exit(command, kappa) is None else 0.0


def keep_inside(window: Window, first, solve: Callable, set_tightening: Callable):
    """(command, iterations, κ) with the exact motion of command inside `window` (module docstring).

    first = (command, iterations) of the tick's program as solved; solve() -> (command, iterations)
    solves it again after set_tightening(hi, lo) (px arrays, or None) tightened its (3.22). κ < 1: the
    command was scaled down by κ."""
    command, iterations = np.asarray(first[0], dtype=float), first[1]
    tight = np.zeros((len(window.hi), 2))
    try:
        for _ in range(ROUNDS):
            over = window.overshoot(command)
            if over.max() <= 0.0:
                return command, iterations, 1.0
            if not np.all(np.isfinite(over)):
                break
            tight += np.where(over > 0.0, over + SAFETY_PX, 0.0)
            set_tightening(tight[:, 0], tight[:, 1])
            try:
                candidate, more = solve()
            except ControlFailure:
                break
            command, iterations = np.asarray(candidate, dtype=float), iterations + more
    finally:
        set_tightening(None, None)
    kappa = window.scale(command)
    return command * kappa, iterations, kappa


def scaled_rate(rate: float, kappa: float) -> float:
    """The decrease κ·command still guarantees: ‖E + κ J d‖ ≤ (1 - κ) σ + κ λ σ (convexity)."""
    return 1.0 - kappa * (1.0 - rate) if kappa < 1.0 else rate

