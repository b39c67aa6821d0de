"""Robust SOCO (issues #9, #15.3): eqs. (3.16)-(3.23) held for every error within core.uncertainty's bounds.

Size: one controller; camera and joint space share its model terms, latency, phases and stretched nominal
direction, and only differ in the map T, so splitting them would write those twice.

One tick solves, for the command x (the twist is v = T x, T the 6 x m map: the free axes in camera
space, J(q) in joint space, x = q̇), with d = Δt T x the displacement this command causes and D (in x's
coordinates) the displacement of the commands still pending when it starts (the latency model of
core.uncertainty.delay_pieces, at the latency bound), one cone program:

    min  α τ_c + τ_s                                                                   (3.16)
    s.t. ‖[e_c + G d ; w (e_s + L̂ d)]‖ + t_r ≤ (λ + ρ) σ                               (3.17) robust
         ‖[G_R; w R] y_e‖ ≤ t_r,  -y_e ≤ Δt x ≤ y_e              (the worst model error in (3.17))
         ‖A_{e_c} G d‖ ≤ τ_c,   ‖A_{e_s} L̂ d‖ ≤ τ_s                                     (3.20), (3.21)
         P_i (D + Δt x) + R_i y ≤ s_hi,i - s_i - ν_hi,i                                (3.22) robust
         -P_i (D + Δt x) + R_i y ≤ s_i - s_lo,i - ν_lo,i,  -y ≤ D + Δt x ≤ y
         v_lo ≤ T x ≤ v_hi (camera), the joint box and the camera velocity rows (joint) (3.23)
         0 ≤ ρ ≤ 1 - λ

P = L̂ T is the pixel map of the command, L̂ the centre of the interval hull of the true interaction
matrix (core.uncertainty.interaction_bounds), R ≥ |P_true - P| its radius with what the arm adds (a
hand-eye error, the measured joints' error: core.uncertainty.command_radius) and G_R the same for the
pose (the true twist is not the planned one): for a displacement δ a row gives P_true,i δ ≤ P_i δ + R_i |δ|
over the whole hull, hence the ℓ1 terms R_i y with y ≥ |D + Δt x|; in (3.17) the error of [G d; w L̂ d]
is at most ‖[G_R; w R] |Δt x|‖ ≤ t_r (without latency D = 0 and y_e is y). ν is the noise bound plus,
per coordinate and side, what a latency shorter than the bound leaves pending (`pending_range`). Bounding
|d| by y + |D| instead would make (3.17) depend on the previous command and, measured, makes the loop
chatter. The derivations and the bound each constraint guarantees are in docs/robustness.md.

The nominal direction first: each tick starts with nominal SOCO's own program (core.soco, on the believed
L), whose displacement d_n is optimal for (3.16) under the nominal (3.17). The robust (3.17) for κ d_n,
‖E + κ a‖ + κ b ≤ λσ with a = [G d_n; w L̂ d_n] and b = ‖[G_R; w R] |x_n Δt|‖, is a scalar quadratic in κ
(`stretch_to_robust_cone`): the smallest κ ≥ 1 that meets it takes the same direction further, until the
worst-case error decreases at λ. When κ d_n also passes the robust (3.22) (with D) and (3.23), exactly
as the program states them (`admits`; in joint space the joint box too), it is the tick's command:
every robust constraint holds for it, and it keeps nominal SOCO's path (the direction field is the
same; only the step is longer). Otherwise the robust program below is solved. The nominal direction
is not tried while the last robust solution has a visibility or velocity row active (the border, the
limits), nor for NOMINAL_RETRY ticks after it last failed: each try costs a nominal solve. The choice
only costs or saves time: the command always meets every robust row.

Two phases per tick of the program: ρ is held at 0 (its column is 0 in (3.17)); when that is
infeasible, the same program with ρ in (3.17) and the objective ρ + ε(α τ_c + τ_s) gives the fastest
decrease feasible inside the limits (velocity, visibility): the tick is 'ok' with `reduced_rate` and the
achieved λ + ρ. When even ρ = 1 - λ (no decrease) is infeasible, or Clarabel fails, the tick is
'infeasible' / 'solver_failed'. The visibility rows are in both phases: no fallback drops them. Nominal
SOCO (no uncertainty, no latency) runs core.soco's program and only its 'infeasible' ticks come here,
with R = 0 and D = 0. In joint space the same: nominal SOCO's joint-space tick when the model is exact
and there is no latency; otherwise nominal SOCO's q̇ stretched, else the robust program on q̇.

The program is core.cone_program's with `robust` and `rate` (its rows `interaction_error`,
`displacement`, `error_displacement`, the robust terms of `error_reduction` and `visibility`). Scaling
as in core.soco: every right-hand side over σ = ‖[e_c; w e_s]‖, the twist multiplied back; the scaled
visibility bounds capped at VISIBILITY_CAP/w + (|L̂| + R)|D|/σ and the velocity bounds at
VELOCITY_CAP/Δt, bounds the cone (3.17) already implies (so the feasible set is unchanged).
"""
import math

import numpy as np

from socovs_ros.core.cone_program import ConeProgram, Structure, Tick, image_slack
from socovs_ros.core.controllers import ControlFailure, inside_box
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import se3_exp
from socovs_ros.core.soco import JOINT_RATE_EPSILON, SocoController
from socovs_ros.core.uncertainty import (Uncertainty, command_radius, delay_pieces, interaction_bounds,
                                         jacobian_radius, part_radius, pending_range, twist_map_radius)
from socovs_ros.core.visibility import joint_reach, scaled_rate

#: weight of α τ_c + τ_s against ρ in the reduced-rate phase. Smaller weights find a rate closer to the
#: fastest, but at the noise floor the motion is then fixed by the constraints, not by (3.16), and it
#: jitters more: Case 2 with 1 px noise (twist RMS along z 1.2 mm/s against 0.7 with 1e-4) did not meet
#: its 0.5 px / 1 mm thresholds in 3,000 ticks with 1e-5 and 1e-6; with 1e-4 in 939 (test_robust_cases.py)
REDUCED_RATE_EPSILON = 1e-4
#: an achieved λ + ρ at or above 1 - this is no decrease at all: 'infeasible'
NO_DECREASE = 1e-6
#: a row of (3.22) or (3.23) with less slack than this (over σ) in the robust solution is active
ACTIVE_SLACK = 1e-6
#: ticks the nominal direction is not tried after it failed (measured on the bench's border runs:
#: after a failure the next tries mostly fail too, until the points leave the border)
NOMINAL_RETRY = 8
#: commands remembered for the latency prediction (latency up to this many Δt)
HISTORY = 64


def admits(structure: Structure, P: np.ndarray, delta, tick: Tick) -> bool:
    """Whether the displacement δ = D + d a command ends at (in its own coordinates, P the pixel map of
    them) meets the robust (3.22) exactly as the program states it, unscaled (no coordinate may be
    outside in the worst case)."""
    if structure.image_bounds is None:
        return True
    slack_hi, slack_lo = image_slack(*structure.image_limits(), tick.s, tick.noise_px)
    if slack_hi.min() < 0.0 or slack_lo.min() < 0.0:
        return False
    if tick.tighten is not None:
        slack_hi, slack_lo = slack_hi - tick.tighten[0], slack_lo - tick.tighten[1]
    moved, worst = P @ delta, tick.R @ np.abs(delta)
    return not (np.any(moved + worst > slack_hi) or np.any(worst - moved > slack_lo))


def stretch_to_robust_cone(E: np.ndarray, a: np.ndarray, b: float, bound: float):
    """The smallest κ ≥ 1 with ‖E + κ a‖ + κ b ≤ bound (the robust (3.17) for κ d), or None.

    E = [e_c; w e_s], a = [G d; w L̂ d], b = w ‖R |d|‖, bound = λσ. For bound - κ b ≥ 0 the inequality
    is q(κ) = (‖a‖² - b²) κ² + 2 (E·a + bound b) κ + ‖E‖² - bound² ≤ 0; ‖E‖ > bound, so q(0) > 0 and the
    κ that meet it form one interval (the left side is convex in κ). The root is moved 1e-9 inside and
    the inequality verified in floating point.
    """
    EE, Ea, aa = float(E @ E), float(E @ a), float(a @ a)
    a2, half, c = aa - b * b, Ea + bound * b, EE - bound * bound
    disc = half * half - a2 * c
    if a2 > 0.0 and disc >= 0.0 and half < 0.0:     # a convex q: the interval between its two roots
        low, high = (-half - math.sqrt(disc)) / a2, (-half + math.sqrt(disc)) / a2
    elif a2 < 0.0:                                  # concave, q(0) > 0: from its positive root on
        low, high = (-half - math.sqrt(disc)) / a2, math.inf
    elif a2 == 0.0 and half < 0.0:
        low, high = -c / (2.0 * half), math.inf
    else:
        return None
    kappa = max(1.0, low * (1.0 + 1e-9))
    if kappa > high or kappa * b > bound \
            or math.sqrt(max(0.0, EE + 2.0 * kappa * Ea + kappa * kappa * aa)) + kappa * b > bound:
        return None
    return kappa


class RobustSocoController(SocoController):
    """SOCO with the uncertainty bounds of config.uncertainty (None or all zero: nominal SOCO), and the
    fastest feasible decrease instead of 'infeasible' (see the module docstring). `method: soco` builds it.

    The node's API: `set_latency(seconds)` per tick (the bound of the latency: the measured feature age
    plus the command's delay); every `compute()` remembers the command it returned (the twist, or q̇ in
    joint space), the commands still pending over the latency (core.uncertainty.delay_pieces, each
    assumed to act Δt). The output says `reduced_rate` and `achieved_rate` (λ + ρ), and names relaxed
    visibility rows in `reason`.
    """

    def reset(self) -> None:
        super().reset()
        self._history = []
        self._rated = None                # joint space: the boxed program with λ + ρ
        self._robust_joint = None         # joint space: the robust boxed program
        self._robust_bound = False        # the last robust solution had a (3.22)/(3.23) row active
        self._nominal_wait = 0            # ticks before the nominal direction is tried again

    def _apply_config(self) -> None:
        super()._apply_config()
        self._uncertainty = self.config.uncertainty or Uncertainty()
        self._latency = self._uncertainty.latency_s
        if self._joint_space and self._uncertainty.joint_rad and joint_reach(self.robot) is None:
            raise ConfigError('uncertainty.joint_rad: bounds the Jacobian of a revolute chain only; '
                              f'{self.robot.name} has a prismatic joint')
        structure = self._structure
        if structure != getattr(self, '_robust_structure', None):
            self._robust_structure, self._robust, self._rated = structure, None, None
            self._robust_joint, self._robust_bound = None, False

    def set_latency(self, latency_s: float, joint_drift=None) -> None:
        """The latency bound (s) of the next ticks' commands, instead of config.uncertainty.latency_s."""
        if isinstance(latency_s, bool) or not isinstance(latency_s, (int, float)) \
                or not (0.0 <= latency_s < HISTORY * self.config.dt):
            raise ConfigError(f'latency_s: must be a number in [0, {HISTORY} dt), got {latency_s!r}')
        super().set_latency(latency_s, joint_drift)
        self._latency = float(latency_s)

    def record_stop(self) -> None:
        """This tick the robot was commanded zero instead (a supervisor stopped it): the prediction of
        the pending motion counts a zero command, not the last one this controller returned."""
        super().record_stop()
        self._history.append(np.zeros(self._width()))
        del self._history[:-HISTORY]

    def _width(self) -> int:
        """The length of a remembered command: the twist (camera space) or q̇ (joint space)."""
        return self.robot.n if self._joint_space else 6

    def pending_displacement(self) -> np.ndarray:
        """D: ∫ command dt of the commands already issued that act during the next latency_s (the twist's
        (6,) in camera space, q̇'s (n,) in joint space)."""
        D = np.zeros(self._width())
        for command, seconds in self._pending_pieces():
            D += seconds * command
        return D

    def _pending_pieces(self):
        """(command, seconds) of the commands already issued that act during the next latency_s, in order."""
        k = len(self._history)
        pieces = delay_pieces(k, self._latency, self.config.dt, 0.0, self._latency)
        return [(self._history[j], seconds) for j, seconds in pieces if 0 <= j < k]

    def _nominal_model(self) -> bool:
        return self._uncertainty.model_free and self._latency <= 0.0

    def _pending_motion(self):
        """T_now_start: the exact motion of the pending commands (core.visibility starts from it)."""
        pieces = self._pending_pieces()
        if not pieces:
            return None
        T = np.eye(4)
        for twist, seconds in pieces:
            T = T @ se3_exp(twist * seconds)
        return T

    def _pending_joints(self):
        """Joint space: the joints' pending displacement D (the window starts at q + D); None without
        latency."""
        return self.pending_displacement() if self._latency > 0.0 else None

    def _worst_case(self):
        """ν + R |D + x t|: the model error the robust (3.22) covers along the motion of a command (x its
        free twist axes, or q̇; None: the pending motion's alone), ν the noise (None when this tick is
        nominal; R is the radius of this tick's first solve)."""
        if self._hull is None:
            return None
        R, D, noise, _ = self._hull
        free = None if self._joint_space else self._free

        def worst(command, times):
            if command is None:
                return noise + np.broadcast_to(np.abs(D) @ R.T, (len(times), R.shape[0]))
            x = np.asarray(command, dtype=float)
            x = x if free is None else x[free]
            return noise + np.abs(D[None, :] + times[:, None] * x[None, :]) @ R.T
        return worst

    def _bounds_spread(self):
        """(hi, lo) px: how much further inside (3.22) a latency shorter than the bound may need (None)."""
        return None if self._hull is None else self._hull[3]

    def _model_terms(self, features, depths, G, T, B=None):
        """(L̂, R, G_R, D, ν) of this tick's robust rows for the command map T (6 x m: the free axes, or J):
        the hull of the true L, the pixel and pose radii of the map from the command to the true motion
        (core.uncertainty), the pending displacement at the latency bound in the command's coordinates,
        and ν: the noise, or (2, 2n) for (3.22)'s upper and lower bounds with what any shorter latency
        leaves pending added (`latency_spread`)."""
        u = self._uncertainty
        L, R_L = interaction_bounds(self.camera, features, depths, u)
        K_r = twist_map_radius(T, B, u)
        R = command_radius(L, R_L, T, K_r)
        GR = part_radius(G, K_r) if K_r.any() else None
        D, spread = self._latency_spread(L, T, R)
        noise = u.noise_px if spread is None else u.noise_px + spread
        if self._hull is None:
            self._hull = (R, D, u.noise_px, spread)
        return L, R, GR, D, noise

    def _latency_spread(self, L: np.ndarray, T: np.ndarray, R: np.ndarray):
        """(D, spread): the pending displacement at the latency bound in the command's coordinates, and
        (2, 2n) px, over every latency ℓ from 0 up to the bound, the most P (D(ℓ) - D) + R |D(ℓ) - D| passes
        D's prediction up and down, P = L T (first order, exact on D(ℓ)'s path; None when it never
        differs)."""
        D, deviations = pending_range(self._history, self._latency, self.config.dt, self._width())
        if not self._joint_space:
            D, deviations = D[self._free], deviations[:, self._free]
        if not deviations.any():
            return D, None
        moved, worst = deviations @ (L @ T).T, np.abs(deviations) @ R.T
        return D, np.vstack((np.maximum((moved + worst).max(axis=0), 0.0),
                             np.maximum((worst - moved).max(axis=0), 0.0)))

    def compute(self, m):
        self._rate = self._relaxed = self._hull = None
        out = super().compute(m)
        command = out.joint_velocities if self._joint_space else out.twist
        self._history.append(np.asarray(command, dtype=float).copy())
        del self._history[:-HISTORY]
        if out.status == 'ok' and self._rate is not None:
            base = None if self.base_twist is None else self.error_cone_ratio(m, self.base_twist)
            self._rate = scaled_rate(self._rate, self._kappa, 1.0 if base is None else base)
            out.reduced_rate = self._rate > self.config.error_reduction_rate
            out.achieved_rate = self._rate
            notes = [f'reduced rate: lambda {self._rate:.6g} (the configured '
                     f'{self.config.error_reduction_rate:g} is not feasible inside the limits)'] \
                if out.reduced_rate else []
            if self._relaxed:
                notes.append(f'visibility relaxed on {self._relaxed} coordinate(s) already outside '
                             'the bounds in the worst case: they may not move further out')
            out.reason = '; '.join(notes + [self.scaled_note()] * (self._kappa < 1.0))
        return out

    def _solve_tick(self, features, depths, e_c, e_s, G, L, s, sigma, degenerate):
        config = self.config
        lam = config.error_reduction_rate
        robust = not self._nominal_model()
        if not robust:
            try:
                twist, iterations = super()._solve_tick(features, depths, e_c, e_s, G, L, s, sigma,
                                                        degenerate)
                self._rate = lam
                return twist, iterations
            except ControlFailure as exc:
                if exc.status != 'infeasible':
                    raise
            R, GR, D, noise = np.zeros((L.shape[0], len(self._free))), None, np.zeros(len(self._free)), 0.0
        else:
            selection = np.eye(6)[:, self._free]
            L_nominal, (L, R, GR, D, noise) = L, self._model_terms(features, depths, G, selection)
        delayed = self._latency > 0.0
        if self._robust is None or self._robust.structure.delayed != delayed:
            structure = Structure(len(features), len(self._free), tuple(self._free.tolist()),
                                  config.image_bounds, self._camera_rows, rate=True, robust=True,
                                  delayed=delayed, rate_epsilon=REDUCED_RATE_EPSILON)
            self._robust = ConeProgram(structure, 'robust SOCO')
        tick = Tick(e_c, e_s, G, L, s, sigma, degenerate, config.dt, lam, self._weight, self.alpha, R=R,
                    D=D, noise_px=noise, twist_bounds=self._camera_bounds, tighten=self._tighten, GR=GR)
        iterations = 0
        if robust:
            if self._nominal_wait:
                self._nominal_wait -= 1
            elif not self._robust_bound:
                twist, iterations = self._stretched_nominal(features, depths, L_nominal, tick)
                if twist is not None:
                    self._rate, self._relaxed = lam, 0
                    return twist, iterations
                self._nominal_wait = NOMINAL_RETRY
            try:
                twist, more = self._robust_solve(tick)
                self._rate, self._relaxed = lam, tick.relaxed
                self._robust_bound = self._robust.min_slack('visibility', 'velocity_box') < ACTIVE_SLACK
                return twist, iterations + more
            except ControlFailure as exc:
                if exc.status != 'infeasible':
                    raise
        return self._reduced(self._robust_solve, self._robust, tick, iterations)

    def _reduced(self, solve, program: ConeProgram, tick: Tick, iterations: int, failure=None):
        """(command, iterations) of a `rate` program's reduced phase (λ + ρ, the fastest feasible decrease),
        solve(tick) -> (command, iterations) on `program`; 'infeasible' (or `failure`, why λ itself failed)
        when not even no decrease is feasible."""
        tick.reduced = True
        try:
            command, more = solve(tick)
        except ControlFailure as exc:
            if exc.status == 'infeasible' and failure is not None:
                raise failure from None
            raise
        self._rate, self._relaxed = tick.lam + max(0.0, program.value('rho')), tick.relaxed
        if self._rate >= 1.0 - NO_DECREASE:
            raise failure or ControlFailure('infeasible', f'no feasible decrease (lambda {self._rate:.6g} '
                                            '>= 1) inside the velocity and visibility limits')
        return command, iterations + more

    def _robust_solve(self, tick: Tick):
        """(twist6, iterations) of the robust program on a tick."""
        x, iterations = self._robust.solve(tick)
        twist = [0.0] * 6
        for j, v in zip(self._free.tolist(), x):
            twist[j] = v
        return twist, iterations

    def _joint_velocity(self, features, depths, pose, q, J, sv, lower, upper):
        """Joint space: nominal SOCO's tick (core.soco) when the model is exact and there is no latency,
        else the robust program on q̇ (`_robust_joint_velocity`); when λ cannot be met inside the joint
        box, the camera velocity rows and (3.22) ('infeasible', 'joint_limit'), the fastest feasible
        decrease inside all of them."""
        self._rate = self.config.error_reduction_rate
        data = self._tick_data(features, depths, pose)
        if data is None:
            return [0.0] * self.robot.n, 0
        if not self._nominal_model():
            return self._robust_joint_velocity(features, depths, data, J, sv, lower, upper)
        try:
            return self._nominal_joint_velocity(len(features), data, J, sv, lower, upper)
        except ControlFailure as exc:
            if exc.status not in ('infeasible', 'joint_limit'):
                raise
            failure = exc
        if self._rated is None:
            self._rated = self._joint_program(len(features), boxed=True, rate=True)
        tick = self._joint_tick(data, J, sv, lower, upper)
        return self._reduced(self._rated.solve, self._rated, tick, 0, failure)

    def _robust_joint_velocity(self, features, depths, data, J, sv, lower, upper):
        """(q̇, iterations): the robust boxed program on q̇ (the uncertainty bounds, the hand-eye and joint
        errors, the latency bound) for a tick's `_tick_data`, its reduced phase when λ is infeasible."""
        u = self._uncertainty
        B = jacobian_radius(joint_reach(self.robot), u) if u.joint_rad else None
        L, R, GR, D, noise = self._model_terms(features, depths, data[2], J, B)
        delayed = self._latency > 0.0
        if self._robust_joint is None or self._robust_joint.structure.delayed != delayed:
            self._robust_joint = ConeProgram(Structure(
                len(features), self.robot.n, None, self.config.image_bounds, tuple(self._twist_rows.tolist()),
                joint_box=True, rate=True, robust=True, delayed=delayed, rate_epsilon=JOINT_RATE_EPSILON),
                'robust SOCO')
        tick = self._joint_tick(data[:3] + (L,) + data[4:], J, sv, lower, upper, R=R, D=D, noise_px=noise,
                                GR=GR)
        qdot, iterations = self._stretched_joint(len(features), data, J, sv, lower, upper, tick)
        if qdot is not None:
            return qdot, iterations
        try:
            qdot, more = self._robust_joint.solve(tick)
            self._relaxed = tick.relaxed
            return qdot, iterations + more
        except ControlFailure as exc:
            if exc.status != 'infeasible':
                raise
            failure = self._joint_limit_failure(exc, lower, upper) or exc
        return self._reduced(self._robust_joint.solve, self._robust_joint, tick, iterations, failure)

    def _stretched_nominal(self, features, depths, L_nominal, tick):
        """(twist, iterations) of nominal SOCO's direction stretched to the robust (3.17), when it meets
        every robust row (module docstring); (None, iterations spent) when it does not."""
        try:
            twist, iterations = super()._solve_tick(features, depths, tick.e_c, tick.e_s, tick.G, L_nominal,
                                                    tick.s, tick.sigma, tick.degenerate)
        except ControlFailure:   # infeasible or unsolved under the nominal model: the robust program decides
            return None, 0
        twist = np.asarray(twist)
        kappa = _stretch(tick, twist * tick.dt, twist[self._free] * tick.dt)
        if kappa is None or not admits(self._robust.structure, tick.L[:, self._free],
                                       tick.D + kappa * tick.dt * twist[self._free], tick):
            return None, iterations
        rows = list(self._robust.structure.twist_rows)
        v = kappa * twist[rows]
        if rows and not np.all(np.concatenate((v, -v)) <= tick.twist_bounds):
            return None, iterations
        return (kappa * twist).tolist(), iterations

    def _stretched_joint(self, n_points: int, data, J, sv, lower, upper, tick):
        """(q̇, iterations) of nominal joint-space SOCO's q̇ stretched to the robust (3.17), when it meets
        every robust row, the joint box and the camera velocity box; (None, iterations spent) if not."""
        try:
            qdot, iterations = self._nominal_joint_velocity(n_points, data, J, sv, lower, upper)
        except ControlFailure:
            return None, 0
        qdot = np.asarray(qdot, dtype=float)
        kappa = _stretch(tick, tick.dt * (J @ qdot), tick.dt * qdot)
        if kappa is None:
            return None, iterations
        qdot = kappa * qdot
        if not (admits(self._robust_joint.structure, tick.L @ J, tick.D + tick.dt * qdot, tick)
                and inside_box(qdot.tolist(), lower, upper)
                and (not self._twist_rows.size or inside_box((J @ qdot).tolist(), *self._box))):
            return None, iterations
        return qdot.tolist(), iterations


def _stretch(tick: Tick, d: np.ndarray, d_x: np.ndarray):
    """κ of `stretch_to_robust_cone` for a command whose twist displacement is d and whose displacement in
    its own coordinates is d_x (None when no κ ≥ 1 meets the robust (3.17))."""
    w, d_x = tick.w, np.abs(d_x)
    worst = w * (tick.R @ d_x) if tick.GR is None else np.concatenate((tick.GR @ d_x, w * (tick.R @ d_x)))
    return stretch_to_robust_cone(np.concatenate((tick.e_c, w * tick.e_s)),
                                  np.concatenate((tick.G @ d, w * (tick.L @ d))),
                                  float(np.linalg.norm(worst)), tick.lam * tick.sigma)
