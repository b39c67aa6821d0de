"""Visibility along the whole motion (issue #15, docs/visibility.md): the exact image motion of a command
over the time it acts, and the check that tightens (3.22) or scales the command until it stays inside.

(3.22) bounds the first-order prediction s + L d at the tick's end. First a cheap gate (`twist_gate`)
tries to prove the motion inside: the linear prediction plus a rigorous second-order bound on its
remainder (`remainder_bound`; in joint space with the twist's change bounded by `twist_drift`). When it
cannot, a `Window` predicts the image points
of the believed model exactly instead: the points p_i = Z_i K⁻¹ [u_i, v_i, 1] of the measurement, moved by
the rigid motion the command causes (camera space: exp(ξ t) of the constant twist after the pending
commands; joint space: T(q)⁻¹ T(q + q̇ t) of the arm's kinematics), at SAMPLES times over the window the
command acts (Δt, plus the joint delay), and compares them with the bounds less a sag margin for the
motion between samples (SAG_SAFETY × h²/8 |ü|, |ü| h² from the samples' second differences) and, robust,
less the worst-case model error of (3.22) (noise_px + R |D + v t|). `overshoot` is how far each
coordinate passes its bound; `keep_inside` (the controllers' step) tightens (3.22) by it and re-solves
at most ROUNDS times, then moves the command towards the least motion the acceleration box allows (the
box's point nearest zero: what the drive does when asked to stop) to the largest κ whose motion is inside
(`Window.blend`, bisection) when that least motion is inside; otherwise (and without a floor) it scales
the command down along its own direction to the largest κ whose motion is inside: a constant twist or
q̇ scaled by κ moves along the same path, only slower, so the motion of κ·command over the window is the
motion of the command over κ of it (`first_exit`), and κ = 0 (no motion of this command) is inside by
construction (a coordinate already past its bound has the bound relaxed to where it starts). So the step
always ends, after at most ROUNDS + 3 SCALE_STEPS + 3 checks (two braking commands, then the scale-down).
"""
import functools
import math
from typing import Callable, Optional

import numpy as np

from socovs_ros.core.controllers import ControlFailure

#: exact samples of the motion over the window a command acts (the simulator measures with 10 per tick)
SAMPLES = 12
#: the first, coarse check's samples: a command it finds inside (sag margin of its own spacing) is not
#: sampled finely (most ticks: the check then costs a sixth)
COARSE_SAMPLES = 2
#: the margin for the motion between two samples: this times h²/8 max|ü| (the chord-to-arc distance)
SAG_SAFETY = 2.0
#: pixels inside its bound a tightened coordinate is asked to end (the re-solve's own slack)
SAFETY_PX = 0.01
#: the next tick's first solve is tightened by this times the remainder bound of the last accepted
#: command (nominal ticks), so that its solution usually passes the cheap gate at once
PRE_TIGHTENING = 1.25
#: the lagged path's first check (its velocity changes fastest at the start, where 2 samples' second
#: difference misses the sag: checked so, the demo's settings with bounds went 0.6 px past them)
LAG_SAMPLES = 6
#: tighten-and-re-solve rounds before the command is scaled down
ROUNDS = 3
#: scale-down steps before the command is dropped (κ = 0)
SCALE_STEPS = 6


def remainder_bound(camera, inverse_depths: list, region, twist, horizon: float,
                    drift=(0.0, 0.0)) -> Optional[list]:
    """[|u|, |v| per point] px with |s(t) - s - L ξ t| ≤ this · t²/H² for t ≤ H = horizon, the twist ξ(t)
    starting at `twist` and changing at most at drift = (‖v̇‖, ‖ω̇‖) (0: constant), or None when the
    bound's condition fails (docs/visibility.md: second order in ρ‖v‖ and ‖ω‖, valid while the points
    stay in `region` = (X, Y), |x| ≤ X, |y| ≤ Y, and within twice their inverse depth)."""
    X, Y = region
    r = math.hypot(X, Y)
    vx, vy, vz, wx, wy, wz = twist
    speed = math.sqrt(vx * vx + vy * vy + vz * vz) + drift[0] * horizon     # ‖v(t)‖, ‖ω(t)‖ on [0, H]
    b = math.sqrt(wx * wx + wy * wy + wz * wz) + drift[1] * horizon
    if (2.0 * max(inverse_depths) * speed + r * b) * horizon > math.log(2.0):
        return None
    sx, sy = math.sqrt(1.0 + X * X), math.sqrt(1.0 + Y * Y)
    ux = math.sqrt((X * Y) ** 2 + (1.0 + X * X) ** 2 + Y * Y)                # |L_x ω| ≤ ux ‖ω‖
    uy = math.sqrt((1.0 + Y * Y) ** 2 + (X * Y) ** 2 + X * X)
    cx, cy = math.sqrt(Y * Y + 4.0 * X * X) * b, math.sqrt(X * X + 4.0 * Y * Y) * b
    half = 0.5 * horizon * horizon
    out = []
    for rho in inverse_depths:
        a, a_dot = 2.0 * rho * speed, 2.0 * rho * drift[0]          # P ‖v‖, P ‖v̇‖ with P = 2ρ
        Ax, Ay = sx * a + ux * b, sy * a + uy * b                   # |ẋ| ≤ Ax, |ẏ| ≤ Ay
        # |ẍ| ≤ Qx (the points' motion) + |L_x ξ̇| (the twist's change)
        out.append(half * camera.fx * ((a + r * b) * sx * a + Ax * (a + cx) + Ay * sx * b
                                       + sx * a_dot + ux * drift[1]))
        out.append(half * camera.fy * ((a + r * b) * sy * a + Ay * (a + cy) + Ax * sy * b
                                       + sy * a_dot + uy * drift[1]))
    return out


@functools.lru_cache(maxsize=16)
def joint_reach(robot) -> Optional[tuple]:
    """D_i: a bound on the distance from joint i's axis to the tool (camera) origin over every q, the sum
    of the fixed translations after it; None for a chain with a prismatic joint (not bounded so)."""
    if any(joint.kind != 'revolute' for joint in robot.joints):
        return None
    lengths = [float(np.linalg.norm(T[:3, 3])) for T in robot.origins]
    return tuple(sum(lengths[i + 1:]) for i in range(robot.n))


def twist_drift(reach: tuple, qdot) -> tuple:
    """(‖v̇‖, ‖ω̇‖) bounds of the tool twist J(q) q̇ under a constant q̇ (revolute chain): ξ̇ is the sum
    over i < j of q̇_i q̇_j times a Lie bracket of the body-Jacobian columns J_j, J_i, whose ω parts are
    unit and v parts at most D_i, D_j long: ‖[J_j, J_i]‖ ≤ (D_i + D_j, 1)."""
    speeds = [abs(v) for v in qdot]
    linear = angular = 0.0
    for i, (si, di) in enumerate(zip(speeds, reach)):
        for sj, dj in zip(speeds[i + 1:], reach[i + 1:]):
            linear += si * sj * (di + dj)
            angular += si * sj
    return linear, angular


def lag_drift(reach: tuple, start, qdot, drive) -> tuple:
    """(‖v̇‖, ‖ω̇‖) bounds of the tool twist J(q(t)) q̇(t) on the path of a core.drive.Drive from q̇(0) = v₀
    = start towards the command q̇ (revolute chain; q̇ᵢ(t) stays between v₀ᵢ and q̇ᵢ): `twist_drift` at
    each joint's larger speed of the two, plus ‖J q̈‖ ≤ Σ |q̈ᵢ| (Dᵢ, 1), |q̈ᵢ| ≤ min(|v₀ᵢ - q̇ᵢ|/τ, a_max)."""
    start, qdot = np.asarray(start, dtype=float), np.asarray(qdot, dtype=float)
    linear, angular = twist_drift(reach, np.maximum(np.abs(start), np.abs(qdot)).tolist())
    tau = drive.time_constant_s
    rates = np.abs(start - qdot) / tau if tau > 0.0 else np.full(len(qdot), np.inf)
    if drive.acceleration:
        rates = np.minimum(rates, drive.acceleration)
    return linear + float(rates @ np.asarray(reach)), angular + float(rates.sum())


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


def joint_motions(robot, q: np.ndarray, offset: Optional[np.ndarray] = None, lag=None) -> Callable:
    """motions(q̇, times) -> (N, 4, 4): T(q)⁻¹ T(q + D + d(t)), the camera's motion under the command q̇
    from q moved by D = offset (the pending motion; None: 0): d(t) = q̇ t, or with lag = (v₀, drive) the
    displacement of a core.drive.Drive whose velocity v₀ now follows q̇ (D.1: the saturated ramp, then
    the exponential) (forward kinematics, T(q)⁻¹ computed once)."""
    inverse = []
    start = q if offset is None else q + offset

    def motions(qdot, times):
        if not inverse:
            T0 = robot.forward(q)
            inverse.append(np.eye(4))
            inverse[0][:3, :3] = T0[:3, :3].T
            inverse[0][:3, 3] = -T0[:3, :3].T @ T0[:3, 3]
        if lag is None:
            return inverse[0] @ np.array([robot.forward(start + qdot * t) for t in times.tolist()])
        moved = start + lag[1].displacements(lag[0], qdot, times)
        return inverse[0] @ np.array([robot.forward(position) for position in moved])
    return motions


def image_track(camera, points: np.ndarray, motions: np.ndarray) -> np.ndarray:
    """(N, 2n) pixels of the points seen from each pose T_start_now (inf where behind the camera)."""
    local = (points - motions[:, None, :3, 3]) @ motions[:, :3, :3]     # rows: Rᵀ (p - t)
    z = local[:, :, 2:]
    if z.min() <= 1e-9:
        return np.full((len(motions), 2 * points.shape[0]), np.inf)
    uv = local[:, :, :2] / z
    uv *= _focal(camera.fx, camera.fy)
    uv += _focal(camera.cx, camera.cy)
    return uv.reshape(len(motions), -1)


@functools.lru_cache(maxsize=16)
def _focal(a: float, b: float) -> np.ndarray:
    """[a, b] as a read-only array (cached: (fx, fy), (cx, cy) of the tick's camera)."""
    pair = np.array([a, b])
    pair.flags.writeable = False
    return pair


@functools.lru_cache(maxsize=32)
def sample_times(horizon: float, samples: int) -> np.ndarray:
    """0, H/N, ..., H (read-only, cached: the window is the same tick after tick)."""
    times = np.linspace(0.0, horizon, samples + 1)
    times.flags.writeable = False
    return times


class Window:
    """One tick's exact prediction: the believed points, the bounds (s_lo, s_hi) tiled (2n,), the window
    `horizon` (s) a command acts, `motions(command, times)` -> (N, 4, 4) the camera's motion from the
    start of the command, and robust `worst(command, times)` -> (N, 2n) the model error (3.22) covers
    (command None: no command, the error of the pending motion alone). `lagged`: a second motion of the
    same command (joint space: through the lagging drive), checked as well; the gate proves `motions`'s."""

    def __init__(self, camera, points: np.ndarray, s_lo: np.ndarray, s_hi: np.ndarray, horizon: float,
                 motions: Callable, worst: Optional[Callable] = None, start: Optional[np.ndarray] = None,
                 features: Optional[np.ndarray] = None, lagged: Optional[Callable] = None):
        self.camera, self.points, self.horizon = camera, points, horizon
        self.paths = (motions,) if lagged is None else (motions, lagged)
        self.worst, self.gate, self.lag_gate = worst, None, None     # the cheap checks of the two paths
        self.remainder = None        # the gate's largest remainder bound (px) of the last command it saw
        if start is None and features is not None:       # the believed points project to the features
            origin = np.asarray(features, dtype=float).reshape(-1)
        else:
            origin = image_track(camera, points, (np.eye(4) if start is None else start)[None])[0]
        self.lo, self.hi = np.minimum(s_lo, origin), np.maximum(s_hi, origin)   # relaxed where outside
        self.region = (self.lo.tolist(), self.hi.tolist())     # where the points stay (twist_gate)
        if worst is not None:   # robust (camera): outside in the worst case at t = 0, the program's
            reach = worst(None, np.zeros(1))[0]             # relaxed row governs alone (docs/visibility.md)
            self.lo[origin - reach < s_lo] = -np.inf
            self.hi[origin + reach > s_hi] = np.inf
        self.origin = origin

    def certainly_inside(self, command) -> bool:
        """The cheap checks first (`gate`, `lag_gate`, e.g. `twist_gate`): True when they prove every path
        inside."""
        return not self._unproven(command)

    def _unproven(self, command) -> tuple:
        """The paths whose cheap check does not prove them inside."""
        return tuple(path for path, gate in zip(self.paths, (self.gate, self.lag_gate))
                     if gate is None or not gate(command))

    def excess(self, command, fraction: float = 1.0, samples: int = SAMPLES, paths=None) -> np.ndarray:
        """(N, 2n, 2): how far each coordinate of each of N = `samples` samples passes its upper / lower
        bound (px, > 0 outside), the sag margin and the robust model error included, the worst of the
        `paths` (default all); `fraction` scales the command."""
        command = np.asarray(command, dtype=float) * fraction
        excesses = [self._path_excess(motions, command, samples) for motions in (paths or self.paths)]
        return excesses[0] if len(excesses) == 1 else np.maximum.reduce(excesses)

    def _path_excess(self, motions: Callable, command: np.ndarray, samples: int) -> np.ndarray:
        times = sample_times(self.horizon, samples)
        moved = image_track(self.camera, self.points, motions(command, times[1:]))
        if not np.isfinite(moved[0, 0]):
            return np.full((samples, moved.shape[1], 2), np.inf)
        track = np.concatenate((self.origin[None, :], moved))
        margin = np.abs(track[2:] - 2.0 * track[1:-1] + track[:-2]).max(axis=0)
        margin *= SAG_SAFETY / 8.0                          # the sag between samples
        if self.worst is not None:
            margin = margin + self.worst(command, times[1:])
        out = np.empty((samples, moved.shape[1], 2))
        np.add(moved, margin, out=out[:, :, 0])
        out[:, :, 0] -= self.hi
        np.subtract(margin, moved, out=out[:, :, 1])
        out[:, :, 1] += self.lo
        return out

    def overshoot(self, command) -> np.ndarray:
        """(2n, 2): the largest excess of each coordinate over the window (upper, lower); from the coarse
        samples when they find every coordinate inside (COARSE_SAMPLES, the lagged path LAG_SAMPLES)."""
        over = np.full((len(self.hi), 2), -1.0)
        for path in self._unproven(command):
            coarse = self.excess(command, samples=COARSE_SAMPLES if path is self.paths[0] else LAG_SAMPLES,
                                 paths=(path,)).max(axis=0)
            fine = coarse if coarse.max() <= 0.0 else self.excess(command, paths=(path,)).max(axis=0)
            over = np.maximum(over, fine)
        return over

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

    def blend(self, command, floor) -> Optional[float]:
        """The largest κ found by SCALE_STEPS bisections with floor + κ (command - floor) inside over the
        window, or None when the floor's own motion (κ = 0) is not inside."""
        command, floor = np.asarray(command, dtype=float), np.asarray(floor, dtype=float)
        if self.excess(floor).max() > 0.0:
            return None
        inside, outside = 0.0, 1.0
        for _ in range(SCALE_STEPS):
            kappa = 0.5 * (inside + outside)
            if self.excess(floor + kappa * (command - floor)).max() > 0.0:
                outside = kappa
            else:
                inside = kappa
        return inside


def twist_gate(window: Window, L: np.ndarray, depths: np.ndarray, twist_of=None, drift_of=None,
               records: bool = True) -> Callable:
    """gate(twist) -> bool for a constant twist from the measurement (no pending motion): the linear
    prediction L ξ t plus `remainder_bound` (plus the robust model error at t = 0 and t = H) is inside
    every relaxed bound at both ends of the window; each side is convex in t, so it is inside throughout,
    and by continuation the points never reach the bounds' region, where the remainder bound holds.
    twist_of(command), drift_of(command): the start twist and its drift bound (default: the command, 0);
    records: the remainder bound is kept as window.remainder (the next tick's pre-tightening)."""
    camera, H = window.camera, window.horizon
    lo, hi = window.region
    region = (max(camera.cx - min(lo[0::2]), max(hi[0::2]) - camera.cx) / camera.fx,
              max(camera.cy - min(lo[1::2]), max(hi[1::2]) - camera.cy) / camera.fy)
    room_hi, room_lo = (window.hi - window.origin).tolist(), (window.origin - window.lo).tolist()
    inverse_depths = (1.0 / np.asarray(depths, dtype=float)).tolist()
    LH = L * H

    def gate(command) -> bool:
        twist = np.asarray(command if twist_of is None else twist_of(command), dtype=float)
        drift = (0.0, 0.0) if drift_of is None else drift_of(command)
        remainder = remainder_bound(camera, inverse_depths, region, twist.tolist(), H, drift)
        if records:
            window.remainder = None if remainder is None else max(remainder)
        if remainder is None:
            return False
        hi, lo = room_hi, room_lo
        if window.worst is not None:   # robust: the model error at both ends (convex in t too)
            worst = np.broadcast_to(window.worst(command, np.array([0.0, H])), (2, len(hi)))
            if np.any(worst[0] > np.minimum(hi, lo)):
                return False
            hi, lo = (np.subtract(hi, worst[1])).tolist(), (np.subtract(lo, worst[1])).tolist()
        moved = (LH @ twist).tolist()
        return all(m + e < h and e - m < g for m, e, h, g in zip(moved, remainder, hi, lo))
    return gate


def keep_inside(window: Window, first, solve: Callable, set_tightening: Callable, tightened: float = 0.0,
                floors=()):
    """(command, iterations, κ, base) with the exact motion of command inside `window` (module docstring).

    first = (command, iterations) of the tick's program as solved (with (3.22) tightened by `tightened`
    px); solve() -> (command, iterations) solves it again after set_tightening(hi, lo) (px arrays, or
    None) tightened its (3.22). κ < 1: the command was moved to base + κ (command - base), base the first
    of `floors` (commands of the acceleration box: a box, convex, holds the blend) whose own motion is
    inside, else None: scaled along its direction towards zero (which may leave that box)."""
    command, iterations = np.asarray(first[0], dtype=float), first[1]
    if window.certainly_inside(command):
        return command, iterations, 1.0, None
    tight = np.full((len(window.hi), 2), float(tightened))
    try:
        for _ in range(ROUNDS):
            over = window.overshoot(command)
            if over.max() <= 0.0:
                return command, iterations, 1.0, None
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
    for base in floors:
        kappa = window.blend(command, base)
        if kappa is not None:
            return base + kappa * (command - base), iterations, kappa, base
    kappa = window.scale(command)
    return command * kappa, iterations, kappa, None


def scaled_rate(rate: float, kappa: float, base_rate: float = 1.0) -> float:
    """The decrease base + κ (command - base) still guarantees: ‖E + J (b + κ (d - b))‖ ≤ (1 - κ) ρ_b σ
    + κ λ σ (convexity; ρ_b = ‖E + J b‖ / σ, 1 for b = 0)."""
    return (1.0 - kappa) * base_rate + kappa * rate if kappa < 1.0 else rate
