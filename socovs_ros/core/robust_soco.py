"""Robust SOCO (issue #9): eqs. (3.16)-(3.23) held for every error within `core.uncertainty.Uncertainty`.

One tick solves, for x (the twist is v = T x, T the 6 x m twist map: the free axes, or later J(q)),
with d = Δt T x the displacement this command causes and D the displacement of the commands still
pending when it starts (the latency model of core.uncertainty.delay_pieces), one cone program:

    min  α τ_c + τ_s                                                                   (3.16)
    s.t. ‖[e_c + G d ; w (e_s + L̂ d)]‖ + w t_r ≤ (λ + ρ) σ                             (3.17) robust
         ‖R y_e‖ ≤ t_r,  -y_e ≤ d ≤ y_e                         (the worst L error in (3.17))
         ‖A_{e_c} G d‖ ≤ τ_c,   ‖A_{e_s} L̂ d‖ ≤ τ_s                                     (3.20), (3.21)
         L̂_i (D + d) + R_i y ≤ s_hi,i - s_i - noise_px                                (3.22) robust
         -L̂_i (D + d) + R_i y ≤ s_i - s_lo,i - noise_px,  -y ≤ D + d ≤ y
         v_lo ≤ T x ≤ v_hi                                                             (3.23)
         0 ≤ ρ ≤ 1 - λ

L̂ ± R is the interval hull of the true pixel interaction matrix (core.uncertainty.interaction_bounds):
a row with interval entries gives, for a displacement δ, L_true,i δ ≤ L̂_i δ + R_i |δ| exactly over the
box, hence the ℓ1 terms R_i y with y ≥ |D + d|; in (3.17) ‖(L_true - L̂) d‖ ≤ ‖R |d|‖ ≤ ‖R y_e‖ gives
the second-order cone (without latency D = 0 and y_e is y). Bounding |d| by y + |D| instead would
make (3.17) depend on the previous command and, measured, makes the loop chatter. The derivations and the
bound each constraint guarantees are in docs/robustness.md.

The nominal direction first: each tick starts with nominal SOCO's own program (core.soco, on the believed
L), whose displacement d_n is optimal for (3.16) under the nominal (3.17). The robust (3.17) for κ d_n,
‖E + κ a‖ + κ b ≤ λσ with a = [G d_n; w L̂ d_n] and b = w ‖R |d_n|‖, is a scalar quadratic in κ
(`stretch_to_robust_cone`): the smallest κ ≥ 1 that meets it takes the same direction further, until the
worst-case error decreases at λ. When κ d_n also passes the robust (3.22) (with D) and (3.23), exactly
as the program states them (`RobustSocoProblem.admits`), it is the tick's command: every robust
constraint holds for it, and it keeps nominal SOCO's path (the direction field is the same; only the
step is longer). Otherwise the robust program below is solved. The nominal direction is not tried
while the last robust solution has a visibility or velocity row active (the border, the limits), nor
for NOMINAL_RETRY ticks after it last failed: each try costs a nominal solve. The choice only costs
or saves time: the command always meets every robust row.

Two phases per tick of the program: ρ is held at 0 (its column is 0 in (3.17)); when that is
infeasible, the same program with ρ in (3.17) and the objective ρ + ε(α τ_c + τ_s) gives the fastest
decrease feasible inside the limits (velocity, visibility): the tick is 'ok' with `reduced_rate` and the
achieved λ + ρ. When even ρ = 1 - λ (no decrease) is infeasible, or Clarabel fails, the tick is
'infeasible' / 'solver_failed'. The visibility rows are in both phases: no fallback drops them. Nominal
SOCO (no uncertainty, no latency) runs core.soco's program and only its 'infeasible' ticks come here,
with R = 0 and D = 0.

Scaling as in core.soco: every right-hand side over σ = ‖[e_c; w e_s]‖, the twist multiplied back; the
scaled visibility bounds capped at VISIBILITY_CAP/w + (|L̂| + R)|D|/σ and the velocity bounds at
VELOCITY_CAP/Δt, bounds the cone (3.17) already implies (so the feasible set is unchanged).
"""
import math

import clarabel
import numpy as np
from scipy import sparse
from scipy.linalg.lapack import dgeqrf

from socovs_ros.core.controllers import ControlFailure
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.soco import VELOCITY_CAP, VISIBILITY_CAP, SocoController, clarabel_settings
from socovs_ros.core.uncertainty import Uncertainty, delay_pieces, interaction_bounds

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

_INFEASIBLE = {clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible}


def _r_factor(M: np.ndarray, rows: int, overwrite: bool = False) -> np.ndarray:
    """The first `rows` rows (at most M's) of R in M = Q R (LAPACK dgeqrf; `overwrite`: M is a Fortran
    work buffer, factorised in place): ‖R z‖ = ‖M z‖ when rows covers M's columns."""
    return np.triu(dgeqrf(M, overwrite_a=overwrite)[0][:rows])


class RobustSocoProblem:
    """The robust cone program for one structure (points, T, finite limits, bounds) on a fixed pattern.

    Variables [x (m), τ_c, τ_s, y (6), t_r, ρ] and, when `delayed` (latency > 0, D ≠ 0), y_e (6) with
    ±d ≤ y_e for the L-error cone; without latency y ≥ |d| serves both. Rows (s = b - A x ∈ K) in the
    order of the module docstring: SOC (3.17) 1+(m+1), SOC (3.20) 1+6, SOC (3.21) 1+min(2n, m),
    SOC ‖R y_e‖ ≤ t_r 1+min(2n, 6), then nonnegative: ±(D + d) ≤ y, [±d ≤ y_e], (3.22) upper and lower,
    (3.23), ρ ≥ 0, ρ ≤ 1 - λ (the cones QR-compressed as in core.soco). Everything is over σ.
    A is filled dense (the blocks that depend only on T and Δt once, the rest per tick) and handed to
    Clarabel on the pattern of a generic tick (structural zeros dropped, e.g. the masked axes of a
    selection T), so that the persistent solver is updated in place.
    """

    def __init__(self, n_points: int, T: np.ndarray, v_lower: np.ndarray, v_upper: np.ndarray,
                 image_bounds=None, delayed: bool = False):
        self.n, self.T, self.delayed = n_points, np.array(T, dtype=float), delayed
        self.m = m = self.T.shape[1]
        k2 = 2 * n_points
        self.X, self.TC, self.TS, self.Y, self.TR, self.RHO = slice(0, m), m, m + 1, slice(m + 2, m + 8), \
            m + 8, m + 9
        self.YE = slice(m + 10, m + 16) if delayed else self.Y
        cols = m + (16 if delayed else 10)
        self.visibility = image_bounds is not None
        if self.visibility:
            u_min, v_min, u_max, v_max = image_bounds
            self.s_lo = np.tile([float(u_min), float(v_min)], n_points)
            self.s_hi = np.tile([float(u_max), float(v_max)], n_points)
        self.bounded = np.flatnonzero(np.any(self.T != 0.0, axis=1) & np.isfinite(v_upper))
        self.v_hi = np.asarray(v_upper, float)[self.bounded]
        self.v_lo = np.asarray(v_lower, float)[self.bounded]
        # each cone's vector part QR-compressed to r rows (as in core.soco)
        self.r1, self.r3, self.r4 = m + 1, min(k2, m), min(k2, 6)
        self.c1, self.c2 = 0, 2 + m
        self.c3 = self.c2 + 7
        self.c4 = self.c3 + 1 + self.r3
        self.nn = self.y = self.c4 + 1 + self.r4
        self.ye = self.y + 12
        self.vis = self.ye + (12 if delayed else 0)
        self.vel = self.vis + (2 * k2 if self.visibility else 0)
        self.rho = self.vel + 2 * len(self.bounded)
        rows = self.rho + 2
        self.shape = (rows, cols)
        self.cones = [clarabel.SecondOrderConeT(1 + self.r1), clarabel.SecondOrderConeT(7),
                      clarabel.SecondOrderConeT(1 + self.r3), clarabel.SecondOrderConeT(1 + self.r4),
                      clarabel.NonnegativeConeT(rows - self.nn)]
        self.A = np.zeros(self.shape, order='F')
        self.M1 = np.zeros((6 + k2, m + 1), order='F')   # [E/σ  J] of (3.17)
        self.M3 = np.zeros((k2, m + 1), order='F')       # [e_s  L̂ H] of (3.21)
        self.b = np.zeros(rows)
        self.q = np.zeros(cols)
        A, eye, nb = self.A, np.eye(6), len(self.bounded)
        A[self.c2, self.TC] = A[self.c3, self.TS] = A[self.c4, self.TR] = -1.0
        A[self.y:self.y + 6, self.Y] = A[self.y + 6:self.y + 12, self.Y] = -eye
        if delayed:
            A[self.ye:self.ye + 6, self.YE] = A[self.ye + 6:self.ye + 12, self.YE] = -eye
        A[self.vel:self.vel + nb, self.X] = self.T[self.bounded]
        A[self.vel + nb:self.vel + 2 * nb, self.X] = -self.T[self.bounded]
        A[self.rho, self.RHO], A[self.rho + 1, self.RHO] = -1.0, 1.0
        self.dt = None
        # the pattern: a generic tick in the reduced-rate phase
        rng = np.random.default_rng(0)
        self.fill(rng.normal(size=6), rng.normal(size=k2), rng.normal(size=(6, 6)), rng.normal(size=(k2, 6)),
                  rng.uniform(1, 2, size=(k2, 6)), rng.normal(size=k2), rng.normal(size=6), 1.0,
                  (False, False), 0.1, 0.5, 0.5, 1.0, 0.0, True)
        pattern = self.A != 0.0
        self.index = np.flatnonzero(pattern.ravel(order='F'))
        csc = sparse.csc_matrix(pattern.astype(float))
        self.indices, self.indptr = csc.indices.astype(np.int64), csc.indptr.astype(np.int64)
        self.P = sparse.csc_matrix((cols, cols))
        self.settings = clarabel_settings()
        self.solver = None
        self.fresh_solves = 0

    def fill(self, e_c, e_s, G, L, R, s, D, sigma, degenerate, dt, lam, w, alpha, noise_px, reduced) -> None:
        """A, b, q of one tick (see the class docstring); `reduced`: ρ enters (3.17), objective ρ + ε(...)."""
        A, b, q = self.A, self.b, self.q
        X, k2, y = self.X, 2 * self.n, self.y
        if dt != self.dt:
            self.dt, self.H = dt, self.T * dt
            A[y:y + 6, X], A[y + 6:y + 12, X] = self.H, -self.H
            if self.delayed:
                A[self.ye:self.ye + 6, X], A[self.ye + 6:self.ye + 12, X] = self.H, -self.H
        GH, LH = G @ self.H, L @ self.H
        inv = 1.0 / sigma
        # (3.17): [λ + ρ - w t_r ; R1 [1; x]],  [E/σ  J] = Q1 R1
        c1, c4 = self.c1, self.c4
        A[c1, self.TR] = w
        A[c1, self.RHO] = -1.0 if reduced else 0.0
        b[c1] = lam
        M1 = self.M1
        M1[:6, 0], M1[:6, 1:] = e_c * inv, GH
        M1[6:, 0], M1[6:, 1:] = w * (e_s * inv), w * LH
        R1 = _r_factor(M1, self.r1, overwrite=True)
        b[c1 + 1:c1 + 2 + self.m], A[c1 + 1:c1 + 2 + self.m, X] = R1[:, 0], -R1[:, 1:]
        # (3.20): the distance to the line through e_c (A_u = I when u ≈ 0)
        A[self.c2 + 1:self.c2 + 7, X] = -GH if degenerate[0] else np.outer(e_c, (e_c @ GH) / (e_c @ e_c)) - GH
        # (3.21): ‖A_{e_s} L̂ d‖ = ‖R[1:, 1:] x‖ with [e_s  L̂ H] = Q R (R of L̂ H when e_s ≈ 0)
        if degenerate[1]:
            R3 = _r_factor(LH, self.r3)
        else:
            self.M3[:, 0], self.M3[:, 1:] = e_s, LH
            R3 = _r_factor(self.M3, self.r3 + 1, overwrite=True)[1:, 1:]
        c3 = self.c3 + 1
        A[c3:c3 + len(R3), X] = -R3
        A[c3 + len(R3):c3 + self.r3, X] = 0.0         # rows R lacks
        # ‖R y_e‖ = ‖R4 y_e‖ ≤ t_r (R = Q4 R4), and ±(D/σ + d) ≤ y
        D_bar = D * inv
        abs_D = np.abs(D_bar)
        A[c4 + 1:c4 + 1 + self.r4, self.YE] = -_r_factor(R, self.r4)
        b[y:y + 6], b[y + 6:y + 12] = -D_bar, D_bar
        self.relaxed = 0
        if self.visibility:
            vis = self.vis
            LD = L @ D
            slack_hi, slack_lo = self.visibility_slack(s, noise_px)
            hi, lo = (slack_hi - LD) * inv, (slack_lo + LD) * inv
            self.relaxed = int(np.count_nonzero(hi < 0.0) + np.count_nonzero(lo < 0.0))
            cap = VISIBILITY_CAP / w + (np.abs(L) + R) @ abs_D
            A[vis:vis + k2, X], A[vis:vis + k2, self.Y] = LH, R
            A[vis + k2:vis + 2 * k2, X], A[vis + k2:vis + 2 * k2, self.Y] = -LH, R
            b[vis:vis + k2] = np.minimum(np.maximum(hi, 0.0), cap)
            b[vis + k2:vis + 2 * k2] = np.minimum(np.maximum(lo, 0.0), cap)
        nb, vel = len(self.bounded), self.vel
        if nb:
            cap = VELOCITY_CAP / dt
            b[vel:vel + nb] = np.minimum(self.v_hi * inv, cap)
            b[vel + nb:vel + 2 * nb] = np.minimum(-self.v_lo * inv, cap)
        b[self.rho + 1] = 1.0 - lam
        scale = REDUCED_RATE_EPSILON if reduced else 1.0
        q[self.TC], q[self.TS] = scale * alpha, scale
        q[self.RHO] = 1.0 if reduced else 0.0

    def solve(self, *tick, reduced: bool):
        """(twist per unit σ (6,), iterations, ρ) of one tick; ControlFailure when Clarabel cannot solve it.

        `tick` is fill's arguments but `reduced`.
        """
        self.fill(*tick, reduced)
        data = self.A.ravel(order='F')[self.index]
        try:
            if self.solver is None:
                solution = self._fresh(data)
            else:
                self.solver.update(A=data.tolist(), b=self.b.tolist(), q=self.q.tolist())
                solution = self.solver.solve()
                if solution.status != clarabel.SolverStatus.Solved:
                    solution = self._fresh(data)
        except Exception as exc:  # whatever the binding raises, compute() must not
            self.solver = None
            raise ControlFailure('solver_failed', f'Clarabel raised {type(exc).__name__}: {exc}') from exc
        if solution.status in _INFEASIBLE:
            raise ControlFailure('infeasible', f'robust SOCO infeasible (Clarabel: {solution.status})')
        if solution.status != clarabel.SolverStatus.Solved:
            raise ControlFailure('solver_failed',
                                 f'Clarabel did not solve the robust SOCO tick: {solution.status}')
        x = np.asarray(solution.x)
        self.bound_active = bool(np.min(solution.s[self.vis:self.rho], initial=np.inf) < ACTIVE_SLACK)
        return self.T @ x[self.X], solution.iterations, max(0.0, float(x[self.RHO]))

    def visibility_slack(self, s, noise_px):
        """(s_hi - ν - s, s - ν - s_lo): the room each measured coordinate has, ν px of noise off, in the
        robust (3.22)."""
        return self.s_hi - noise_px - s, s - noise_px - self.s_lo

    def admits(self, twist, delta, L, R, s, noise_px) -> bool:
        """Whether a twist and the displacement δ = D + d it ends at meet the robust (3.22) and (3.23)
        exactly as the program states them, unscaled (no coordinate may be outside in the worst case)."""
        if self.visibility:
            slack_hi, slack_lo = self.visibility_slack(s, noise_px)
            if slack_hi.min() < 0.0 or slack_lo.min() < 0.0:
                return False
            moved, worst = L @ delta, R @ np.abs(delta)
            if np.any(moved + worst > slack_hi) or np.any(worst - moved > slack_lo):
                return False
        twist = np.asarray(twist)[self.bounded]
        return bool(np.all(twist <= self.v_hi) and np.all(twist >= self.v_lo))

    def _fresh(self, data):
        self.fresh_solves += 1
        A = sparse.csc_matrix((data, self.indices, self.indptr), shape=self.shape)
        self.solver = clarabel.DefaultSolver(self.P, self.q.copy(), A, self.b.copy(), self.cones,
                                             self.settings)
        return self.solver.solve()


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

    The node's API: `set_latency(seconds)` per tick (e.g. the measured feature age plus the command's
    delay); every `compute()` remembers the twist it returned, the commands still pending over the
    latency (core.uncertainty.delay_pieces, each assumed to act Δt). The output says `reduced_rate`
    and `achieved_rate` (λ + ρ), and names relaxed visibility rows in `reason`.
    """

    def reset(self) -> None:
        super().reset()
        self._history = []
        self._rated = None                # joint space: the boxed program with λ + ρ
        self._robust_bound = False        # the last robust solution had a (3.22)/(3.23) row active
        self._nominal_wait = 0            # ticks before the nominal direction is tried again

    def _apply_config(self) -> None:
        super()._apply_config()
        self._uncertainty = self.config.uncertainty or Uncertainty()
        self._latency = self._uncertainty.latency_s
        structure = self._structure
        if structure != getattr(self, '_robust_structure', None):
            self._robust_structure, self._robust, self._rated = structure, None, None
            self._robust_bound = False

    def set_latency(self, latency_s: float) -> None:
        """The latency (s) of the next ticks' commands, instead of config.uncertainty.latency_s."""
        if isinstance(latency_s, bool) or not isinstance(latency_s, (int, float)) \
                or not (0.0 <= latency_s < HISTORY * self.config.dt):
            raise ConfigError(f'latency_s: must be a number in [0, {HISTORY} dt), got {latency_s!r}')
        self._latency = float(latency_s)

    def record_stop(self) -> None:
        """This tick the robot was commanded zero instead (a supervisor stopped it): the prediction of
        the pending motion counts a zero command, not the last twist this controller returned."""
        self._history.append(np.zeros(6))
        del self._history[:-HISTORY]

    def pending_displacement(self) -> np.ndarray:
        """D: ∫ twist dt of the commands already issued that act during the next latency_s (6,)."""
        k, D = len(self._history), np.zeros(6)
        for j, seconds in delay_pieces(k, self._latency, self.config.dt, 0.0, self._latency):
            if 0 <= j < k:
                D += seconds * self._history[j]
        return D

    def compute(self, m):
        self._rate = self._relaxed = None
        out = super().compute(m)
        self._history.append(np.asarray(out.twist, dtype=float).copy())
        del self._history[:-HISTORY]
        if out.status == 'ok' and self._rate is not None:
            out.reduced_rate = self._rate > self.config.error_reduction_rate
            out.achieved_rate = self._rate
            notes = [f'reduced rate: lambda {self._rate:.6g} (the configured '
                     f'{self.config.error_reduction_rate:g} is not feasible inside the limits)'] \
                if out.reduced_rate else []
            if self._relaxed:
                notes.append(f'visibility relaxed on {self._relaxed} coordinate(s) already outside '
                             'the bounds in the worst case: they may not move further out')
            out.reason = '; '.join(notes)
        return out

    def _solve_tick(self, features, depths, e_c, e_s, G, L, s, sigma, degenerate):
        config, u = self.config, self._uncertainty
        lam = config.error_reduction_rate
        robust = not u.model_free or self._latency > 0.0
        if not robust:
            try:
                twist, iterations = super()._solve_tick(features, depths, e_c, e_s, G, L, s, sigma,
                                                        degenerate)
                self._rate = lam
                return twist, iterations
            except ControlFailure as exc:
                if exc.status != 'infeasible':
                    raise
            R = np.zeros_like(L)
        else:
            L_nominal, (L, R) = L, interaction_bounds(self.camera, features, depths, u)
        delayed = self._latency > 0.0
        if self._robust is None or self._robust.delayed != delayed:
            self._robust = RobustSocoProblem(len(features), np.eye(6)[:, self._free], self._v_lower,
                                             self._v_upper, config.image_bounds, delayed)
        tick = (e_c, e_s, G, L, R, s, self.pending_displacement(), sigma, degenerate, config.dt, lam,
                self._weight, self.alpha, u.noise_px)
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
                twist, more, _ = self._robust.solve(*tick, reduced=False)
                self._rate, self._relaxed = lam, self._robust.relaxed
                self._robust_bound = self._robust.bound_active
                return (twist * sigma).tolist(), iterations + more
            except ControlFailure as exc:
                if exc.status != 'infeasible':
                    raise
        twist, more, rho = self._robust.solve(*tick, reduced=True)
        self._rate, self._relaxed = lam + rho, self._robust.relaxed
        if self._rate >= 1.0 - NO_DECREASE:
            raise ControlFailure('infeasible', f'no feasible decrease (lambda {self._rate:.6g} >= 1) inside '
                                 'the velocity and visibility limits')
        return (twist * sigma).tolist(), iterations + more

    def _joint_velocity(self, features, depths, pose, q, J, sv, lower, upper):
        """Joint space: nominal SOCO's tick (core.soco); when λ cannot be met inside the joint box, the
        camera velocity rows and (3.22) ('infeasible', 'joint_limit'), the fastest feasible decrease
        inside all of them. The uncertainty bounds are not used in joint space."""
        self._rate = self.config.error_reduction_rate
        try:
            return super()._joint_velocity(features, depths, pose, q, J, sv, lower, upper)
        except ControlFailure as exc:
            if exc.status not in ('infeasible', 'joint_limit'):
                raise
            failure = exc
        if self._rated is None:
            self._rated = self._boxed_problem(len(features), rate_variable=True)
        try:
            qdot, iterations = self._solve_boxed(self._rated, features, depths, pose, J, sv, lower, upper)
        except ControlFailure as exc:
            if exc.status == 'infeasible':   # not even no decrease: the first failure says why
                raise failure from None
            raise
        if self._rated.rate >= 1.0 - NO_DECREASE:
            raise failure
        self._rate = self._rated.rate
        return qdot, iterations

    def _stretched_nominal(self, features, depths, L_nominal, tick):
        """(twist, iterations) of nominal SOCO's direction stretched to the robust (3.17), when it meets
        every robust row (module docstring); (None, iterations spent) when it does not."""
        e_c, e_s, G, L, R, s, D, sigma, degenerate, dt, lam, w, _, noise_px = tick
        try:
            twist, iterations = super()._solve_tick(features, depths, e_c, e_s, G, L_nominal, s, sigma,
                                                    degenerate)
        except ControlFailure:   # infeasible or unsolved under the nominal model: the robust program decides
            return None, 0
        twist = np.asarray(twist)
        d = twist * dt
        kappa = stretch_to_robust_cone(np.concatenate((e_c, w * e_s)), np.concatenate((G @ d, w * (L @ d))),
                                       w * float(np.linalg.norm(R @ np.abs(d))), lam * sigma)
        if kappa is None or not self._robust.admits(kappa * twist, D + kappa * d, L, R, s, noise_px):
            return None, iterations
        return (kappa * twist).tolist(), iterations
