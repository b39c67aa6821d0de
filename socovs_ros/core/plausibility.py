"""Plausibility gates: nothing implausible reaches the controller.

Finite is not enough. A measurement (the features and the target pose of one image) is used only when
  - every feature lies inside the image, within `image_margin_px` of its border;
  - no two features are closer than `min_separation_px` (four identical points are one point);
  - the order agrees with the previous accepted measurement (each point is nearer its own previous
    position than any other's), when that one is recent;
  - every target point lies in front of the camera at a depth inside `working_range_m`;
  - the pose agrees with the features: the target seen at the pose reprojects within
    `max_reprojection_px` of the measured features;
  - its stamp is strictly newer than the last accepted one (the loop never steps back in time).
A goal is used only when its points lie in front of the camera inside the working range and its
features inside the image bounds (the visibility bounds of (3.22) when set, else the image).
Joint positions (`JointStateGate`, the same rules on the arm's side) are used only when
  - every position lies inside the model's range, widened by `joint_position_tolerance`;
  - they agree with the last accepted ones and the commanded motion:
    |Δq| <= (max |q̇_cmd| of the recent commands + `joint_rate_tolerance`) Δt, while the last is recent;
  - their stamp is strictly newer than the last accepted one;
  - they come from one source: one publisher on the topic, and its publication sequence increasing
    (a regression refuses them until SEQUENCE_SETTLE messages in a row have increased again).
Every check returns '' or a one-line reason naming the rule (and the parameter behind it).
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError


@dataclass(frozen=True)
class PlausibilityLimits:
    """The thresholds of the gates (node parameters of the same names)."""

    image_margin_px: float = 5.0
    min_separation_px: float = 2.0
    max_reprojection_px: float = 5.0
    working_range_m: Tuple[float, float] = (0.02, 3.0)

    def validate(self) -> 'PlausibilityLimits':
        for name in ('image_margin_px', 'min_separation_px', 'max_reprojection_px'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f'{name}: must be a finite number >= 0, got {value!r}')
        if self.max_reprojection_px <= 0.0:
            raise ConfigError(f'max_reprojection_px: must be > 0, got {self.max_reprojection_px!r}')
        near_far = tuple(self.working_range_m)
        if len(near_far) != 2 or not (0.0 < near_far[0] < near_far[1] < math.inf):
            raise ConfigError(f'working_range_m: expected [near, far] with 0 < near < far < inf (m), '
                              f'got {list(near_far)}')
        return self


def features_problem(uv: list, camera: PinholeCamera, limits: PlausibilityLimits) -> str:
    """Inside the image (image_margin_px) and distinct (min_separation_px); uv: [[u, v], ...] px."""
    m = limits.image_margin_px
    u_max, v_max = camera.width - 1 + m, camera.height - 1 + m
    for i, (u, v) in enumerate(uv):
        if not (-m <= u <= u_max and -m <= v <= v_max):
            return (f'feature {i + 1} at ({u:.6g}, {v:.6g}) px is outside the {camera.width}x{camera.height} '
                    f'image (image_margin_px {m:g})')
    closest, i, j = _closest_pair(uv)
    if closest < limits.min_separation_px:
        return (f'features {i + 1} and {j + 1} are {closest:.3g} px apart (min_separation_px '
                f'{limits.min_separation_px:g}): not distinct')
    return ''


def order_problem(uv: list, previous: list) -> str:
    """Each point nearer its own previous position than any other point's (no swap between images)."""
    for i, (u, v) in enumerate(uv):
        a, b = previous[i]
        own = (u - a) * (u - a) + (v - b) * (v - b)
        for j, (a, b) in enumerate(previous):
            if j != i and (u - a) * (u - a) + (v - b) * (v - b) < own:
                return f'feature order changed: point {i + 1} is nearest to the previous point {j + 1}'
    return ''


def pose_problem(T_camera_target: np.ndarray, target_points: list, uv: list, camera: PinholeCamera,
                 limits: PlausibilityLimits) -> str:
    """Target in front of the camera inside working_range_m, reprojecting onto the features uv.

    Points as lists: plain float arithmetic on the few points is the per-tick path (numpy's per-call
    overhead would cost more than the arithmetic; bench/bench_gates.py)."""
    (r00, r01, r02, t0), (r10, r11, r12, t1), (r20, r21, r22, t2) = T_camera_target[:3].tolist()
    near, far = limits.working_range_m
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    worst, worst_i = -1.0, 0
    for i, ((X, Y, Z), (u, v)) in enumerate(zip(target_points, uv)):
        z = r20 * X + r21 * Y + r22 * Z + t2
        if not near <= z <= far:
            return _depth_reason(z, i, limits, 'target point')
        du = fx * (r00 * X + r01 * Y + r02 * Z + t0) / z + cx - u
        dv = fy * (r10 * X + r11 * Y + r12 * Z + t1) / z + cy - v
        error = math.sqrt(du * du + dv * dv)
        if not error <= worst:
            worst, worst_i = error, i
    if not worst <= limits.max_reprojection_px:
        return (f'target_pose disagrees with the features: point {worst_i + 1} reprojects '
                f'{worst:.3g} px away (max_reprojection_px {limits.max_reprojection_px:g})')
    return ''


def goal_problem(features: np.ndarray, depths: np.ndarray, camera: PinholeCamera,
                 image_bounds: Optional[Sequence[float]], limits: PlausibilityLimits,
                 source: str) -> str:
    """The goal in front of the camera inside the working range, its features inside the bounds.

    `source` names where the goal came from (desired_pose, desired_features, capture_goal, scenario).
    """
    problem = _depth_problem(np.asarray(depths, dtype=float), limits, 'goal point')
    if problem:
        return f'{source}: {problem}'
    if image_bounds is None:
        image_bounds = (0.0, 0.0, camera.width - 1.0, camera.height - 1.0)
    u_min, v_min, u_max, v_max = image_bounds
    u, v = features[:, 0], features[:, 1]
    outside = ~((u >= u_min) & (u <= u_max) & (v >= v_min) & (v <= v_max))
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        return (f'{source}: goal feature {i + 1} at ({u[i]:.6g}, {v[i]:.6g}) px is outside the image bounds '
                f'[{u_min:g}, {v_min:g}, {u_max:g}, {v_max:g}]')
    closest, i, j = _closest_pair(features.tolist())
    if closest < limits.min_separation_px:
        return f'{source}: goal features {i + 1} and {j + 1} are {closest:.3g} px apart: not distinct'
    return ''


#: After a regression of the joint_states publication sequence (a second source, or a restart), this many
#: increasing messages in a row are needed before joint_states are used again.
SEQUENCE_SETTLE = 5


@dataclass(frozen=True)
class JointStateLimits:
    """The thresholds of the joint-state gate (node parameters of the same names)."""

    position_tolerance: float = 0.01          # rad (m): beyond the model's range
    rate_tolerance: float = 0.2               # rad/s (m/s): beyond the commanded speed
    max_joint_speed: Tuple[float, ...] = ()   # rad/s per joint: a model may not allow more; (): no bound

    def validate(self) -> 'JointStateLimits':
        for name in ('position_tolerance', 'rate_tolerance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f'joint_{name}: must be a finite number >= 0, got {value!r}')
        if not all(math.isfinite(v) and v > 0.0 for v in self.max_joint_speed):
            raise ConfigError(f'max_joint_speed: expected positive finite speeds (rad/s) or [], got '
                              f'{list(self.max_joint_speed)}')
        return self


class JointStateGate:
    """The gates of a stream of joint positions of one model (see the module docstring)."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, names: Sequence[str], limits: JointStateLimits):
        self.lower, self.upper, self.names = np.asarray(lower), np.asarray(upper), tuple(names)
        self.limits = limits.validate()
        self.reset()

    def reset(self) -> None:
        """Forget the last accepted positions (a clock jump, a new model)."""
        self.last_stamp, self.last_q, self.last_sequence, self.settling = -math.inf, None, None, 0

    def check(self, stamp: float, q: np.ndarray, max_speed: np.ndarray, publishers: int = 1,
              sequence: Optional[int] = None) -> str:
        """'' and the positions are remembered, or why they are implausible. `max_speed`: the largest
        |q̇| commanded over the time since the last accepted positions (inf: no rate rule)."""
        problem = self._source_problem(publishers, sequence)
        if problem:
            return problem
        if not stamp > self.last_stamp:
            return f'stamp {stamp:.9f} is not newer than the last used ({self.last_stamp:.9f}): out of order'
        tol = self.limits.position_tolerance
        outside = np.flatnonzero((q < self.lower - tol) | (q > self.upper + tol))
        if outside.size:
            j = int(outside[0])
            return (f'joint {self.names[j]} at {q[j]:.6g} is outside its range [{self.lower[j]:.6g}, '
                    f'{self.upper[j]:.6g}] (joint_position_tolerance {tol:g})')
        dt = stamp - self.last_stamp
        if self.last_q is not None:
            allowed = (np.abs(max_speed) + self.limits.rate_tolerance) * dt
            excess = np.abs(q - self.last_q) - allowed
            j = int(np.argmax(excess))
            if excess[j] > 0.0:
                return (f'joint {self.names[j]} moved {abs(q[j] - self.last_q[j]):.4g} in {dt:.4g} s, more '
                        f'than the commanded {abs(max_speed[j]):.4g}/s + joint_rate_tolerance '
                        f'{self.limits.rate_tolerance:g}/s allow: a jump, or a second source')
        self.last_stamp, self.last_q = stamp, q
        return ''

    def _source_problem(self, publishers: int, sequence: Optional[int]) -> str:
        """One publisher, its publication sequence increasing (see SEQUENCE_SETTLE)."""
        if publishers > 1:
            return f'{publishers} publishers on joint_states: one source only'
        if sequence is None:
            return ''
        last, self.last_sequence = self.last_sequence, sequence
        if last is not None and sequence <= last:
            self.settling = SEQUENCE_SETTLE
            return f'publication sequence {sequence} after {last}: a second source, or a restart'
        if self.settling:
            self.settling -= 1
            return f'publication sequence settling after a regression ({SEQUENCE_SETTLE} increasing needed)'
        return ''


class MeasurementGate:
    """The gates of a stream of measurements: remembers the last accepted one (stamp, points)."""

    def __init__(self, limits: PlausibilityLimits):
        self.limits = limits.validate()
        self.last_stamp = -math.inf
        self._previous: Optional[list] = None
        self._target_points = (None, None)         # (array, its list): converted once per target

    def reset(self) -> None:
        """Forget the previous measurement (a new goal, a restart of the tracker)."""
        self.last_stamp, self._previous = -math.inf, None

    def check(self, stamp: float, points: np.ndarray, T_camera_target: np.ndarray, target_points: np.ndarray,
              camera: PinholeCamera, order_window_s: float) -> str:
        """'' and the measurement is remembered, or why it is implausible (and nothing changes).

        The order is checked against the previous accepted measurement when it is at most
        order_window_s older (the feature timeout: after a longer gap the target may have moved)."""
        if not stamp > self.last_stamp:
            return (f'stamp {stamp:.9f} is not newer than the last used pair ({self.last_stamp:.9f}): '
                    'out of order')
        if self._target_points[0] is not target_points:
            self._target_points = (target_points, target_points.tolist())
        uv = points.tolist()
        problem = (features_problem(uv, camera, self.limits)
                   or pose_problem(T_camera_target, self._target_points[1], uv, camera, self.limits))
        if not problem and self._previous is not None and stamp - self.last_stamp <= order_window_s:
            problem = order_problem(uv, self._previous)
        if not problem:
            self.last_stamp, self._previous = stamp, uv
        return problem


def _depth_problem(depths: np.ndarray, limits: PlausibilityLimits, what: str) -> str:
    near, far = limits.working_range_m
    for i, z in enumerate(depths.tolist()):
        if not near <= z <= far:
            return _depth_reason(z, i, limits, what)
    return ''


def _depth_reason(z: float, i: int, limits: PlausibilityLimits, what: str) -> str:
    near, far = limits.working_range_m
    where = 'behind the camera' if not z > 0.0 else f'at depth {z:.6g} m'
    return f'{what} {i + 1} is {where}, outside working_range_m [{near:g}, {far:g}]'


def _closest_pair(uv: list):
    """(distance, i, j) of the two closest points of a list of (u, v) (inf, 0, 0 for one point)."""
    best, bi, bj = math.inf, 0, 0
    for i, (u, v) in enumerate(uv):
        for j in range(i + 1, len(uv)):
            du, dv = u - uv[j][0], v - uv[j][1]
            d2 = du * du + dv * dv
            if d2 < best:
                best, bi, bj = d2, i, j
    return math.sqrt(best), bi, bj
