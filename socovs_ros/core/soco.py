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
  (3.17) does not degrade as the error shrinks; the twist is multiplied back by σ.
- Speed: one persistent Clarabel solver per problem structure (number of points, free axes, finite
  velocity limits, visibility on/off; rebuilt by set_goal, reset and update_config), updated in place
  with `update(A=..., b=...)` on a fixed CSC pattern that keeps explicit zeros, each cone QR-compressed
  (see SocoProblem). If a persistent solve does not reach 'Solved', the tick is retried once on a fresh
  solver (equilibrated on the current data) before it is reported as failed.
- Status: Clarabel 'Solved' gives 'ok'; (almost) primal infeasible gives 'infeasible' (λ cannot be met
  inside the boxes, e.g. at the noise floor or under tight velocity limits); anything else 'solver_failed'.
"""
import math

import clarabel
import numpy as np
from scipy import sparse
from scipy.linalg.lapack import dgeqrf

from socovs_ros.core.controllers import ControlFailure, VisualServoController
from socovs_ros.core.interaction import servo_interaction_matrix
from socovs_ros.core.pose import pose_error, pose_jacobian, pose_vector

#: ‖[e_c; w e_s]‖ below this is "at the goal": zero twist, status 'ok'.
CONVERGED_NORM = 1e-12
#: ‖u‖ at or below this makes A_u = I (see the module docstring).
DEGENERATE_NORM = 1e-12
#: Clarabel's feasibility and duality-gap tolerances (see clarabel_settings).
TOLERANCE = 1e-7

_INFEASIBLE = {clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible}


def clarabel_settings() -> clarabel.DefaultSettings:
    """Settings of every SOCO solve: quiet, presolve off (needed for in-place updates).

    Equilibration and iterative refinement stay on (the default): Clarabel fails on this problem
    without them. Feasibility and gap tolerances are 1e-7 instead of 1e-8: the optimum is degenerate
    (α τ_c + τ_s ≈ 0 with both cones at their apex) and Clarabel stalls just above 1e-8. Measured on
    nine closed loops of 1,500 ticks (general, 180°, pixel weight, 90°/180° at the image border,
    noise with miscalibration, velocity limits, masked axes): at 1e-8, 1,514 of 13,500 ticks ended
    'AlmostSolved' even after the fresh-solver retry; at 1e-7 none did (14 needed the retry), in about
    one iteration fewer.
    """
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.equilibrate_enable = True
    settings.iterative_refinement_enable = True
    settings.tol_feas = settings.tol_gap_abs = settings.tol_gap_rel = TOLERANCE
    settings.max_iter = 100
    return settings


def _line_residual_factor(B: np.ndarray, u: np.ndarray, M: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Write into `out` (r x m) an upper-triangular R with ‖R v‖ = ‖A_u M v Δt‖, A_u = I - uuᵀ/uᵀu.

    [u, MΔt] = Q R gives A_u M Δt = Q[:, 1:] R[1:, 1:]; rows of `out` that R[1:, 1:] lacks are 0.
    When u ≈ 0, A_u = I (the distance to the point 0) and R is that of MΔt. B is QR scratch
    (rows x m+1, Fortran order); the entries below the diagonals are ignored by the pattern.
    """
    np.multiply(M, dt, out=B[:, 1:])
    r = out.shape[0]
    if float(u @ u) <= DEGENERATE_NORM ** 2:
        out[:] = dgeqrf(B[:, 1:], overwrite_a=True)[0][:r]
        return
    B[:, 0] = u
    R = dgeqrf(B, overwrite_a=True)[0]
    k = min(r, R.shape[0] - 1)
    out[:k] = R[1:k + 1, 1:]
    out[k:] = 0.0


class SocoProblem:
    """The SOCO cone program for one structure, with a persistent Clarabel solver on a fixed pattern.

    Variables x = [v_free (m), τ_c, τ_s]. Every cone ‖M v + c‖ ≤ t goes to Clarabel in QR-compressed
    form ‖R [v; 1]‖ ≤ t with [M c] = Q R (LAPACK dgeqrf; R upper triangular, at most m + 1 rows): the
    same cone with fewer rows whatever the number of points. For the distance to the line through u,
    ‖A_u M v‖ = ‖R[1:, 1:] v‖ with [u M] = Q R, so the projector is never formed and its null direction
    leaves no rounding residue. Rows (s = b - A x ∈ K), in this order:
      SOC 1+(m+1) (3.17): [λ ; R1 [v; 1]]   [J E] = Q1 R1,  J = [G; w L]Δt,  E = [e_c; w e_s]/σ
      SOC 1+r2    (3.20): [τ_c ; R2 v]      [e_c  G Δt] = Q R,  R2 = R[1:, 1:],   r2 = min(6, m)
      SOC 1+r3    (3.21): [τ_s ; R3 v]      [e_s  L Δt] = Q R,  R3 = R[1:, 1:],   r3 = min(2n, m)
      NN          (3.22): hi - s - L Δt v ≥ 0,  s - lo + L Δt v ≥ 0   (when image_bounds are set)
      NN          (3.23): hi_j - v_j ≥ 0,  v_j - lo_j ≥ 0   for the free axes with a finite limit
    (R2, R3 get one more row when u ≈ 0 and A_u = I: R of M itself.) The pattern of A (the upper
    triangles, the dense visibility rows, the ±1 of τ and of the velocity rows) depends only on the
    structure, so every tick is an in-place `update` of the values.
    """

    def __init__(self, n_points: int, free: np.ndarray, v_lower: np.ndarray, v_upper: np.ndarray,
                 image_bounds=None):
        self.n, self.free = n_points, free
        self.m = m = len(free)
        k2 = 2 * n_points
        self.visibility = image_bounds is not None
        if self.visibility:
            u_min, v_min, u_max, v_max = image_bounds
            self.s_lo = np.tile([float(u_min), float(v_min)], n_points)
            self.s_hi = np.tile([float(u_max), float(v_max)], n_points)
        bounded = [j for j in range(m) if np.isfinite(v_upper[free[j]])]
        self.v_bounds = np.array([[v_upper[free[j]], -v_lower[free[j]]] for j in bounded]).reshape(-1)
        r2, r3 = min(6, m), min(k2, m)
        # row ranges of the blocks
        self.rows1 = slice(1, m + 2)                    # R1, after the scalar row 0 of cone (3.17)
        c2 = m + 2                                      # τ_c row
        self.rows2 = slice(c2 + 1, c2 + 1 + r2)
        c3 = c2 + 1 + r2                                # τ_s row
        self.rows3 = slice(c3 + 1, c3 + 1 + r3)
        vis = c3 + 1 + r3
        self.vis_hi, self.vis_lo = slice(vis, vis + k2), slice(vis + k2, vis + 2 * k2)
        vel = vis + (2 * k2 if self.visibility else 0)
        self.vel = slice(vel, vel + 2 * len(bounded))
        rows, cols = vel + 2 * len(bounded), m + 2
        # QR scratch (Fortran order, as LAPACK wants it): [J E], [e_c G Δt], [e_s L Δt]
        self.B1 = np.zeros((6 + k2, m + 1), order='F')
        self.B2 = np.zeros((6, m + 1), order='F')
        self.B3 = np.zeros((k2, m + 1), order='F')
        # The dense image of A (Fortran order: columns contiguous) and its fixed sparsity pattern.
        self.D = np.zeros((rows, cols), order='F')
        pattern = np.zeros((rows, cols), dtype=bool)
        upper = np.triu(np.ones((m + 1, m), dtype=bool))
        pattern[self.rows1, :m] = upper
        pattern[self.rows2, :m] = upper[:r2]
        pattern[self.rows3, :m] = upper[:r3]
        pattern[vis:vel, :m] = True
        pattern[c2, m] = pattern[c3, m + 1] = True
        self.D[c2, m] = self.D[c3, m + 1] = -1.0
        for i, j in enumerate(bounded):
            pattern[vel + 2 * i, j] = pattern[vel + 2 * i + 1, j] = True
            self.D[vel + 2 * i, j], self.D[vel + 2 * i + 1, j] = 1.0, -1.0
        self.flat_index = np.flatnonzero(pattern.ravel(order='F'))
        self.indices = np.nonzero(pattern.T)[1].astype(np.int64)  # row of each entry, column-major
        self.indptr = np.concatenate(([0], np.cumsum(pattern.sum(axis=0)))).astype(np.int64)
        self.data = np.empty(len(self.flat_index))
        self.b = np.zeros(rows)
        self.q = np.zeros(cols)
        self.q[m + 1] = 1.0
        self.q_changed = True
        self.cones = [clarabel.SecondOrderConeT(2 + m), clarabel.SecondOrderConeT(1 + r2),
                      clarabel.SecondOrderConeT(1 + r3)]
        if rows > vis:
            self.cones.append(clarabel.NonnegativeConeT(rows - vis))
        self.P = sparse.csc_matrix((cols, cols))
        self.settings = clarabel_settings()
        self.solver = None

    def solve(self, e_c, e_s, G, L, s, dt, lam, w, alpha):
        """(v_free, iterations) of one tick; raises ControlFailure when Clarabel does not solve it."""
        sigma = self.load(e_c, e_s, G, L, s, dt, lam, w, alpha)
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
        return np.asarray(solution.x)[:self.m] * sigma, solution.iterations

    def load(self, e_c, e_s, G, L, s, dt, lam, w, alpha) -> float:
        """Fill A's values, b and q for one tick (nothing allocated but small temporaries); returns σ."""
        m, D, b, B1 = self.m, self.D, self.b, self.B1
        sigma = math.sqrt(float(e_c @ e_c) + w * w * float(e_s @ e_s))
        Gf = G[:, self.free] if m < 6 else G
        Lf = L[:, self.free] if m < 6 else L
        # (3.17): [J E] with J = [G; w L]Δt and E = [e_c; w e_s]/σ;  b - A x = -R1 [v; 1]
        np.multiply(Gf, dt, out=B1[:6, :m])
        np.multiply(Lf, w * dt, out=B1[6:, :m])
        np.multiply(e_c, 1.0 / sigma, out=B1[:6, m])
        np.multiply(e_s, w / sigma, out=B1[6:, m])
        R1 = dgeqrf(B1, overwrite_a=True)[0][:m + 1]
        D[self.rows1, :m] = R1[:, :m]
        b[0] = lam
        np.negative(R1[:, m], out=b[self.rows1])
        # (3.20), (3.21): the next errors' distances to the lines through e_c and e_s
        _line_residual_factor(self.B2, e_c, Gf, dt, D[self.rows2, :m])
        _line_residual_factor(self.B3, e_s, Lf, dt, D[self.rows3, :m])
        if self.visibility:
            np.multiply(Lf, dt, out=D[self.vis_hi, :m])
            np.multiply(Lf, -dt, out=D[self.vis_lo, :m])
            b[self.vis_hi] = (np.maximum(self.s_hi, s) - s) / sigma
            b[self.vis_lo] = (s - np.minimum(self.s_lo, s)) / sigma
        np.multiply(self.v_bounds, 1.0 / sigma, out=b[self.vel])
        self.q_changed = self.q[m] != alpha
        self.q[m] = alpha
        np.take(D.ravel(order='K'), self.flat_index, out=self.data)
        return sigma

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
        A = sparse.csc_matrix((self.data.copy(), self.indices, self.indptr), shape=self.D.shape)
        self.solver = clarabel.DefaultSolver(self.P, self.q.copy(), A, self.b.copy(), self.cones,
                                             self.settings)
        return self.solver.solve()


class SocoController(VisualServoController):
    """The SOCO controller; see the module docstring for the problem and the choices made."""

    def __init__(self, config, camera):
        self._problem = None
        super().__init__(config, camera)

    @property
    def alpha(self):
        return self.config.alpha if self.config.alpha is not None else self._auto_alpha

    @property
    def feature_weight(self) -> float:
        """w of the cone (3.17): config.feature_weight, or 1/f."""
        return self._weight

    def reset(self) -> None:
        self._auto_alpha = None
        self._problem = None

    def _apply_config(self) -> None:
        super()._apply_config()
        config = self.config
        self._weight = (config.feature_weight if config.feature_weight is not None
                        else 2.0 / (self.camera.fx + self.camera.fy))
        # λ, α, Δt, w, depth_mode are per-tick data; the rest shapes the cone program
        structure = (tuple(self._free), tuple(self._v_lower), tuple(self._v_upper), config.image_bounds)
        if structure != getattr(self, '_structure', None):
            self._structure, self._problem = structure, None   # rebuilt at the next tick

    def _check_goal(self, goal):
        features, depths, pose = super()._check_goal(goal)
        self._goal_s = features.reshape(-1)
        self._goal_P = pose_vector(pose)
        return features, depths, pose

    def _twist(self, features, depths, pose):
        config = self.config
        s = features.reshape(-1)
        e_s = s - self._goal_s
        P = pose_vector(pose)
        e_c = pose_error(P, self._goal_P)
        w = self._weight
        if e_c @ e_c + w * w * (e_s @ e_s) < CONVERGED_NORM ** 2:
            return np.zeros(6), 0
        G = pose_jacobian(P)  # raises SingularOrientationError near θ = ±90°
        L = servo_interaction_matrix(self.camera, features, depths, self._goal_features,
                                     self._goal_depths, config.depth_mode)
        if self._auto_alpha is None:
            norm_c = float(np.linalg.norm(e_c))
            self._auto_alpha = float(np.linalg.norm(e_s)) / norm_c if norm_c > DEGENERATE_NORM else 1.0
        if self._problem is None:
            self._problem = SocoProblem(len(features), self._free, self._v_lower, self._v_upper,
                                        config.image_bounds)
        v_free, iterations = self._problem.solve(e_c, e_s, G, L, s, config.dt,
                                                 config.error_reduction_rate, w, self.alpha)
        twist = np.zeros(6)
        twist[self._free] = v_free
        return twist, iterations
