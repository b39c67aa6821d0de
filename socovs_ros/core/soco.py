"""SOCO visual servoing (Nematollahi, Vakanski, Janabi-Sharifi; eqs. 3.16-3.23) on Clarabel.

One tick solves, for the twist v (the unmasked axes only) and two epigraph scalars τ_c, τ_s,

    min  α τ_c + τ_s                                                              (3.16)
    s.t. ‖[e_c + G v Δt ; w (e_s + L v Δt)]‖ ≤ λ ‖[e_c ; w e_s]‖                  (3.17)-(3.19)
         ‖A_{e_c} (e_c + G v Δt)‖ ≤ τ_c                                           (3.20)
         ‖A_{e_s} (e_s + L v Δt)‖ ≤ τ_s                                           (3.21)
         s_lo ≤ s + L v Δt ≤ s_hi            (config.image_bounds, pixels)        (3.22)
         v_lo ≤ v ≤ v_hi                     (config.velocity_box())              (3.23)

with the next-state variables e(t_{k+1}) of (3.18)-(3.19) substituted out (8 variables instead of 22).
e_c = P - P* (eq. 2.4, angles wrapped) and G = G_c (eq. 2.9) come from core.pose; e_s = s - s* is in
pixels and L is the pixel interaction matrix of config.depth_mode. A_u = I - uuᵀ/uᵀu.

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
- Speed: one persistent Clarabel solver per problem structure (number of points, free axes, finite
  velocity limits, visibility on/off; rebuilt by set_goal, reset and update_config), updated in place
  with `update(A=..., b=...)` on a fixed CSC pattern that keeps explicit zeros, each cone QR-compressed
  (see SocoProblem). If a persistent solve does not reach 'Solved', the tick is retried once on a fresh
  solver (equilibrated on the current data) before it is reported as failed.
- Status: Clarabel 'Solved' gives 'ok'; (almost) primal infeasible gives 'infeasible' (λ cannot be met
  inside the boxes, e.g. at the noise floor or under tight velocity limits); anything else 'solver_failed'.
"""
import math
from typing import Optional

import clarabel
import numpy as np
from scipy import sparse
from scipy.linalg.lapack import dgeqrf

from socovs_ros.core.controllers import BadInput, ControlFailure, VisualServoController, inside_box
from socovs_ros.core.errors import SingularOrientationError
from socovs_ros.core.interaction import servo_interaction_matrix
from socovs_ros.core.pose import pose_error, pose_jacobian, pose_vector
from socovs_ros.core.servo import ServoMeasurement

#: ‖[e_c; w e_s]‖ below this is "at the goal": zero twist, status 'ok'.
CONVERGED_NORM = 1e-12
#: ‖u‖ at or below this makes A_u = I (see the module docstring).
DEGENERATE_NORM = 1e-12
#: Clarabel's feasibility and duality-gap tolerances (see clarabel_settings).
TOLERANCE = 1e-7
GAP_TOLERANCE = 1e-6
#: Joint space: a q̇ this close (rad/s) to its box bound counts as held by it (see SocoController)
BOX_SLACK = 1e-6
#: Joint space's fastest feasible decrease (`rate_variable`): the weight of α τ_c + τ_s against ρ. A 5-DOF
#: arm cannot keep the camera on its straight line, so τ_c stays large: with 1e-4 (the camera-space
#: weight of core.robust_soco) the A255 at its shoulder limit got λ 0.985 where 0.969 was feasible;
#: with 1e-6, 0.96895 (test_joint_space.py)
JOINT_RATE_EPSILON = 1e-6
#: Caps of the σ-scaled box bounds, times 1/w (visibility) and 1/Δt (velocity): twice what (3.17) implies.
VISIBILITY_CAP = 4.0
VELOCITY_CAP = 4.0 * math.sqrt(3.0)

_INFEASIBLE = {clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible}


def clarabel_settings() -> clarabel.DefaultSettings:
    """Settings of every SOCO solve: quiet, presolve off (needed for in-place updates).

    Equilibration and iterative refinement stay on (the default): Clarabel fails on this problem
    without them. The feasibility tolerance, which is what the tick's guarantees (the cone (3.17) and
    the boxes) hold to in the unit-error scaling, is TOLERANCE = 1e-7; the duality-gap tolerances are
    GAP_TOLERANCE = 1e-6: the optimum is degenerate (α τ_c + τ_s ≈ 0 with both cones at their apex), so
    a tighter gap only moves the twist within the near-optimal set, and Clarabel stalls just above
    1e-8. Measured on the robustness loops of bench/bench_controller.py (11 x 1,500 ticks, on to the
    noise floor), the tolerances changed by hand: all at 1e-8, 1,276 ticks 'solver_failed' even after
    the fresh-solver retry; all at 1e-7, none (12 retries), 7.2 iterations per tick on average; gap
    1e-6, none (9 retries), 6.6 iterations, the same worst cone excess (6e-8 relative); the closed
    loops of test_soco.py then give the same general-move paths to 5 digits (the 6 cm camera path of
    the 179° case within 2%).
    """
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.equilibrate_enable = True
    settings.iterative_refinement_enable = True
    settings.tol_feas = TOLERANCE
    settings.tol_gap_abs = settings.tol_gap_rel = GAP_TOLERANCE
    settings.max_iter = 100
    return settings


class SocoProblem:
    """The SOCO cone program for one structure, with a persistent Clarabel solver on a fixed pattern.

    Variables [x (m), τ_c, τ_s] with the twist v = T x: T is the 6 x m selection of the free axes
    (camera space; then x = v_free) or the camera Jacobian J(q) (joint space; x = q̇, m joints), so
    G and L below stand for G T and L T. Every cone ‖M v + c‖ ≤ t goes to Clarabel in QR-compressed
    form (LAPACK dgeqrf; R upper triangular, at most m + 1 rows): the same cone with fewer rows
    whatever the number of points. For the distance to the line through u, ‖A_u M v‖ = ‖R[1:, 1:] v‖
    with [u M] = Q R, so the projector is never formed and its null direction leaves no rounding
    residue. Rows (s = b - A x ∈ K), in this order:
      SOC 1+(m+1) (3.17): [λ ; R1 [1/σ; v]]  [E J] = Q1 R1,  E = [e_c; w e_s],  J = [G; w L]Δt
      SOC 1+r2    (3.20): [τ_c ; R2 v]      [e_c  G Δt] = Q R,  R2 = R[1:, 1:],   r2 = min(6, m)
      SOC 1+r3    (3.21): [τ_s ; R3 v]      [e_s  L Δt] = Q R,  R3 = R[1:, 1:],   r3 = min(2n, m)
      NN          (3.22): hi - s - L Δt v ≥ 0,  s - lo + L Δt v ≥ 0   (when image_bounds are set)
      NN          (3.23): hi_j - x_j ≥ 0,  x_j - lo_j ≥ 0   for the columns `bounded` (free axes with a
                  finite limit; in joint space every joint: its speed and position box of the tick)
      NN          (3.23) in joint space: hi_k - (T x)_k ≥ 0,  (T x)_k - lo_k ≥ 0  for the twist axes
                  `twist_rows` with a finite camera velocity limit (dense rows, ±T of the tick)
      NN          with `rate_variable` (joint space's fastest feasible decrease, see
                  core.robust_soco): a variable ρ, λ + ρ in (3.17), ρ ≥ 0, 1 - λ - ρ ≥ 0, and the
                  objective ρ + JOINT_RATE_EPSILON (α τ_c + τ_s)
    (R2, R3 get one more row when u ≈ 0 and A_u = I: R of M Δt itself; a row that R[1:, 1:] lacks is
    0.) The pattern of A (the upper triangles, the dense visibility rows, the ±1 of τ and of the
    velocity rows) depends only on the structure. Per tick, the matrices [e_c G Δt], [e_s L Δt],
    [E J] (the two stacked, w times the second) and ±L Δt are written into one flat work buffer and
    factorised there in place; A's values are one gather from it (`index`, one per case of u ≈ 0),
    handed to the solver by `update`.
    """

    def __init__(self, n_points: int, m: int, bounded, image_bounds=None, twist_rows=(), free=None,
                 x_bounds=None, rate_variable=False):
        """`free`: the selected twist axes (camera space, T implicit); `x_bounds`: [hi_j, -lo_j] of the
        `bounded` columns, interleaved, when they do not change per tick (camera space);
        `rate_variable`: the fastest feasible decrease (see the class docstring), `rate` after a solve."""
        self.n, self.m, self.free, self.rate_variable = n_points, m, free, rate_variable
        self.x_bounds = x_bounds
        self.twist_rows = np.array(twist_rows, dtype=np.int64)
        nt = len(twist_rows)
        k2 = 2 * n_points
        self.visibility = image_bounds is not None
        if self.visibility:
            u_min, v_min, u_max, v_max = image_bounds
            self.s_lo = np.tile([float(u_min), float(v_min)], n_points)
            self.s_hi = np.tile([float(u_max), float(v_max)], n_points)
        bounded = list(bounded)
        r2, r3 = min(6, m), min(k2, m)
        # row ranges of the blocks
        rows1 = 1                                       # R1, after the scalar row 0 of cone (3.17)
        c2 = m + 2                                      # τ_c row
        c3 = c2 + 1 + r2                                # τ_s row
        vis = c3 + 1 + r3
        vel = vis + (2 * k2 if self.visibility else 0)
        tw = vel + 2 * len(bounded)                     # the joint-space camera velocity rows
        self.rate_rows = tw + 2 * nt                    # 0 ≤ ρ ≤ 1 - λ (rate_variable)
        rows, cols = self.rate_rows + (2 if rate_variable else 0), m + (3 if rate_variable else 2)
        # The work buffer: blocks in Fortran order (as LAPACK wants them), then the constants 1, -1, 0.
        shapes = [(6 + k2, m + 1), (6, m + 1), (k2, m + 1)] + [(k2, m)] * (2 if self.visibility else 0) \
            + [(nt, m)] * (2 if nt else 0)
        offsets = np.concatenate(([0], np.cumsum([r * c for r, c in shapes]))).tolist()
        self.W = np.zeros(offsets[-1] + 3)
        one, minus_one, zero = offsets[-1], offsets[-1] + 1, offsets[-1] + 2
        self.W[one], self.W[minus_one] = 1.0, -1.0
        blocks = [self.W[o:o + r * c].reshape((r, c), order='F') for o, (r, c) in zip(offsets, shapes)]
        self.B1, self.B2, self.B3 = blocks[:3]
        self.B1c, self.B1s = self.B1[:6], self.B1[6:]   # [E J] = [[e_c  G Δt]; w [e_s  L Δt]]
        self.M2, self.M3 = self.B2[:, 1:], self.B3[:, 1:]
        if self.visibility:
            self.V_hi, self.V_lo = blocks[3:5]
        if nt:
            self.T_hi, self.T_lo = blocks[-2:]
        twist_block = len(blocks) - 2
        for block in (self.B1, self.B2, self.B3, self.M2, self.M3):   # dgeqrf must work in place here
            if not np.shares_memory(dgeqrf(block, overwrite_a=True)[0], self.W):
                raise RuntimeError('scipy dgeqrf did not factorise the work buffer in place')

        def at(block, i, j):
            rows_b = shapes[block][0]
            return offsets[block] + i + j * rows_b

        def line_rows(first, block, r, degenerate):
            rows_b = shapes[block][0]
            for i in range(r):
                for j in range(i, m):
                    if degenerate:            # R of M Δt, factorised in the columns 1.. of the block
                        yield first + i, j, at(block, i, 1 + j)
                    else:                     # R[1:, 1:] of [u M Δt]; rows it lacks are 0
                        yield first + i, j, at(block, 1 + i, 1 + j) if 1 + i < rows_b else zero

        def entries(degenerate_c, degenerate_s):
            # R1 [1/σ; v]: v_j is column 1 + j of the upper triangle R1
            yield from ((rows1 + i, j, at(0, i, 1 + j))
                        for i in range(m + 1) for j in range(max(0, i - 1), m))
            yield from line_rows(c2 + 1, 1, r2, degenerate_c)
            yield from line_rows(c3 + 1, 2, r3, degenerate_s)
            if self.visibility:
                yield from ((vis + i, j, at(3, i, j)) for i in range(k2) for j in range(m))
                yield from ((vis + k2 + i, j, at(4, i, j)) for i in range(k2) for j in range(m))
            for q, j in enumerate(bounded):
                yield vel + 2 * q, j, one
                yield vel + 2 * q + 1, j, minus_one
            if nt:
                yield from ((tw + i, j, at(twist_block, i, j)) for i in range(nt) for j in range(m))
                yield from ((tw + nt + i, j, at(twist_block + 1, i, j)) for i in range(nt) for j in range(m))
            yield c2, m, minus_one
            yield c3, m + 1, minus_one
            if rate_variable:                 # λ + ρ in the cone (3.17); -ρ ≤ 0, ρ ≤ 1 - λ
                yield 0, m + 2, minus_one
                yield self.rate_rows, m + 2, minus_one
                yield self.rate_rows + 1, m + 2, one

        self.index = {}
        for case in ((False, False), (False, True), (True, False), (True, True)):
            triplets = sorted(entries(*case), key=lambda e: (e[1], e[0]))   # CSC: by column, then row
            self.index[case] = np.array([e[2] for e in triplets], dtype=np.int64)
        self.indices = np.array([e[0] for e in triplets], dtype=np.int64)
        self.indptr = np.searchsorted([e[1] for e in triplets], np.arange(cols + 1)).astype(np.int64)
        self.shape = (rows, cols)
        self.data = np.empty(len(self.indices))
        self.b = np.zeros(rows)
        self.b_vis, self.b_hi, self.b_lo = self.b[vis:vel], self.b[vis:vis + k2], self.b[vis + k2:vel]
        self.b_vel, self.b_twist = self.b[vel:tw], self.b[tw:self.rate_rows]
        self.q = np.zeros(cols)
        self.q[m + 1] = JOINT_RATE_EPSILON if rate_variable else 1.0
        if rate_variable:
            self.q[m + 2] = 1.0
        self.q_changed = True
        self.cones = [clarabel.SecondOrderConeT(2 + m), clarabel.SecondOrderConeT(1 + r2),
                      clarabel.SecondOrderConeT(1 + r3)]
        if rows > vis:
            self.cones.append(clarabel.NonnegativeConeT(rows - vis))
        self.P = sparse.csc_matrix((cols, cols))
        self.settings = clarabel_settings()
        self.solver = None
        self.fresh_solves = 0                           # solver set-ups: the first, and every retry

    def solve(self, e_c, e_s, G, L, s, sigma, degenerate, dt, lam, w, alpha, T=None, x_bounds=None,
              x_cap=None, twist_bounds=None):
        """(x as a list, iterations) of one tick; raises ControlFailure when Clarabel does not solve it.

        sigma = ‖[e_c; w e_s]‖ > 0; degenerate = (‖e_c‖ ≈ 0, ‖e_s‖ ≈ 0), the cases A_u = I. Joint
        space: T = J(q), x_bounds = [hi_j, -lo_j] interleaved (this tick's joint box), x_cap its cap
        after scaling, twist_bounds = [hi_k; -lo_k] of the twist_rows. See `load`.
        """
        self.load(e_c, e_s, G, L, s, sigma, degenerate, dt, lam, w, alpha, T, x_bounds, x_cap, twist_bounds)
        try:
            solution = self._solve_persistent()
            if solution.status != clarabel.SolverStatus.Solved:
                solution = self._solve_fresh()
        except Exception as exc:  # whatever the binding raises, compute() must not
            self.solver = None
            raise ControlFailure('solver_failed', f'Clarabel raised {type(exc).__name__}: {exc}') from exc
        status = solution.status
        if status != clarabel.SolverStatus.Solved:
            if status in _INFEASIBLE:
                raise ControlFailure('infeasible', f'SOCO infeasible at λ={lam} (Clarabel: {status})')
            raise ControlFailure('solver_failed', f'Clarabel did not solve the SOCO tick: {status}')
        if self.rate_variable:
            self.rate = lam + max(0.0, solution.x[self.m + 2])
        return [x * sigma for x in solution.x[:self.m]], solution.iterations

    def load(self, e_c, e_s, G, L, s, sigma, degenerate, dt, lam, w, alpha, T=None, x_bounds=None,
             x_cap=None, twist_bounds=None) -> None:
        """Fill A's values, b and q for one tick (in preallocated buffers: nothing but LAPACK's work)."""
        M2, M3 = self.M2, self.M3
        # [e_c  G Δt] (3.20), [e_s  L Δt] (3.21), [E J] = [e_c  G Δt; w e_s  w L Δt] (3.17), ±L Δt (3.22)
        if T is not None:                       # G T and L T straight into the work buffer
            np.matmul(G, T, out=M2)
            np.matmul(L, T, out=M3)
            M2 *= dt
            M3 *= dt
        else:
            if self.m < 6:
                G, L = G[:, self.free], L[:, self.free]
            np.multiply(G, dt, out=M2)
            np.multiply(L, dt, out=M3)
        self.B2[:, 0] = e_c
        self.B3[:, 0] = e_s
        self.B1c[...] = self.B2
        np.multiply(self.B3, w, out=self.B1s)
        b = self.b
        if self.visibility:
            self.V_hi[...] = M3
            np.negative(M3, out=self.V_lo)
            np.subtract(self.s_hi, s, out=self.b_hi)
            np.subtract(s, self.s_lo, out=self.b_lo)
            np.maximum(self.b_vis, 0.0, out=self.b_vis)
            np.multiply(self.b_vis, 1.0 / sigma, out=self.b_vis)
            np.minimum(self.b_vis, VISIBILITY_CAP / w, out=self.b_vis)
        dgeqrf(self.B1, overwrite_a=True)
        dgeqrf(M2 if degenerate[0] else self.B2, overwrite_a=True)
        dgeqrf(M3 if degenerate[1] else self.B3, overwrite_a=True)
        # every right-hand side over σ: b - A x = -R1 [1/σ; v] for (3.17) (R1[1:, 0] = 0), the bounds
        # over σ and capped
        b[0] = lam
        if self.rate_variable:
            b[self.rate_rows + 1] = 1.0 - lam
            alpha *= JOINT_RATE_EPSILON
        b[1] = -self.B1[0, 0] / sigma
        if self.b_vel.size:
            np.multiply(self.x_bounds if x_bounds is None else x_bounds, 1.0 / sigma, out=self.b_vel)
            np.minimum(self.b_vel, VELOCITY_CAP / dt if x_cap is None else x_cap, out=self.b_vel)
        if self.b_twist.size:
            np.take(T, self.twist_rows, axis=0, out=self.T_hi)
            np.negative(self.T_hi, out=self.T_lo)
            np.multiply(twist_bounds, 1.0 / sigma, out=self.b_twist)
            np.minimum(self.b_twist, VELOCITY_CAP / dt, out=self.b_twist)
        self.q_changed = self.q[self.m] != alpha
        self.q[self.m] = alpha
        np.take(self.W, self.index[degenerate], out=self.data)

    def push(self) -> None:
        """Hand the loaded values to the persistent solver (lists cross into Clarabel ~2x faster)."""
        if self.q_changed:
            self.solver.update(A=self.data.tolist(), b=self.b.tolist(), q=self.q.tolist())
        else:
            self.solver.update(A=self.data.tolist(), b=self.b.tolist())

    def _solve_persistent(self):
        if self.solver is None:
            return self._solve_fresh()
        self.push()
        return self.solver.solve()

    def _solve_fresh(self):
        self.fresh_solves += 1
        A = sparse.csc_matrix((self.data.copy(), self.indices, self.indptr), shape=self.shape)
        self.solver = clarabel.DefaultSolver(self.P, self.q.copy(), A, self.b.copy(), self.cones,
                                             self.settings)
        return self.solver.solve()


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
        super().__init__(config, camera, robot)

    @property
    def alpha(self):
        return self.config.alpha if self.config.alpha is not None else self._auto_alpha

    @property
    def feature_weight(self) -> float:
        """w of the cone (3.17): config.feature_weight, or 1/f."""
        return self._weight

    def reset(self) -> None:
        self._auto_alpha = None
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
            self._bounded = [j for j in range(len(free)) if np.isfinite(self._v_upper[free[j]])]
            self._x_bounds = np.array([[self._v_upper[free[j]], -self._v_lower[free[j]]]
                                       for j in self._bounded]).reshape(-1)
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
        data = self._tick_data(features, depths, pose)
        if data is None:
            return [0.0] * 6, 0
        return self._solve_tick(features, depths, *data)

    def _solve_tick(self, features, depths, e_c, e_s, G, L, s, sigma, degenerate):
        """(twist6, iterations) of the camera-space cone program for this tick's data (robust_soco
        overrides it)."""
        config = self.config
        if self._problem is None:
            self._problem = SocoProblem(len(features), len(self._free), self._bounded, config.image_bounds,
                                        free=self._free, x_bounds=self._x_bounds)
        v_free, iterations = self._problem.solve(e_c, e_s, G, L, s, sigma, degenerate, config.dt,
                                                 config.error_reduction_rate, self._weight, self.alpha)
        if len(v_free) == 6:
            return v_free, iterations
        twist = [0.0] * 6
        for j, v in zip(self._free.tolist(), v_free):
            twist[j] = v
        return twist, iterations

    def _joint_velocity(self, features, depths, pose, q, J, sv, lower, upper):
        n = self.robot.n
        if self._problem is None:
            self._problem = SocoProblem(len(features), n, (), self.config.image_bounds)
        iterations, relaxed_solved = 0, False
        if not self._box_bound:   # an 'infeasible' here: λ cannot be met even without the boxes
            qdot, iterations = self._solve(self._problem, features, depths, pose, J)
            relaxed_solved = True
            if inside_box(qdot, lower, upper) and (not self._twist_rows.size
                                                   or inside_box((J @ qdot).tolist(), *self._box)):
                return qdot, iterations
        if self._boxed is None:
            self._boxed = self._boxed_problem(len(features))
        try:
            qdot, more = self._solve_boxed(self._boxed, features, depths, pose, J, sv, lower, upper)
        except ControlFailure as exc:
            pinned = [self.robot.joint_names[j] for j in range(n) if upper[j] <= 0.0 or lower[j] >= 0.0]
            if exc.status != 'infeasible' or not pinned:
                raise
            if not relaxed_solved:   # raises 'infeasible' if the limits are not what prevents λ
                self._solve(self._problem, features, depths, pose, J)
            raise ControlFailure('joint_limit', f'no motion meets λ with {", ".join(pinned)} at '
                                 f'{"its" if len(pinned) == 1 else "their"} limit less the margin '
                                 f'({exc.reason})') from None
        held = not inside_box(qdot, [lo + BOX_SLACK for lo in lower], [hi - BOX_SLACK for hi in upper])
        self._box_bound = held or (self._twist_rows.size > 0
                                   and not inside_box((J @ qdot).tolist(), *self._box))
        return qdot, iterations + more

    def _boxed_problem(self, n_points: int, rate_variable: bool = False) -> SocoProblem:
        """The joint-space program with the joint box and the camera velocity rows."""
        return SocoProblem(n_points, self.robot.n, range(self.robot.n), self.config.image_bounds,
                           twist_rows=self._twist_rows, rate_variable=rate_variable)

    def _solve_boxed(self, problem, features, depths, pose, J, sv, lower, upper):
        """(q̇, iterations) of a program of `_boxed_problem` inside this tick's joint box [lower, upper]."""
        x_bounds = np.empty(2 * self.robot.n)
        x_bounds[0::2], x_bounds[1::2] = upper, lower
        x_bounds[1::2] *= -1.0
        return self._solve(problem, features, depths, pose, J, x_bounds,
                           VELOCITY_CAP / (self.config.dt * float(sv[-1])), self._twist_bounds)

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

    def _solve(self, problem, features, depths, pose, T, x_bounds=None, x_cap=None, twist_bounds=None):
        """(x, iterations) of one joint-space tick of `problem`, v = T x with T = J(q)."""
        data = self._tick_data(features, depths, pose)
        if data is None:
            return [0.0] * problem.m, 0
        config = self.config
        return problem.solve(*data, config.dt, config.error_reduction_rate, self._weight, self.alpha, T,
                             x_bounds, x_cap, twist_bounds)
