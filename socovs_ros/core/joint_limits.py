"""The joint limits of a tick: acceleration limits read in ros2_control's joint_limits YAML convention
(joint_limits_interface), and the joint-velocity box they and the URDF's limits give (`joint_box`).

A file holds `joint_limits: {<joint>: {has_acceleration_limits: bool, max_acceleration: a, ...}}`, the
same keys MoveIt reads under robot_description_planning; the top-level mapping may also be a node's
parameters (`<node>: {ros__parameters: {joint_limits: ...}}`), as ros2_control loads it. Only the
acceleration keys are read here: positions and speeds come from the URDF (core.robot). A joint whose
`has_acceleration_limits` is false or absent has no acceleration limit, as in ros2_control.

The box (core.controllers): |q̇ₖ - q̇ₖ₋₁| ≤ a_max Δt (J.2), q̇ₖ₋₁ the command the arm was sent last tick
(the session's), intersected with the speed and position box, where each joint must be able to brake at
a_max before its range less the margin (J.1). A drive that lags its command (ControllerConfig.drive_lag_s
= δ) still travels δ·v once the commands stop, v its executed velocity (core.drive: δ = τ for a first-order
loop, + Δt/2 when it saturates at a_max: the staircase of braking commands against its ramp); v lies
between the commands of the last LAG_TICKS ticks, so the controller counts δ times the largest of them
towards each limit as motion already committed. Where (J.2) and the position box are disjoint the
position-safe bound is kept (`merge_change`): the command then brakes harder than a_max, the drive
saturates at a_max. Camera space takes the same rule per twist axis (ControllerConfig.acceleration_step).
A supervisor stop (zero command), a failed tick and SOCO's visibility scale-down (core.visibility's last
resort) are not acceleration-limited either: they are the safe side, the drive saturates and brakes.
"""
import math
from typing import Tuple

import numpy as np

from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.robot import RobotModel, joint_vector

#: (joint name, max_acceleration rad/s² or m/s²) of every joint with has_acceleration_limits: true
Accelerations = Tuple[Tuple[str, float], ...]


def load_joint_accelerations(path) -> Accelerations:
    """The acceleration limits of a ros2_control joint_limits YAML file; a one-line ConfigError if not."""
    data = read_yaml_mapping(path, 'joint limits file (joint_limits: {<joint>: {max_acceleration: ...}})')
    return joint_accelerations(data, str(path))


def joint_accelerations(data: dict, where: str = 'joint limits') -> Accelerations:
    """The acceleration limits of a parsed joint_limits mapping (see the module docstring)."""
    if 'joint_limits' not in data and len(data) == 1:
        node = next(iter(data.values()))
        if isinstance(node, dict) and isinstance(node.get('ros__parameters'), dict):
            data = node['ros__parameters']
    joints = data.get('joint_limits')
    if not isinstance(joints, dict) or not joints:
        raise ConfigError(f'{where}: expected a mapping joint_limits: {{<joint>: {{...}}}}')
    limits = []
    for name, entry in joints.items():
        if not isinstance(entry, dict):
            raise ConfigError(f'{where}: joint_limits.{name}: expected a mapping, got {entry!r}')
        flag = entry.get('has_acceleration_limits', False)
        if not isinstance(flag, bool):
            raise ConfigError(f'{where}: joint_limits.{name}.has_acceleration_limits: expected true or '
                              f'false, got {flag!r}')
        if not flag:
            continue
        value = entry.get('max_acceleration')
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not 0.0 < value < math.inf:
            raise ConfigError(f'{where}: joint_limits.{name}.max_acceleration: expected a finite number > 0 '
                              f'(has_acceleration_limits is true), got {value!r}')
        limits.append((str(name), float(value)))
    return tuple(limits)


def acceleration_vector(limits: Accelerations, joint_names) -> list:
    """a_max per joint in the model's order (inf for a joint without a limit)."""
    by_name = dict(limits or ())
    return [by_name.get(name, math.inf) for name in joint_names]


def joint_box(robot: RobotModel, q, dt: float, margin: float, drift=None, acceleration=None, change=None):
    """(lower, upper) of q̇ this tick as float lists: the speed box merged with q_lo + margin ≤ q + d + q̇Δt
    ≤ q_hi - margin (Δt: how long the command acts: the tick, plus a delay when it is held longer; d:
    the motion already committed since q was measured, anywhere in drift = (low, high) per joint, 0 when
    None). A joint already beyond a margin may not move further out (that bound becomes 0) and may
    move in.

    With acceleration limits a_max per joint (`acceleration`, inf: none) the joint must also be able to
    brake from q̇ at a_max within the distance D left after this command: q̇Δt + q̇²/(2 a_max) ≤ D, i.e.
    q̇ ≤ 2D / (Δt + √(Δt² + 2D/a_max)) (J.1; D/Δt without a limit); the ticks after it braking by a_max Δt
    each stop within q̇²/(2 a_max). `change` = acceleration_box(...) is then intersected in (J.2); where it
    is disjoint from the position and speed box the position-safe bound is kept (see merge_change)."""
    low, high = (np.zeros(robot.n), np.zeros(robot.n)) if drift is None else drift
    accel = [math.inf] * robot.n if acceleration is None else acceleration
    lower, upper = [], []
    for qi, lo, hi, speed, d_lo, d_hi, a in zip(joint_vector(q, robot.n), *robot.limits, low, high, accel):
        upper.append(min(speed, _braking_speed(hi - margin - qi - d_hi, dt, a)))
        lower.append(max(-speed, -_braking_speed(qi + d_lo - lo - margin, dt, a)))
    return (lower, upper) if change is None else merge_change(lower, upper, *change)


def _braking_speed(distance: float, dt: float, a_max: float) -> float:
    """The largest q̇ ≥ 0 of (J.1) towards a limit `distance` away (0 when already at or past it)."""
    if distance <= 0.0:
        return 0.0
    if not math.isfinite(a_max):
        return distance / dt
    return 2.0 * distance / (dt + math.sqrt(dt * dt + 2.0 * distance / a_max))


def acceleration_box(previous, acceleration, tick: float):
    """(lower, upper) of q̇ₖ with |q̇ₖ - q̇ₖ₋₁| ≤ a_max Δt (J.2): previous the command sent last tick,
    tick Δt the time between commands (inf bounds for a joint without a limit)."""
    lower, upper = [], []
    for p, a in zip(np.asarray(previous, dtype=float).tolist(), acceleration):
        step = a * tick
        lower.append(p - step)
        upper.append(p + step)
    return lower, upper


def merge_change(lower, upper, change_lower, change_upper):
    """The position and speed box ∩ the acceleration box (J.2); a joint where they are disjoint gets the
    position-safe bound nearest to the acceleration box (the command brakes harder than a_max there: the
    drive saturates and brakes at a_max, the position box keeps the margin it planned)."""
    merged_lower, merged_upper = [], []
    for lo, hi, c_lo, c_hi in zip(lower, upper, change_lower, change_upper):
        if c_lo > hi:
            lo = hi
        elif c_hi < lo:
            hi = lo
        else:
            lo, hi = max(lo, c_lo), min(hi, c_hi)
        merged_lower.append(lo)
        merged_upper.append(hi)
    return merged_lower, merged_upper


def scale_change(previous, desired, lower, upper) -> np.ndarray:
    """previous + s (desired - previous) with the largest s in [0, 1] inside [lower, upper] (previous
    inside it): a driver's acceleration limit, the direction of the change kept."""
    previous, desired = np.asarray(previous, dtype=float), np.asarray(desired, dtype=float)
    change, scale = desired - previous, 1.0
    for p, c, lo, hi in zip(previous.tolist(), change.tolist(), lower, upper):
        if p + c > hi and c > 0.0:
            scale = min(scale, max(0.0, (hi - p) / c))
        elif p + c < lo and c < 0.0:
            scale = min(scale, max(0.0, (lo - p) / c))
    return previous + scale * change


def braking_commands(previous, step, lower, upper) -> list:
    """The braking commands of a box [lower, upper] that excludes zero (none when it holds zero or step,
    the acceleration box's half-width, is None): the box's point nearest zero (the hardest braking), then
    the previous command slowed along its own path (the path it was kept visible on) as far as the box
    allows."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    nearest = np.clip(0.0, lower, upper)
    if step is None or not nearest.any():
        return []
    previous = np.asarray(previous, dtype=float)
    moving = np.abs(previous) > 0.0
    slowed = max(0.0, 1.0 - float(np.min(np.asarray(step)[moving] / np.abs(previous[moving]))))
    return [nearest, np.clip(slowed * previous, lower, upper)]
