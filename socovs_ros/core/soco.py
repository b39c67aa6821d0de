"""SOCO visual servoing (Nematollahi, Vakanski, Janabi-Sharifi; eqs. 3.16-3.23): the controller.

Size: one controller in both spaces: each tick's data, its cone program and the visibility step around
it, wired together; the rules themselves live in core.cone_program, core.visibility and core.joint_limits.

Each tick solves the cone program of core.cone_program (the rows (3.16)-(3.23), their scaling and the
solver) on the tick's e_c = P - P* (eq. 2.4, angles wrapped), G = G_c (eq. 2.9, core.pose), e_s = s - s*
in pixels and L the pixel interaction matrix of config.depth_mode (core.interaction).

Choices that the paper leaves open, and why:
- w, the weight of the feature error inside the error-reduction cone (3.17), is config.feature_weight
  or, when None, 1/f with f the mean of fx and fy: the feature error then counts in normalised image
  coordinates, commensurate with metres and radians. With w = 1 (pixels) the pixel part dominates the
  cone and the 180° rotation about the optical axis retreats metres instead of centimetres.
  τ_s stays in pixels, so α of eq. (5.1), a pixels-per-pose-unit ratio, keeps its meaning.
- α = config.alpha, or eq. (5.1) ‖s0 - s*‖/‖P0 - P*‖ from the first tick of the run (after set_goal
  or reset) when config.alpha is None; 1.0 if the first pose error is zero.
- A_u for u = 0: the line through e(t_k) and 0 degenerates to the point 0, and the distance to a point
  is the norm, so A_0 = I (the camera, or the image, is already where it should be: any motion of it
  costs). When the whole error [e_c; w e_s] is below CONVERGED_NORM the tick returns a zero twist, 'ok'.
- Visibility: a feature already outside the bounds (noise, or a start outside) gets that bound
  relaxed to its current coordinate for this tick: it may not move further out, and may move in.
- Scaling: every right-hand side is divided by σ = ‖[e_c; w e_s]‖ (the problem is homogeneous in
  (e, v, τ, bounds)), so the solver always sees a unit error and the relative accuracy of the cone
  (3.17) does not degrade as the error shrinks; the twist is multiplied back by σ. The scaled box
  bounds grow like 1/σ; near the goal (σ ~ 1e-8) they reach 1e10, and Clarabel then wrongly reports
  'DualInfeasible' at its first iteration. A bound that the cone (3.17) already implies is therefore
  capped: with ‖E‖ = 1, ‖J v‖ ≤ 1 + λ < 2, so |(L Δt v)_i| < 2/w and, as every singular value of
  G_c is ≥ 1/√3 (the columns of T are unit vectors), |v_j| < 2√3/Δt. Capping the scaled visibility
  bounds at VISIBILITY_CAP/w and the velocity bounds at VELOCITY_CAP/Δt (twice those) leaves the
  feasible set unchanged.
- Speed: one persistent Clarabel solver per program structure (number of points, free axes, finite
  velocity limits, visibility on/off; rebuilt by set_goal, reset and update_config), updated in place;
  a tick the persistent solver does not solve is retried once on a fresh solver (core.cone_program).
- Visibility along the whole motion (issue #15, core.visibility, docs/visibility.md): (3.22) holds for
  the first-order prediction at the tick's end; every command is then checked on the exact motion of
  the believed model over the time it acts, and (3.22) tightened by the overshoot and the tick re-solved
  (at most core.visibility.ROUNDS times), else the command scaled down along its direction until its
  motion is inside (the reason says so; the decrease it still guarantees is 1 - κ(1 - λ)).
- Status: Clarabel 'Solved' gives 'ok'; (almost) primal infeasible gives 'infeasible' (λ cannot be met
  inside the boxes, e.g. at the noise floor or under tight velocity limits); anything else 'solver_failed'.
"""
import math
from typing import Optional

import numpy as np

from socovs_ros.core.cone_program import VELOCITY_CAP, ConeProgram, Structure, Tick, image_limits
from socovs_ros.core.controllers import BadInput, ControlFailure, VisualServoController, inside_box
from socovs_ros.core.errors import SingularOrientationError
from socovs_ros.core.interaction import pixel_interaction_matrix, servo_interaction_matrix
from socovs_ros.core.pose import pose_error, pose_jacobian, pose_vector
from socovs_ros.core.servo import ControlOutput, ControlStatus, ServoMeasurement
from socovs_ros.core.joint_limits import braking_commands
from socovs_ros.core.visibility import (PRE_TIGHTENING, Window, camera_points, joint_motions, joint_reach,
                                        keep_inside, lag_drift, twist_drift, twist_gate, twist_motions)

#: ‖[e_c; w e_s]‖ below this is "at the goal": zero twist, status 'ok'.
CONVERGED_NORM = 1e-12
#: ‖u‖ at or below this makes A_u = I (see the module docstring).
DEGENERATE_NORM = 1e-12
#: Joint space: a q̇ this close (rad/s) to its box bound counts as held by it (see SocoController)
BOX_SLACK = 1e-6
#: Joint space's fastest feasible decrease (`rate_variable`): the weight of α τ_c + τ_s against ρ. A 5-DOF
#: arm cannot keep the camera on its straight line, so τ_c stays large: with 1e-4 (the camera-space
#: weight of core.robust_soco) the A255 at its shoulder limit got λ 0.985 where 0.969 was feasible;
#: with 1e-6, 0.96895 (test_joint_space.py)
JOINT_RATE_EPSILON = 1e-6


class SocoController(VisualServoController):
    """The SOCO controller; see the module docstring for the problem and the choices made.

    Joint space (see core.controllers): the decision variable is q̇ and the twist J(q) q̇, substituted
    into (3.17)-(3.22); (3.23) becomes the joint box of the tick (each joint's speed limit merged with
    its position limits less the margin over Δt) plus, when set, the camera velocity box as rows on
    J q̇. Scaled by 1/σ, the joint box is capped at VELOCITY_CAP/(Δt σ_min(J)): with ‖G_c J q̇ Δt‖ < 2
    and σ_min(G_c) ≥ 1/√3, |q̇_j| < 2√3/(Δt σ_min(J)), so the cap leaves the feasible set unchanged.
    An infeasible tick with a joint at a position bound is reported as 'joint_limit'.

    Speed (joint space): each tick first solves the program without the joint and camera velocity box
    rows (`_problem`); when its q̇ lies inside both boxes it is also optimal with them (the boxes only
    shrink the feasible set), otherwise the tick is solved again with the rows (`_boxed`, a second
    persistent solver). In servoing the boxes rarely bind, so most ticks cost one smaller solve; after
    a tick that needed them (a joint held at its limit) the next one starts with the rows.

    A redundant arm (n > 6) leaves the null space of J free in the program without the rows (nothing
    in (3.16)-(3.22) depends on it); Clarabel (regularised) returns a small q̇ there, and should one leave
    the speed box the tick is solved with the rows, which bound it. No null-space objective is added.
    """

    def __init__(self, config, camera, robot=None):
        self._problem = self._boxed = None
        self._box_bound = False               # the last joint-space tick needed the box rows
        self._tighten, self._kappa = None, 1.0     # core.visibility's (3.22) tightening, its scale-down
        self.base_twist = None                     # the twist κ blended from (None: zero; keep_inside)
        self._braked = False                       # the scaled tick's box did not hold zero
        self._remainder = None                     # the last command's remainder bound (px)
        super().__init__(config, camera, robot)

    def compute(self, m: ServoMeasurement) -> ControlOutput:
        self._kappa, self.base_twist, self._braked = 1.0, None, False
        out = super().compute(m)
        if self._kappa < 1.0 and out.status == ControlStatus.OK:
            out.reason = '; '.join(filter(None, (out.reason, self.scaled_note())))
        return out

    def scaled_note(self) -> str:
        """The reason's note when core.visibility scaled this tick's command down ('' when it did not)."""
        if self._kappa >= 1.0:
            return ''
        if self.base_twist is not None:
            towards = 'the braking command'
        else:
            towards = 'zero, outside the acceleration box' if self._braked else 'zero'
        return f'visibility along the motion: command scaled by {self._kappa:.3g} towards {towards}'

    @property
    def alpha(self):
        return self.config.alpha if self.config.alpha is not None else self._auto_alpha

    @property
    def feature_weight(self) -> float:
        """w of the cone (3.17): config.feature_weight, or 1/f."""
        return self._weight

    def reset(self) -> None:
        self._auto_alpha = self._remainder = None
        self._problem = self._boxed = None
        self._box_bound = False

    def _apply_config(self) -> None:
        super()._apply_config()
        config = self.config
        self._weight = (config.feature_weight if config.feature_weight is not None
                        else 2.0 / (self.camera.fx + self.camera.fy))
        if self._joint_space:
            self._twist_rows = np.flatnonzero(np.isfinite(self._v_upper))
            self._twist_bounds = np.concatenate((self._v_upper[self._twist_rows],
                                                 -self._v_lower[self._twist_rows]))
            structure = ('joint', self.robot.n, tuple(self._twist_rows), config.image_bounds)
        else:
            free = self._free
            step = self._acceleration_step                # rows for a velocity or an acceleration bound
            rows = [int(k) for k in free if np.isfinite(self._v_upper[k]) or
                    (step is not None and np.isfinite(step[k]))]
            self._camera_rows = tuple(rows)
            self._camera_bounds = np.concatenate((self._v_upper[rows], -self._v_lower[rows]))
            structure = ('camera', tuple(free), tuple(self._v_lower), tuple(self._v_upper),
                         config.image_bounds)
        # λ, α, Δt, w, depth_mode are per-tick data; the rest shapes the cone program
        if structure != getattr(self, '_structure', None):
            self._structure, self._problem, self._boxed = structure, None, None   # rebuilt at the next tick
            self._box_bound = False

    def _check_goal(self, goal):
        features, depths, pose = super()._check_goal(goal)
        self._goal_s = features.reshape(-1)
        self._goal_P = pose_vector(pose)
        return features, depths, pose

    def error_cone_ratio(self, m: ServoMeasurement, twist) -> Optional[float]:
        """‖E + J v Δt‖ / ‖E‖ for a twist v in the linear model (3.17)-(3.19), E = [e_c; w e_s] of m.

        SOCO keeps it ≤ λ for its planned twist; for an executed twist (e.g. through damped least
        squares) it says whether the guarantee held. None for a measurement it cannot use or at the goal.
        """
        try:
            features, depths, pose = self._check_measurement(m)
        except BadInput:
            return None
        if self._goal_problem:
            return None
        e_c = pose_error(pose_vector(pose), self._goal_P)
        e_s = features.reshape(-1) - self._goal_s
        now = math.sqrt(float(e_c @ e_c) + self._weight ** 2 * float(e_s @ e_s))
        if now < CONVERGED_NORM:
            return None
        L = servo_interaction_matrix(self.camera, features, depths, self._goal_features, self._goal_depths,
                                     self.config.depth_mode)
        try:
            G = pose_jacobian(pose_vector(pose))
        except SingularOrientationError:
            return None
        v = np.asarray(twist, dtype=float).reshape(6) * self.config.dt
        ahead = np.concatenate((e_c + G @ v, self._weight * (e_s + L @ v)))
        return float(np.linalg.norm(ahead)) / now

    def _twist(self, features, depths, pose):
        if self._acceleration_step is not None:     # this tick's velocity box (core.controllers)
            lower, upper = (np.array(bound) for bound in self._tick_box)
            rows = list(self._camera_rows)
            self._camera_bounds = np.concatenate((upper[rows], -lower[rows]))
        data = self._tick_data(features, depths, pose)
        if data is None:
            return [0.0] * 6, 0
        if self.config.image_bounds is None:
            return self._solve_tick(features, depths, *data)
        start = self._pending_motion()
        first, tightened = self._first_solve(lambda: self._solve_tick(features, depths, *data), len(features),
                                             start is None and self._nominal_model())
        window = self._window(features, depths, self.config.dt,
                              lambda twist, times: twist_motions(twist, times, start), start)
        if start is None:
            used = self._goal_depths if depths is None else depths
            L = data[3] if self.config.depth_mode == 'current' else \
                pixel_interaction_matrix(self.camera, features, used)
            window.gate = twist_gate(window, L, used)
        floors = self._floors()
        twist, iterations, self._kappa, base = keep_inside(
            window, first, lambda: self._solve_tick(features, depths, *data), self._set_tightening, tightened,
            floors)
        self._braked = bool(floors)
        self._remainder = window.remainder if self._kappa == 1.0 else None
        self.base_twist = base
        return twist.tolist(), iterations

    def _first_solve(self, solve, n_points: int, predicted: bool):
        """(solve(), θ px): the tick's program with (3.22) tightened by θ = PRE_TIGHTENING times the last
        command's remainder bound when `predicted` (core.visibility), else θ = 0; a tightened program
        that fails is solved again untightened."""
        theta = PRE_TIGHTENING * self._remainder if predicted and self._remainder else 0.0
        if theta > 0.0:
            full = np.full(2 * n_points, theta)
            self._set_tightening(full, full)
            try:
                return solve(), theta
            except ControlFailure:
                pass
            finally:
                self._set_tightening(None, None)
        return solve(), 0.0

    def _joint_command(self, m, features, depths, pose):
        """The base's joint-space tick, its q̇ kept visible along the arm's motion (core.visibility; the
        cheap gate with the twist's change bounded by core.visibility.twist_drift on a revolute chain)."""
        if self.config.image_bounds is None:
            return super()._joint_command(m, features, depths, pose)
        outputs = []

        def solve():
            outputs.append(super(SocoController, self)._joint_command(m, features, depths, pose))
            return outputs[-1].joint_velocities, outputs[-1].iterations
        first, tightened = self._first_solve(solve, len(features), self._nominal_model())
        q = np.asarray(m.joint_positions, dtype=float)
        offset = self._pending_joints()   # the latency: the pending motion, or this command acting longer
        motions = joint_motions(self.robot, q, offset)
        horizon = self.config.dt + self._coasting() + (self.latency_s if offset is None else 0.0)
        drive = None if self.drive_velocity is None else self._drive
        lagged = None if drive is None else joint_motions(self.robot, q, offset, (self.drive_velocity, drive))
        window = self._window(features, depths, horizon, motions,
                              None if offset is None else motions(np.zeros(self.robot.n), np.zeros(1))[0],
                              lagged)
        reach = joint_reach(self.robot)
        if reach is not None and offset is None:
            used = self._goal_depths if depths is None else depths
            J = self.jacobian
            L = pixel_interaction_matrix(self.camera, features, used)
            window.gate = twist_gate(window, L, used, lambda qdot: J @ qdot,
                                     lambda qdot: twist_drift(reach, qdot.tolist()))
            if lagged is not None:      # from the drive's velocity now, its change bounded (lag_drift)
                start = self.drive_velocity
                window.lag_gate = twist_gate(window, L, used, lambda qdot: J @ start,
                                             lambda qdot: lag_drift(reach, start, qdot, drive), records=False)
        floors = self._floors()
        qdot, iterations, self._kappa, base = keep_inside(window, first, solve, self._set_tightening,
                                                          tightened, floors)
        self._braked = bool(floors)
        self._remainder = window.remainder if self._kappa == 1.0 else None
        self.base_twist = None if base is None else self.jacobian @ base
        return ControlOutput(self.jacobian @ qdot, ControlStatus.OK, '', 0.0, int(iterations), qdot)

    def _floors(self) -> list:
        """core.joint_limits.braking_commands of this tick's box (camera space: the twist's; joint space:
        q̇'s) from the last command, for keep_inside's blend."""
        if self._joint_space:
            step = None if self._acceleration is None else np.asarray(self._acceleration) * self.config.dt
            return braking_commands(self._previous(), step, *self._tick_box)
        return braking_commands(self._previous_twist or np.zeros(6), self._acceleration_step, *self._tick_box)

    def _coasting(self) -> float:
        """Joint space: how much longer than the tick the arm may keep moving after this command (s): a
        lagging drive's δ (config.drive_lag_s), plus, with acceleration limits, half the time to brake at
        a_max from the fastest speed this tick allows (the braking ramp's distance, q̇²/(2 a_max))."""
        coasting = self.config.drive_lag_s
        if self._acceleration is not None:
            speed = np.abs(self._previous()) + np.asarray(self._acceleration) * self.config.dt
            coasting += 0.5 * float(np.max(np.minimum(speed, self.robot.velocity) / self._acceleration))
        return coasting

    def _window(self, features, depths, horizon, motions, start=None, lagged=None) -> Window:
        """core.visibility's exact prediction of this tick over `horizon` s (believed points and bounds)."""
        points = camera_points(self.camera, features, self._goal_depths if depths is None else depths)
        s_lo, s_hi = image_limits(tuple(self.config.image_bounds), len(features))
        spread = self._bounds_spread()
        if spread is not None:
            s_lo, s_hi = s_lo + spread[1], s_hi - spread[0]
        return Window(self.camera, points, s_lo, s_hi, horizon, motions, self._worst_case(), start, features,
                      lagged)

    def _set_tightening(self, hi, lo) -> None:
        """core.visibility's tightening of (3.22) for this tick's next solves (None: none)."""
        self._tighten = None if hi is None else (hi, lo)

    def _nominal_model(self) -> bool:
        """No model error is assumed (robust_soco: no uncertainty bounds, no latency): the next solve may
        be pre-tightened (with bounds, pre-tightening a point at its worst-case bound would push it in)."""
        return True

    def _pending_motion(self):
        """T_now_start: the camera's motion before this tick's command acts (robust_soco: the latency)."""
        return None

    def _pending_joints(self) -> Optional[np.ndarray]:
        """Joint space: the joints' motion before this tick's command acts (robust_soco: the latency's
        pending commands; None: the command is taken to act over the latency too)."""
        return None

    def _bounds_spread(self):
        """(hi, lo) px (2n,) each: how much further inside (3.22) this tick's motion must stay (robust_soco:
        for a latency shorter than its bound); None: none."""
        return None

    def _worst_case(self):
        """The model error (3.22) covers along the motion, f(command, times) -> (N, 2n) px; None nominal."""
        return None

    def _solve_tick(self, features, depths, e_c, e_s, G, L, s, sigma, degenerate):
        """(twist6, iterations) of the camera-space cone program for this tick's data (robust_soco
        overrides it)."""
        config = self.config
        if self._problem is None:
            self._problem = ConeProgram(Structure(len(features), len(self._free), tuple(self._free.tolist()),
                                                  config.image_bounds, self._camera_rows))
        v_free, iterations = self._problem.solve(Tick(e_c, e_s, G, L, s, sigma, degenerate, config.dt,
                                                      config.error_reduction_rate, self._weight, self.alpha,
                                                      twist_bounds=self._camera_bounds,
                                                      tighten=self._tighten))
        if len(v_free) == 6:
            return v_free, iterations
        twist = [0.0] * 6
        for j, v in zip(self._free.tolist(), v_free):
            twist[j] = v
        return twist, iterations

    def _joint_velocity(self, features, depths, pose, q, J, sv, lower, upper):
        data = self._tick_data(features, depths, pose)
        if data is None:
            return [0.0] * self.robot.n, 0
        return self._nominal_joint_velocity(len(features), data, J, sv, lower, upper)

    def _nominal_joint_velocity(self, n_points: int, data, J, sv, lower, upper):
        """(q̇, iterations) of nominal SOCO's joint-space programs on a tick's `_tick_data` (the class
        docstring: without the boxes first, with them when needed)."""
        if self._problem is None:
            self._problem = self._joint_program(n_points)
        iterations, relaxed_solved = 0, False
        if not self._box_bound:   # an 'infeasible' here: λ cannot be met even without the boxes
            qdot, iterations = self._problem.solve(self._joint_tick(data, J))
            relaxed_solved = True
            if inside_box(qdot, lower, upper) and (not self._twist_rows.size
                                                   or inside_box((J @ qdot).tolist(), *self._box)):
                return qdot, iterations
        if self._boxed is None:
            self._boxed = self._joint_program(n_points, boxed=True)
        try:
            qdot, more = self._boxed.solve(self._joint_tick(data, J, sv, lower, upper))
        except ControlFailure as exc:
            failure = self._joint_limit_failure(exc, lower, upper)
            if failure is None:
                raise
            if not relaxed_solved:   # raises 'infeasible' if the limits are not what prevents λ
                self._problem.solve(self._joint_tick(data, J))
            raise failure from None
        held = not inside_box(qdot, [lo + BOX_SLACK for lo in lower], [hi - BOX_SLACK for hi in upper])
        self._box_bound = held or (self._twist_rows.size > 0
                                   and not inside_box((J @ qdot).tolist(), *self._box))
        return qdot, iterations + more

    def _joint_limit_failure(self, exc: ControlFailure, lower, upper) -> Optional[ControlFailure]:
        """'joint_limit' naming the joints pinned at a position bound, for an 'infeasible' tick with any
        (None otherwise)."""
        names = self.robot.joint_names
        pinned = [names[j] for j in range(self.robot.n) if upper[j] <= 0.0 or lower[j] >= 0.0]
        if exc.status != 'infeasible' or not pinned:
            return None
        return ControlFailure('joint_limit', f'no motion meets λ with {", ".join(pinned)} at '
                              f'{"its" if len(pinned) == 1 else "their"} limit less the margin '
                              f'({exc.reason})')

    def _joint_program(self, n_points: int, boxed: bool = False, rate: bool = False) -> ConeProgram:
        """The joint-space program: without the boxes, with the joint box and the camera velocity rows
        (`boxed`), and with the fastest feasible decrease (`rate`, core.robust_soco)."""
        return ConeProgram(Structure(n_points, self.robot.n, None, self.config.image_bounds,
                                     tuple(self._twist_rows.tolist()) if boxed else (), joint_box=boxed,
                                     rate=rate, rate_epsilon=JOINT_RATE_EPSILON if rate else 1.0))

    def _tick_data(self, features, depths, pose):
        """(e_c, e_s, G_c, L, s, σ, degenerate) of a measurement; None at the goal (σ ≈ 0)."""
        config = self.config
        s = features.reshape(-1)
        e_s = s - self._goal_s
        P = pose_vector(pose)
        e_c = pose_error(P, self._goal_P)
        w = self._weight
        norm2_c, norm2_s = float(e_c @ e_c), float(e_s @ e_s)
        sigma2 = norm2_c + w * w * norm2_s
        if sigma2 < CONVERGED_NORM ** 2:
            return None
        G = pose_jacobian(P)  # raises SingularOrientationError near θ = ±90°
        L = servo_interaction_matrix(self.camera, features, depths, self._goal_features,
                                     self._goal_depths, config.depth_mode)
        if self._auto_alpha is None:
            norm_c = math.sqrt(norm2_c)
            self._auto_alpha = math.sqrt(norm2_s) / norm_c if norm_c > DEGENERATE_NORM else 1.0
        degenerate = (norm2_c <= DEGENERATE_NORM ** 2, norm2_s <= DEGENERATE_NORM ** 2)
        return e_c, e_s, G, L, s, math.sqrt(sigma2), degenerate

    def _joint_tick(self, data, J, sv=None, lower=None, upper=None, **robust) -> Tick:
        """The joint-space Tick (x = q̇, T = J(q)) of a tick's `_tick_data`, inside the joint box [lower,
        upper] with the camera velocity rows when given (its σ-scaled cap VELOCITY_CAP/(Δt σ_min(J)), sv
        the σ of J), and the robust terms R, D, noise_px, GR when given."""
        config = self.config
        boxed = {}
        if lower is not None:
            boxed = dict(x_bounds=np.concatenate((upper, np.negative(lower))),
                         x_cap=VELOCITY_CAP / (config.dt * float(sv[-1])), twist_bounds=self._twist_bounds)
        return Tick(*data, config.dt, config.error_reduction_rate, self._weight, self.alpha, J,
                    tighten=self._tighten, **boxed, **robust)
