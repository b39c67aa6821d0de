"""The visual-servo controller interface and its shared checks (the factory is core.methods).

Every controller turns one `ServoMeasurement` into one `ControlOutput`: a twist [v, ω] in the camera
optical frame (m/s, rad/s) that respects the configured velocity box and axis mask exactly, or a zero
twist with a status from `servo.CONTROL_STATUSES` and a one-line reason. `compute()` never raises for
bad data and never returns NaN.

The reference frame of the poses is whatever frame the goal's and the measurement's `camera_pose` are
expressed in (the simulator uses the target frame, the camera looking along its z axis).

Joint space (config.space = 'joint', a RobotModel whose tool is the camera): the command is the joint
velocity q̇ in the model's joint order, inside this tick's joint box (core.joint_limits.joint_box: the speed
limits merged with the position limits less config.joint_limit_margin over Δt), and the output's twist
is the camera twist J(q) q̇ it produces (inside the camera velocity box; the axis mask, an
approximation of the arm's range in camera space, is not used). SOCO plans q̇ itself; IBVS and PBVS
map their six-axis twist through damped least squares (core.robot.damped_least_squares), scaled
uniformly into the speed box, and stop with 'joint_limit' before a joint would pass its range.

Acceleration limits (core.joint_limits has the rules): in joint space |q̇ₖ - q̇ₖ₋₁| ≤ a_max Δt, q̇ₖ₋₁ the
command sent last tick (`set_previous_command`), braking at a_max before the range, and a lagging drive's
motion to come (config.drive_lag_s) counted as committed; in camera space (3.23) ∩ |v - v_prev| ≤ a Δt,
v_prev the twist returned last tick (zero after a stop). SOCO plans inside these boxes; IBVS and PBVS
change their command from the previous one along a straight line as far as they allow.
"""
import math
import time
from collections import deque
from typing import Optional

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError, SingularOrientationError
from socovs_ros.core.drive import Drive
from socovs_ros.core.inputs import (BadInput, all_finite, checked_depths, checked_features, checked_joints,
                                    checked_pose)
from socovs_ros.core.joint_limits import (acceleration_box, acceleration_vector, joint_box, merge_change,
                                          scale_change)
from socovs_ros.core.robot import RobotModel, damped_least_squares, scale_into_box, singular_values
from socovs_ros.core.servo import ControllerConfig, ControlOutput, ControlStatus, ServoGoal, ServoMeasurement

#: Joint space: σ_min(J) below this times σ_max(J) is a singular camera Jacobian ('singular_jacobian').
SINGULAR_JACOBIAN = 1e-6
#: the executed velocity of a lagging drive is taken to lie between the commands of this many last ticks
LAG_TICKS = 3


class VisualServoController:
    """Base class of SocoController, IbvsController and PbvsController.

    `camera` is the intrinsics the controller believes (it may differ from the true camera); `robot`
    the arm carrying it (its tool the camera optical frame), needed in joint space.
    Subclasses implement `_twist(features, depths, pose) -> (twist6, iterations)`: the measurement as
    checked float arrays (features (n, 2) px, depths (n,) m, pose 4x4; None for what the controller does
    not read, see `uses_pose` / `uses_features`). They may raise `BadInput`, `SingularOrientationError`
    or `ControlFailure`.
    """

    #: Which parts of a measurement this controller reads (and therefore checks).
    uses_features = True
    uses_pose = True

    def __init__(self, config: ControllerConfig, camera: PinholeCamera, robot: Optional[RobotModel] = None):
        if not isinstance(camera, PinholeCamera):
            raise ConfigError(f'camera: expected a PinholeCamera, got {type(camera).__name__}')
        if robot is not None and not isinstance(robot, RobotModel):
            raise ConfigError(f'robot: expected a RobotModel, got {type(robot).__name__}')
        self.camera, self.robot = camera, robot
        self.latency_s, self.joint_drift = 0.0, None
        self.previous_command: Optional[np.ndarray] = None   # joint space: q̇ sent last tick (None: zero)
        self._sent = deque(maxlen=LAG_TICKS)  # joint space: the last commands sent (the drive's lag)
        self.drive_velocity: Optional[np.ndarray] = None   # joint space: the lagging drive's q̇ (None: none)
        self._change = None                   # joint space: this tick's acceleration box, if limited
        self._previous_twist: Optional[list] = None   # camera space: the twist returned last tick
        self.jacobian: Optional[np.ndarray] = None    # joint space: J(q) of the last tick
        self.config = self._check_space(config.validate())
        self._apply_config()
        self.goal: Optional[ServoGoal] = None
        self._goal_problem = 'no goal set'
        self.reset()

    # ----------------------------------------------------------------------------------------- API
    @property
    def alpha(self) -> Optional[float]:
        """The α in use: config.alpha, else the eq. (5.1) value resolved at the first tick (SOCO only)."""
        return self.config.alpha

    def set_goal(self, goal: ServoGoal) -> None:
        """Set s*, the goal depths and P*; also resets the per-run state (auto-α, warm starts).

        A malformed goal does not raise: every `compute()` then returns 'bad_input' naming the problem.
        """
        self.goal = goal
        try:
            self._goal_features, self._goal_depths, self._goal_pose = self._check_goal(goal)
            self._goal_problem = ''
        except BadInput as exc:
            self._goal_problem = f'goal: {exc}'
        self.reset()

    def reset(self) -> None:
        """Forget per-run state (auto-α, warm starts); the goal and config stay."""

    def set_latency(self, latency_s: float, joint_drift=None) -> None:
        """The next commands act latency_s beyond Δt (they are held until one answering a newer image
        arrives): in joint space the position limits hold over Δt + latency_s, from q moved by anything
        in joint_drift ((low, high) per joint: the motion committed since q was measured; None: none)."""
        if isinstance(latency_s, bool) or not isinstance(latency_s, (int, float)) or \
                not 0.0 <= latency_s < math.inf:
            raise ConfigError(f'latency_s: must be a finite number >= 0 (s), got {latency_s!r}')
        self.latency_s, self.joint_drift = float(latency_s), joint_drift

    def set_previous_command(self, qdot) -> None:
        """Joint space, once per tick: the q̇ the arm was sent last tick (None: none, the arm at rest), the
        reference of the acceleration limits |q̇ₖ - q̇ₖ₋₁| ≤ a_max Δt and of a lagging drive's motion."""
        self.previous_command = None if qdot is None else np.asarray(qdot, dtype=float).reshape(-1)
        self._sent.append(self._previous())
        self._follow_drive()

    def _follow_drive(self) -> None:
        """drive_velocity: the drive's executed q̇ after q̇ₖ₋₁ (zero when none was sent: a stop) held Δt, by
        the `_drive` model from the last estimate (zero at first); None without a lag."""
        if self._drive is None:
            self.drive_velocity = None
            return
        start = np.zeros(self.robot.n) if self.drive_velocity is None else self.drive_velocity
        moved = self._drive.step(start.tolist(), self._previous().tolist(), self.config.dt)[0]
        self.drive_velocity = np.array(moved)

    def record_stop(self) -> None:
        """This tick the arm was commanded zero (or the fallback's command) instead of this one's."""
        self._previous_twist = None

    def error_cone_ratio(self, m: ServoMeasurement, twist) -> Optional[float]:
        """‖e + L v Δt‖ / ‖e‖ of a twist, for a controller that bounds it (3.17); None otherwise."""
        return None

    def update_config(self, config: ControllerConfig) -> None:
        """Live tuning: the new config takes effect at the next `compute()` (the method cannot change)."""
        config = config.validate()
        if config.method != self.config.method:
            raise ConfigError(f'method: a {self.config.method} controller cannot become {config.method}; '
                              'build a new one with core.methods.make_controller')
        self.config = self._check_space(config)
        self._apply_config()

    def compute(self, m: ServoMeasurement) -> ControlOutput:
        """One control tick; solve_time_us is the wall time of the whole call (build + solve)."""
        start = time.perf_counter()
        try:
            if self._goal_problem:
                raise BadInput(self._goal_problem)
            if self._joint_space:
                out = self._joint_command(m, *self._check_measurement(m))
            else:
                self._tick_box = self._twist_box()
                twist, iterations = self._twist(*self._check_measurement(m))
                twist = np.asarray(twist, dtype=float).reshape(6).tolist()
                if not all(map(math.isfinite, twist)):
                    raise ControlFailure(ControlStatus.SOLVER_FAILED,
                                         'the controller produced a non-finite twist')
                if self._acceleration_step is not None:   # a driver's limit: the change's direction kept
                    twist = scale_change(self._previous_twist or [0.0] * 6, twist, *self._tick_box).tolist()
                out = ControlOutput(self._limit(twist), ControlStatus.OK, '', 0.0, int(iterations))
        except BadInput as exc:
            out = ControlOutput.stop(ControlStatus.BAD_INPUT, str(exc))
        except SingularOrientationError as exc:
            out = ControlOutput.stop(ControlStatus.SINGULAR, str(exc))
        except ControlFailure as exc:
            out = ControlOutput.stop(exc.status, exc.reason)
        except Exception as exc:  # a control loop must get an answer: report, never raise
            out = ControlOutput.stop(ControlStatus.SOLVER_FAILED,
                                     f'internal error: {type(exc).__name__}: {exc}')
        if self._joint_space and out.joint_velocities is None:
            out.joint_velocities = np.zeros(self.robot.n)
        if not self._joint_space:
            self._previous_twist = out.twist.tolist() if out.status == ControlStatus.OK else None
        out.solve_time_us = (time.perf_counter() - start) * 1e6
        return out

    # ------------------------------------------------------------------------------- for subclasses
    def _twist(self, features, depths, pose):
        raise NotImplementedError

    def _joint_velocity(self, features, depths, pose, q, J, sv, lower, upper):
        """(q̇, iterations) inside [lower, upper] (lists; sv: σ of J): the twist law through damped least
        squares (IBVS, PBVS), scaled uniformly into the speed box; a joint that would leave its
        position box this tick (pass its limit less the margin) stops the tick with 'joint_limit'.
        """
        twist, iterations = self._twist(features, depths, pose)
        qdot = scale_into_box(damped_least_squares(J, twist), self.robot.velocity)
        if self._change is not None:
            qdot = scale_change(self._previous(), qdot, *self._change)
        outward = np.flatnonzero((qdot > np.add(upper, 1e-12)) | (qdot < np.subtract(lower, 1e-12)))
        if outward.size:
            j = int(outward[0])
            joint = self.robot.joints[j]
            raise ControlFailure(ControlStatus.JOINT_LIMIT, f'joint {joint.name} would pass its range '
                                 f'[{joint.lower:g}, {joint.upper:g}] less the margin '
                                 f'{self.config.joint_limit_margin:g} (at {q[j]:.4f})')
        return qdot, iterations

    def _joint_command(self, m: ServoMeasurement, features, depths, pose) -> ControlOutput:
        """The joint-space tick: q̇ in this tick's joint box, and the camera twist J q̇ it produces."""
        robot, config = self.robot, self.config
        q = checked_joints(m.joint_positions, robot)
        J = self.jacobian = robot.camera_jacobian(q, pose=False)[1]
        sv = singular_values(J)
        if not sv[-1] > SINGULAR_JACOBIAN * sv[0]:
            raise ControlFailure(ControlStatus.SINGULAR_JACOBIAN, f'the camera Jacobian is singular at q = '
                                 f'{np.round(q, 4).tolist()} (σ_min/σ_max = {sv[-1] / sv[0]:.1e})')
        accel = self._acceleration
        self._change = None if accel is None else acceleration_box(self._previous(), accel, config.dt)
        lower, upper = joint_box(robot, q, config.dt + self.latency_s, config.joint_limit_margin,
                                 self._drift(), accel, self._change)
        self._tick_box = (lower, upper)
        qdot, iterations = self._joint_velocity(features, depths, pose, q, J, sv, lower, upper)
        qdot = np.asarray(qdot, dtype=float).reshape(robot.n)
        if not all_finite(qdot):
            raise ControlFailure(ControlStatus.SOLVER_FAILED,
                                 'the controller produced a non-finite joint velocity')
        # inside the camera velocity box (uniformly, the direction kept), then exactly inside the joint box
        twist = J @ qdot
        scale = _box_scale(twist.tolist(), *self._box) if self._twist_limited else 1.0
        values = qdot.tolist()
        if scale < 1.0 or not inside_box(values, lower, upper):
            qdot = np.array([min(max(v * scale, lo), hi) + 0.0 for v, lo, hi in zip(values, lower, upper)])
            twist = J @ qdot
        return ControlOutput(twist, ControlStatus.OK, '', 0.0, int(iterations), qdot)

    def _previous(self) -> np.ndarray:
        """q̇ₖ₋₁ of the acceleration limits (zero until set_previous_command)."""
        previous = self.previous_command
        return np.zeros(self.robot.n) if previous is None or previous.shape != (self.robot.n,) else previous

    def _drift(self):
        """joint_drift plus a lagging drive's motion still to come (δ times the largest of the last
        commands towards each limit, module docstring) and the error of the measured joints
        (config.uncertainty.joint_rad) either way."""
        lag, error = self.config.drive_lag_s if self._sent else 0.0, self._joint_error
        if lag <= 0.0 and not error:
            return self.joint_drift
        low, high = (np.zeros(self.robot.n),) * 2 if self.joint_drift is None else self.joint_drift
        sent = lag * (np.array(self._sent) if lag > 0.0 else np.zeros((1, self.robot.n)))
        return low + np.minimum(sent.min(axis=0), 0) - error, high + np.maximum(sent.max(axis=0), 0) + error

    def _check_space(self, config: ControllerConfig) -> ControllerConfig:
        if config.space == 'joint' and self.robot is None:
            raise ConfigError('space: joint space needs a robot model (none given)')
        return config

    def _apply_config(self) -> None:
        """Derive per-config constants (called at construction and by update_config)."""
        config = self.config
        self._joint_space = config.space == 'joint'
        # joint space: all six twist axes (the arm's range replaces the mask)
        self._free = np.arange(6) if self._joint_space else \
            np.flatnonzero(np.asarray(config.axis_mask, dtype=bool))
        self._v_lower, self._v_upper = config.velocity_box(masked=not self._joint_space)
        self._box = (self._v_lower.tolist(), self._v_upper.tolist())
        self._twist_limited = bool(np.isfinite(self._v_upper).any())
        self._acceleration_step = None if self._joint_space else config.acceleration_step()
        self._tick_box = self._box       # this tick's command box: the twist's; joint space: q̇'s, per tick
        accel = acceleration_vector(config.joint_accelerations, self.robot.joint_names) \
            if self._joint_space else []
        self._acceleration = accel if any(map(math.isfinite, accel)) else None
        self._drive = self._drive_model()
        self._joint_error = config.uncertainty.joint_rad if config.uncertainty is not None else 0.0

    def _drive_model(self) -> Optional[Drive]:
        """Joint space: the arm's drives as the controller models them, None without a lag: D.1 saturating
        at the joints' a_max, its τ from config.drive_lag_s = Drive.lag (τ, plus Δt/2 when it saturates)."""
        lag = self.config.drive_lag_s
        if not self._joint_space or lag <= 0.0:
            return None
        accel = tuple(self._acceleration or ())
        return Drive(max(0.0, lag - (0.5 * self.config.dt if accel else 0.0)), accel)

    def _limit(self, twist: list) -> np.ndarray:
        """The twist (6 floats) inside this tick's velocity box, masked axes exactly 0 (`limit_twist`)."""
        return np.array(_limited(twist, *self._tick_box))

    def _twist_box(self):
        """Camera space: this tick's (lower, upper) twist box, (3.23) ∩ the acceleration box (module
        docstring)."""
        step = self._acceleration_step
        if step is None:
            return self._box
        previous = np.zeros(6) if self._previous_twist is None else np.array(self._previous_twist)
        return merge_change(*self._box, (previous - step).tolist(), (previous + step).tolist())

    def _check_goal(self, goal):
        """(features, depths, pose) of a goal as float arrays, None where not read."""
        if not isinstance(goal, ServoGoal):
            raise BadInput(f'expected a ServoGoal, got {type(goal).__name__}')
        features = depths = pose = None
        if self.uses_features:
            features = checked_features(goal.features_px, None, 'features_px')
            depths = checked_depths(goal.depths_m, features.shape[0], 'depths_m')
        if self.uses_pose:
            pose = checked_pose(goal.camera_pose, 'camera_pose')
        return features, depths, pose

    def _check_measurement(self, m):
        """(features, depths, pose) of a measurement as float arrays, None where not read."""
        if not isinstance(m, ServoMeasurement):
            raise BadInput(f'expected a ServoMeasurement, got {type(m).__name__}')
        features = depths = pose = None
        if self.uses_features:
            n = self._goal_features.shape[0]
            features = checked_features(m.features_px, n, 'features_px')
            if self.config.depth_mode != 'desired':
                depths = checked_depths(m.depths_m, n, 'depths_m')
        if self.uses_pose:
            pose = checked_pose(m.camera_pose, 'camera_pose')
        return features, depths, pose


class ControlFailure(Exception):
    """The tick failed for a reason other than bad input: carries the status and a one-line reason."""

    def __init__(self, status: str, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


def limit_twist(twist, lower, upper) -> np.ndarray:
    """Scale a twist uniformly into the box [lower, upper] (direction kept), then clip exactly.

    Masked axes have lower = upper = 0 and come out exactly 0.0. The uniform scaling keeps the
    direction the baselines ask for; for SOCO, whose twist is already inside the box up to solver
    tolerance, it only removes that tolerance.
    """
    six = (np.asarray(a, dtype=float).reshape(6).tolist() for a in (twist, lower, upper))
    return np.array(_limited(*six))


def inside_box(x, lower, upper) -> bool:
    """Every x_i within [lower_i, upper_i] (plain floats)."""
    return all(lo <= value <= hi for value, lo, hi in zip(x, lower, upper))


def _box_scale(twist: list, lower: list, upper: list) -> float:
    """The largest s ≤ 1 with s·twist inside the box, ignoring axes pinned to 0 (plain floats)."""
    scale = 1.0
    for value, lo, hi in zip(twist, lower, upper):
        if value > hi > 0.0:
            scale = min(scale, hi / value)
        elif value < lo < 0.0:
            scale = min(scale, lo / value)
    return scale


def _limited(twist: list, lower: list, upper: list) -> list:
    """`limit_twist` on lists of 6 floats (plain float arithmetic: the per-tick path)."""
    scale = _box_scale(twist, lower, upper)
    # clipped, and + 0.0: no negative zeros
    return [min(max(value * scale, lo), hi) + 0.0 for value, lo, hi in zip(twist, lower, upper)]
