"""The SOCO cone program of every variant (eqs. 3.16-3.23), built from one table of row functions.

Size: the one builder of every variant: one row function per equation, kept together so that each
equation is written once and the sparsity pattern is derived from all of them.

One tick solves, for x (the twist is v = T x) and the epigraph scalars τ_c, τ_s, with d = Δt T x:

    min  α τ_c + τ_s                                  (3.16)  `objective`
    ‖[e_c + G d ; w (e_s + L d)]‖ ≤ λ σ               (3.17)-(3.19)  `error_reduction`
    ‖A_{e_c} G d‖ ≤ τ_c,  ‖A_{e_s} L d‖ ≤ τ_s         (3.20) `pose_line`, (3.21) `image_line`
    s_lo ≤ s + L d ≤ s_hi                             (3.22)  `visibility`
    v_lo ≤ T x ≤ v_hi                                 (3.23)  `velocity_box`; joint space: `joint_box`

The next-state variables e(t_{k+1}) of (3.18)-(3.19) are substituted out; A_u = I - uuᵀ/uᵀu (I for
u ≈ 0). The variants, fixed per program by a `Structure`:
- camera space: x the free twist axes, T = I[:, free]; joint space: x = q̇, T = J(q) of the tick;
- `rate` (the fastest feasible decrease): a variable ρ with 0 ≤ ρ ≤ 1 - λ (`rate_bound`); on a
  `reduced` tick λ + ρ replaces λ in (3.17) and the objective is ρ + ε(α τ_c + τ_s);
- `robust` (core.robust_soco): L is the centre L̂ of an interval hull, R (2n x m) the pixel radius of the
  map from the command x to the true pixel motion, G_R (6 x m) that of the pose's, and D (m) the
  displacement of the commands still pending, in x's coordinates (Δt x is this command's). (3.17) gets
  + t_r with ‖[G_R; w R] y_e‖ ≤ t_r (`interaction_error`) and y_e ≥ Δt |x| (`error_displacement`, only
  when `delayed`; else y_e is y); (3.22) gets + R y with y ≥ |D + Δt x| (`displacement`) and its
  bounds shrink by ν, the pixel noise plus, per coordinate and side, what a shorter latency leaves
  pending; the displacement is D + d.

Every right-hand side is over σ = ‖[e_c; w e_s]‖ (the program is homogeneous; the caller multiplies
x back by σ), and the σ-scaled bounds are capped where (3.17) already implies them (core.soco's
VISIBILITY_CAP, VELOCITY_CAP). Each second-order cone is QR-compressed: for the distance to the line
through u, ‖A_u M x‖ = ‖R[1:, 1:] x‖ with [u M] = Q R (LAPACK dgeqrf in place, on Fortran work buffers).

How it is built: a row function `f(structure, layout) -> Rows | None` returns one block of rows: its
cone, the variables it touches with the shape of the entries it may set there (`Term`: the sparsity
pattern, derived from the structure alone: dense, upper triangular, identity, T's own pattern; an entry
may come from a `Work` buffer instead of A, e.g. an R factor where LAPACK left it), and `fill(A, b,
tick)`, which writes the block's rows of a dense staging A (Fortran order) and of b for one tick.
`layout` holds the variables' column slices and the tick's matrices C = [e_c  G Δt T], S = [e_s  L Δt T]
(written by the program first; a block that factorises one in place says `consumes` and runs last).
`ConeProgram` lays the blocks of ROWS out in order, derives the CSC pattern from their terms (entries
of A outside it are never read), and per tick gathers the values through it into a persistent Clarabel
solver (`update`). One solve path: a tick the persistent solver does not solve is retried once on a
fresh one, then 'infeasible' or 'solver_failed' (ControlFailure).

To add a constraint (issue #15: visibility along the whole motion, joint acceleration limits, a
twist-acceleration box): write one row function here, with its equation in a one-line docstring,
returning None when the structure does not use it, and append it to ROWS; a new variable is one
line in `layout`, a new per-tick input one field of `Tick`, a new structure switch one field of
`Structure`. Nothing else changes; test_cone_program.expected_rows gets the equation written out once
more, as its independent check. docs/cone_program.md has the design and the measurements.

About 550 lines: the row table and the program that lays it out are one job (the pattern is the
union of the rows' terms); split, each half would only be read with the other.
"""
import functools
import math
from dataclasses import dataclass
from typing import Callable, List, Optional, Tuple

import clarabel
import numpy as np
from scipy import sparse
from scipy.linalg.lapack import dgeqrf

from socovs_ros.core.controllers import ControlFailure

#: Clarabel's feasibility and duality-gap tolerances (see clarabel_settings).
TOLERANCE = 1e-7
GAP_TOLERANCE = 1e-6
#: Caps of the σ-scaled box bounds, times 1/w (visibility) and 1/Δt (velocity): twice what (3.17) implies.
VISIBILITY_CAP = 4.0
VELOCITY_CAP = 4.0 * math.sqrt(3.0)

_INFEASIBLE = {clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible}
SOC, NONNEGATIVE = 'soc', 'nn'


def clarabel_settings() -> clarabel.DefaultSettings:
    """Settings of every SOCO solve: quiet, presolve off (needed for in-place updates), equilibration
    and iterative refinement on (Clarabel fails on this problem without them), feasibility tolerance
    TOLERANCE, duality gap GAP_TOLERANCE (the optimum is degenerate, so a tighter gap only moves the
    twist within the near-optimal set; docs/cone_program.md has the measurements)."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.equilibrate_enable = True
    settings.iterative_refinement_enable = True
    settings.tol_feas = TOLERANCE
    settings.tol_gap_abs = settings.tol_gap_rel = GAP_TOLERANCE
    settings.max_iter = 100
    return settings


@dataclass(frozen=True)
class Structure:
    """What shapes the program (a new one is built when it changes); everything else is per tick.

    free: camera space, the selected twist axes (T = I[:, free]); None: joint space (T = J(q) per tick,
    m joints). twist_rows: the twist axes with a finite velocity box (3.23). joint_box: the joint box
    of the tick on x (joint space's (3.23)). rate_epsilon: ε of the reduced objective.
    """

    n_points: int
    m: int
    free: Optional[Tuple[int, ...]] = None
    image_bounds: Optional[Tuple[float, float, float, float]] = None
    twist_rows: Tuple[int, ...] = ()
    joint_box: bool = False
    rate: bool = False
    robust: bool = False
    delayed: bool = False
    rate_epsilon: float = 1.0

    def image_limits(self):
        """(s_lo, s_hi) of (3.22): the image bounds tiled over the points' (u, v) (read-only arrays)."""
        return image_limits(tuple(float(v) for v in self.image_bounds), self.n_points)

    def t_pattern(self) -> np.ndarray:
        """Which entries of T (6 x m) can be nonzero."""
        if self.free is None:
            return np.ones((6, self.m), dtype=bool)
        return np.eye(6, dtype=bool)[:, list(self.free)]


@functools.lru_cache(maxsize=64)
def image_limits(bounds: tuple, n_points: int):
    """(s_lo, s_hi) of (3.22) for image bounds (u_min, v_min, u_max, v_max), tiled (read-only arrays)."""
    u_min, v_min, u_max, v_max = bounds
    limits = np.tile([u_min, v_min], n_points), np.tile([u_max, v_max], n_points)
    for array in limits:
        array.flags.writeable = False
    return limits


class Tick:
    """One tick's data. e_c (6,), e_s (2n,) px, G = G_c (6x6), L (2n x 6) px (robust: L̂), s (2n,) px,
    σ, degenerate = (‖e_c‖ ≈ 0, ‖e_s‖ ≈ 0), Δt, λ, w, α; T (6 x m, joint space); robust: R (2n x m),
    GR (6 x m, None: 0), D (m,) in x's coordinates, noise_px (a number or (2, 2n): upper, lower); joint space:
    x_bounds = [upper; -lower] of q̇ and x_cap their cap over σ;
    twist_bounds = [hi; -lo] of the twist_rows; reduced: ρ enters (3.17) (a `rate` program); tighten:
    None or (hi, lo) px (2n,) each, how much further inside (3.22) must end (core.visibility). The program
    adds C = [e_c  G Δt T], S = [e_s  L Δt T] (Fortran) with their blocks GH = G Δt T, LH = L Δt T; the
    visibility rows count in `relaxed` the robust (3.22) bounds violated in the worst case."""

    __slots__ = ('e_c', 'e_s', 'G', 'L', 's', 'sigma', 'degenerate', 'dt', 'lam', 'w', 'alpha', 'T', 'R',
                 'D', 'noise_px', 'x_bounds', 'x_cap', 'twist_bounds', 'reduced', 'C', 'S', 'GH', 'LH',
                 'relaxed', 'tighten', 'GR')

    def __init__(self, e_c, e_s, G, L, s, sigma, degenerate, dt, lam, w, alpha, T=None, R=None, D=None,
                 noise_px=0.0, x_bounds=None, x_cap=None, twist_bounds=None, reduced=False, tighten=None,
                 GR=None):
        self.e_c, self.e_s, self.G, self.L, self.s, self.sigma = e_c, e_s, G, L, s, sigma
        self.degenerate, self.dt, self.lam, self.w, self.alpha, self.T = degenerate, dt, lam, w, alpha, T
        self.R, self.D, self.noise_px, self.x_bounds, self.x_cap = R, D, noise_px, x_bounds, x_cap
        self.GR = GR
        self.twist_bounds, self.reduced, self.relaxed, self.tighten = twist_bounds, reduced, 0, tighten


class Work:
    """A block's Fortran work buffer (a matrix factorised in place by LAPACK), allocated by ConeProgram
    in the buffer A's values are gathered from: an R factor reaches the solver without a copy."""

    def __init__(self, rows: int, cols: int):
        self.shape, self.array, self.offset = (rows, cols), None, 0


@dataclass
class Term:
    """The entries a block may set in one variable's columns: rows first..first+len(mask) of the
    block, mask (rows x the variable's width) the pattern; with a `source` (work, r0, c0), entry (i, j)
    is work[r0 + i, c0 + j] instead of the block's own A."""

    variable: str
    first: int
    mask: np.ndarray
    source: Optional[Tuple[Work, int, int]] = None


@dataclass
class Rows:
    """One block of rows: its cone, size, pattern, per-tick fill(A, b, tick) on its rows' views, and the
    entries that never change, constant(A) (written once). `consumes`: the fill factorises one of the
    tick's matrices (C or S) in place, so the program runs it after every other block's fill."""

    name: str
    cone: str
    size: int
    terms: List[Term]
    fill: Callable
    constant: Optional[Callable] = None
    consumes: bool = False


def layout(s: Structure) -> dict:
    """The variables' column slices: x, τ_c, τ_s [, ρ] [, y (m), t_r [, y_e (m)]] (y_e is y undelayed),
    and the Work buffers of the tick's matrices C = [e_c  G Δt T], S = [e_s  L Δt T] (see Tick)."""
    widths = [('x', s.m), ('tau_c', 1), ('tau_s', 1)] + [('rho', 1)] * s.rate
    if s.robust:
        widths += [('y', s.m), ('t_r', 1)] + [('y_e', s.m)] * s.delayed
    start, out = 0, {}
    for name, width in widths:
        out[name] = slice(start, start + width)
        start += width
    if s.robust and not s.delayed:
        out['y_e'] = out['y']
    out['C'], out['S'] = Work(6, s.m + 1), Work(2 * s.n_points, s.m + 1)
    return out


def _one() -> np.ndarray:
    """The pattern of one entry."""
    return np.ones((1, 1), dtype=bool)


def _triu(rows: int, cols: int, k: int = 0) -> np.ndarray:
    """The pattern of an upper triangle (an R factor)."""
    return np.triu(np.ones((rows, cols), dtype=bool), k)


def error_reduction(s: Structure, c: dict) -> Rows:
    """(3.17)-(3.19): ‖[e_c + G d; w (e_s + L d)]‖ (+ t_r robust) ≤ (λ [+ ρ]) σ, i.e. ‖R1 [1/σ; x]‖ with
    [E  J] = Q1 R1, E = [e_c; w e_s], J = [G; w L] Δt T."""
    k2, m = 2 * s.n_points, s.m
    r1 = min(m + 1, 6 + k2)
    work = Work(6 + k2, m + 1)
    terms = [Term('x', 1, _triu(r1, m, -1), (work, 0, 1))]
    terms += [Term('rho', 0, _one())] * s.rate + [Term('t_r', 0, _one())] * s.robust

    def fill(A, b, t):
        W = work.array
        W[:6] = t.C
        np.multiply(t.S, t.w, out=W[6:])
        dgeqrf(W, overwrite_a=True)
        b[0], b[1] = t.lam, -W[0, 0] / t.sigma
        if s.rate:
            A[0, c['rho']] = -1.0 if t.reduced else 0.0

    def constant(A):
        if s.robust:
            A[0, c['t_r']] = 1.0
    return Rows('error_reduction', SOC, 1 + r1, terms, fill, constant)


def _line_distance(name: str, c: dict, tau: str, matrix: str, m: int, degenerate: int) -> Rows:
    """‖A_u M x‖ ≤ τ as the cone [τ; R[1:, 1:] x], [u M] = Q R (R of M itself when u ≈ 0: A_u = I);
    [u M] is the tick's `matrix` (C or S), factorised where the program wrote it."""
    work = c[matrix]
    rows, c_tau = work.shape[0], c[tau]
    r = min(rows, m)
    k = min(r, rows - 1)              # the rows of R[1:, 1:]; the r - k others: 0, or from R of M alone
    spill = Work(r - k, m)
    terms = [Term(tau, 0, _one()), Term('x', 1, _triu(r, m)[:k], (work, 1, 1))]
    terms += [Term('x', 1 + k, _triu(r, m)[k:], (spill, 0, 0))] if r > k else []
    spilled = [False]                 # the last tick (A_u = I) filled the spill rows: zero them again

    def fill(A, b, t):
        W = work.array
        if t.degenerate[degenerate]:  # R of M, moved to where R[1:, 1:] of [u M] is read
            dgeqrf(W[:, 1:], overwrite_a=True)
            R = W[:r, 1:].copy()
            W[1:1 + k, 1:] = R[:k]
            if r > k:
                spill.array[...] = R[k:]
                spilled[0] = True
        else:
            dgeqrf(W, overwrite_a=True)
            if spilled[0]:
                spill.array[...] = 0.0
                spilled[0] = False
    return Rows(name, SOC, 1 + r, terms, fill, _epigraph(c_tau), consumes=True)


def _epigraph(column: slice):
    """constant(A): the -1 of an epigraph variable in row 0 of its cone (b - A x = τ)."""
    def constant(A):
        A[0, column] = -1.0
    return constant


def pose_line(s: Structure, c: dict) -> Rows:
    """(3.20): ‖A_{e_c} G d‖ ≤ τ_c, the camera's distance to its straight line."""
    return _line_distance('pose_line', c, 'tau_c', 'C', s.m, 0)


def image_line(s: Structure, c: dict) -> Rows:
    """(3.21): ‖A_{e_s} L d‖ ≤ τ_s, the features' distance to their straight lines."""
    return _line_distance('image_line', c, 'tau_s', 'S', s.m, 1)


def interaction_error(s: Structure, c: dict) -> Optional[Rows]:
    """(3.17) robust: ‖[G_R; w R] y_e‖ ≤ t_r, the worst error of [G d; w L̂ d] over the hull."""
    if not s.robust:
        return None
    k = 6 + 2 * s.n_points
    r4 = min(k, s.m)
    work = Work(k, s.m)

    def fill(A, b, t):
        W = work.array
        if t.GR is None:
            W[:6] = 0.0
        else:
            W[:6] = t.GR
        np.multiply(t.R, t.w, out=W[6:])
        dgeqrf(W, overwrite_a=True)
    return Rows('interaction_error', SOC, 1 + r4,
                [Term('t_r', 0, _one()), Term('y_e', 1, _triu(r4, s.m), (work, 0, 0))], fill,
                _epigraph(c['t_r']))


def _abs_bound(name: str, s: Structure, c: dict, bound: str, pending: bool) -> Rows:
    """±(D/σ + Δt x) ≤ y (pending) or ±Δt x ≤ y_e: the 2m rows of an ℓ1 bound on the displacement."""
    m, x, y, eye = s.m, c['x'], c[bound], np.eye(s.m, dtype=bool)
    terms = [Term('x', 0, eye), Term('x', m, eye), Term(bound, 0, eye), Term(bound, m, eye)]
    rows, cols = np.arange(m), np.arange(x.start, x.stop)

    def fill(A, b, t):
        A[rows, cols], A[m + rows, cols] = t.dt, -t.dt
        if pending:
            np.multiply(t.D, -1.0 / t.sigma, out=b[:m])
            np.negative(b[:m], out=b[m:])

    def constant(A):
        A[:m, y] = A[m:, y] = -np.eye(m)
    return Rows(name, NONNEGATIVE, 2 * m, terms, fill, constant)


def displacement(s: Structure, c: dict) -> Optional[Rows]:
    """(3.22) robust: y ≥ |D/σ + Δt x|, so that the true pixel motion is within L̂ (D + d) ± R y."""
    return _abs_bound('displacement', s, c, 'y', True) if s.robust else None


def error_displacement(s: Structure, c: dict) -> Optional[Rows]:
    """(3.17) robust with latency: y_e ≥ Δt |x| (this command's displacement only)."""
    return _abs_bound('error_displacement', s, c, 'y_e', False) if s.robust and s.delayed else None


def visibility(s: Structure, c: dict) -> Optional[Rows]:
    """(3.22): s_lo + ν + θ_lo ≤ s + L (D + d) ∓ R y ≤ s_hi - ν - θ_hi (nominal: ν = 0, D = 0, no R y; θ
    the tick's tightening, 0 unless core.visibility asks); a coordinate already outside has that bound
    relaxed to where it is, after the pending motion in the worst case (it may not move further out;
    tightened, it must move in by θ)."""
    if s.image_bounds is None:
        return None
    k2, x = 2 * s.n_points, c['x']
    s_lo, s_hi = s.image_limits()
    dense = np.ones((k2, s.m), dtype=bool)
    terms = [Term('x', 0, dense), Term('x', k2, dense)]
    if s.robust:
        terms += [Term('y', 0, np.ones((k2, 6), dtype=bool)), Term('y', k2, np.ones((k2, 6), dtype=bool))]

    def fill(A, b, t):
        A[:k2, x] = t.LH
        np.negative(t.LH, out=A[k2:, x])
        hi, lo = b[:k2], b[k2:]
        image_slack(s_lo, s_hi, t.s, t.noise_px, hi, lo)
        cap = VISIBILITY_CAP / t.w
        floor = 0.0
        if s.robust:
            A[:k2, c['y']] = A[k2:, c['y']] = t.R
            LD = t.LH @ t.D / t.dt
            hi -= LD
            lo += LD
            cap = np.tile(cap + (np.abs(t.LH) / t.dt + t.R) @ np.abs(t.D) / t.sigma, 2)
            floor = np.tile(t.R @ np.abs(t.D), 2)       # where the pending motion alone takes it
        b -= floor
        np.multiply(b, 1.0 / t.sigma, out=b)
        t.relaxed = int(np.count_nonzero(b < 0.0)) if s.robust else 0
        np.maximum(b, 0.0, out=b)
        b += floor / t.sigma
        if t.tighten is not None:     # from the relaxed bound: the point must move in by θ
            hi -= t.tighten[0] / t.sigma
            lo -= t.tighten[1] / t.sigma
        np.minimum(b, cap, out=b)
    return Rows('visibility', NONNEGATIVE, 2 * k2, terms, fill)


def image_slack(s_lo, s_hi, s, noise_px: float, hi=None, lo=None):
    """(s_hi - ν - s, s - ν - s_lo): the room each measured coordinate has in (3.22), ν px off (robust: a
    number, or (2, 2n) for the upper and lower bounds; 0 nominal), for the program's rows and
    core.robust_soco's check alike."""
    hi, lo = np.subtract(s_hi, s, out=hi), np.subtract(s, s_lo, out=lo)
    if np.ndim(noise_px):
        hi -= noise_px[0]
        lo -= noise_px[1]
    elif noise_px:
        hi -= noise_px
        lo -= noise_px
    return hi, lo


def velocity_box(s: Structure, c: dict) -> Optional[Rows]:
    """(3.23): v_lo ≤ T x ≤ v_hi on the twist axes with a finite limit."""
    rows = list(s.twist_rows)
    if not rows:
        return None
    nt, x = len(rows), c['x']
    pattern = s.t_pattern()[rows]
    terms = [Term('x', 0, pattern), Term('x', nt, pattern)]
    selection = None if s.free is None else np.eye(6)[rows][:, list(s.free)]

    def fill(A, b, t):
        if selection is None:
            np.take(t.T, rows, axis=0, out=A[:nt, x])
            np.negative(A[:nt, x], out=A[nt:, x])
        np.multiply(t.twist_bounds, 1.0 / t.sigma, out=b)
        np.minimum(b, VELOCITY_CAP / t.dt, out=b)

    def constant(A):
        if selection is not None:
            A[:nt, x], A[nt:, x] = selection, -selection
    return Rows('velocity_box', NONNEGATIVE, 2 * nt, terms, fill, constant)


def joint_box(s: Structure, c: dict) -> Optional[Rows]:
    """(3.23) in joint space: lower ≤ q̇ ≤ upper, the tick's joint box (speed and position limits)."""
    if not s.joint_box:
        return None
    m, x, eye = s.m, c['x'], np.eye(s.m, dtype=bool)

    def fill(A, b, t):
        np.multiply(t.x_bounds, 1.0 / t.sigma, out=b)
        np.minimum(b, t.x_cap, out=b)

    def constant(A):
        A[:m, x], A[m:, x] = np.eye(m), -np.eye(m)
    return Rows('joint_box', NONNEGATIVE, 2 * m, [Term('x', 0, eye), Term('x', m, eye)], fill, constant)


def rate_bound(s: Structure, c: dict) -> Optional[Rows]:
    """0 ≤ ρ ≤ 1 - λ: the reduced rate λ + ρ of the fastest feasible decrease is at most 1."""
    if not s.rate:
        return None

    def fill(A, b, t):
        b[1] = 1.0 - t.lam

    def constant(A):
        A[0, c['rho']], A[1, c['rho']] = -1.0, 1.0
    return Rows('rate_bound', NONNEGATIVE, 2, [Term('rho', 0, _one()), Term('rho', 1, _one())], fill,
                constant)


#: The program's rows, in order (second-order cones first: Clarabel merges nothing, the order is ours).
ROWS = (error_reduction, pose_line, image_line, interaction_error, displacement, error_displacement,
        visibility, velocity_box, joint_box, rate_bound)


def objective(s: Structure, c: dict, q: np.ndarray, t: Tick) -> None:
    """(3.16): min α τ_c + τ_s; on a reduced tick ρ + ε (α τ_c + τ_s)."""
    scale = s.rate_epsilon if t.reduced else 1.0
    q[c['tau_c']], q[c['tau_s']] = scale * t.alpha, scale
    if s.rate:
        q[c['rho']] = 1.0 if t.reduced else 0.0


class ConeProgram:
    """The program of one Structure: rows laid out from ROWS, the pattern derived from their terms, and a
    persistent Clarabel solver updated in place on it.

    `solve(tick)` returns (x times σ as a list, iterations); the solution (`solution`: x of every
    variable, the slacks s) stays for the caller; `rows[name]` is a block's row range; `fresh_solves`
    counts solver set-ups (the first and every retry).
    """

    def __init__(self, structure: Structure, label: str = 'SOCO'):
        s = self.structure = structure
        self.label = label
        c = self.columns = layout(s)
        blocks = [rows for rows in (build(s, c) for build in ROWS) if rows is not None]
        n_rows = sum(rows.size for rows in blocks)
        n_cols = max(part.stop for part in c.values() if isinstance(part, slice))
        self.shape = (n_rows, n_cols)
        self._flat = self._allocate(blocks)
        self.A = self._flat[:n_rows * n_cols].reshape(self.shape, order='F')
        self.b, self.q = np.zeros(n_rows), np.zeros(n_cols)
        entries, self.rows, fills, self.cones, start = [], {}, [], [], 0
        for rows in blocks:
            entries += [self._entries(term, start) for term in rows.terms]
            view = (self.A[start:start + rows.size], self.b[start:start + rows.size])
            if rows.constant is not None:
                rows.constant(view[0])
            fills.append((rows.consumes, rows.fill) + view)
            self.rows[rows.name] = slice(start, start + rows.size)
            if rows.cone == NONNEGATIVE and self.cones and isinstance(self.cones[-1], int):
                self.cones[-1] += rows.size            # consecutive nonnegative blocks: one cone
            else:
                self.cones.append(rows.size if rows.cone == NONNEGATIVE
                                  else clarabel.SecondOrderConeT(rows.size))
            start += rows.size
        self.cones = [clarabel.NonnegativeConeT(cone) if isinstance(cone, int) else cone
                      for cone in self.cones]
        self.fills = [fill[1:] for fill in sorted(fills, key=lambda fill: fill[0])]   # consumers last
        row, col, position = (np.concatenate(part) for part in zip(*entries))
        order = np.lexsort((row, col))                              # CSC: by column, then row
        if len(np.unique(col * n_rows + row)) != len(row):
            raise RuntimeError('cone program: two row blocks set the same entry of A')
        self.index, self.indices = position[order], row[order].astype(np.int64)
        self.indptr = np.searchsorted(col[order], np.arange(n_cols + 1)).astype(np.int64)
        self.data = np.empty(len(self.index))
        self.C, self.S = c['C'].array, c['S'].array
        self.GH, self.LH = self.C[:, 1:], self.S[:, 1:]
        self.P = sparse.csc_matrix((n_cols, n_cols))
        self.settings = clarabel_settings()
        self.solver, self.solution, self.fresh_solves = None, None, 0
        self._objective, self._q_pending = None, False     # the (α, reduced) q was built for

    def _allocate(self, blocks) -> np.ndarray:
        """The gather buffer: A (Fortran order), then every Work of the blocks' terms (views into it)."""
        works = list({id(work): work for work in [self.columns['C'], self.columns['S']] + [
            term.source[0] for rows in blocks for term in rows.terms if term.source]}.values())
        offset = self.shape[0] * self.shape[1]
        flat = np.zeros(offset + sum(w.shape[0] * w.shape[1] for w in works))
        for work in works:
            size = work.shape[0] * work.shape[1]
            work.array, work.offset = flat[offset:offset + size].reshape(work.shape, order='F'), offset
            offset += size
            for view in (work.array, work.array[:, 1:]):   # LAPACK must factorise them where they are
                if view.size and not np.shares_memory(dgeqrf(view, overwrite_a=True)[0], flat):
                    raise RuntimeError('scipy dgeqrf did not factorise a work buffer in place')
        return flat

    def _entries(self, term: Term, start: int):
        """(row, column, position in the gather buffer) of a term's pattern entries."""
        i, j = np.nonzero(term.mask)
        row, col = start + term.first + i, self.columns[term.variable].start + j
        if term.source is None:
            return row, col, row + col * self.shape[0]
        work, r0, c0 = term.source
        return row, col, work.offset + (r0 + i) + (c0 + j) * work.shape[0]

    def load(self, t: Tick) -> None:
        """A's values, b and q of one tick, in the preallocated buffers."""
        s = self.structure
        self.C[:, 0], self.S[:, 0] = t.e_c, t.e_s
        if s.free is None:
            np.matmul(t.G, t.T, out=self.GH)
            np.matmul(t.L, t.T, out=self.LH)
            self.GH *= t.dt
            self.LH *= t.dt
        elif s.m == 6:
            np.multiply(t.G, t.dt, out=self.GH)
            np.multiply(t.L, t.dt, out=self.LH)
        else:
            np.multiply(t.G[:, s.free], t.dt, out=self.GH)
            np.multiply(t.L[:, s.free], t.dt, out=self.LH)
        t.C, t.S, t.GH, t.LH = self.C, self.S, self.GH, self.LH
        for fill, A, b in self.fills:
            fill(A, b, t)
        if (t.alpha, t.reduced) != self._objective:    # q changes with α and the phase only
            self._objective, self._q_pending = (t.alpha, t.reduced), True
            objective(s, self.columns, self.q, t)
        np.take(self._flat, self.index, out=self.data)

    def solve(self, t: Tick):
        """(x times σ as a list, iterations) of one tick; ControlFailure when Clarabel does not solve it."""
        self.load(t)
        try:
            solution = self._persistent()
            if solution.status != clarabel.SolverStatus.Solved:
                solution = self._fresh()
        except Exception as exc:  # whatever the binding raises, compute() must not
            self.solver = None
            raise ControlFailure('solver_failed', f'Clarabel raised {type(exc).__name__}: {exc}') from exc
        status = solution.status
        if status != clarabel.SolverStatus.Solved:
            if status in _INFEASIBLE:
                raise ControlFailure('infeasible',
                                     f'{self.label} infeasible at λ={t.lam} (Clarabel: {status})')
            raise ControlFailure('solver_failed', f'Clarabel did not solve the {self.label} tick: {status}')
        self.solution = solution
        sigma, m = t.sigma, self.structure.m
        return [v * sigma for v in solution.x[:m]], solution.iterations

    def value(self, variable: str) -> float:
        """The last solution's value of a scalar variable (e.g. 'rho')."""
        return self.solution.x[self.columns[variable].start]

    def min_slack(self, *names: str) -> float:
        """The smallest slack of the last solution over the named blocks (inf if none is present)."""
        parts = [self.solution.s[self.rows[name]] for name in names if name in self.rows]
        return min((min(part) for part in parts if len(part)), default=math.inf)

    def push(self) -> None:
        """Hand the loaded values to the persistent solver (q only when α or the phase changed; lists
        cross into Clarabel about twice as fast as arrays)."""
        if self._q_pending:
            self._q_pending = False
            self.solver.update(A=self.data.tolist(), b=self.b.tolist(), q=self.q.tolist())
        else:
            self.solver.update(A=self.data.tolist(), b=self.b.tolist())

    def _persistent(self):
        if self.solver is None:
            return self._fresh()
        self.push()
        return self.solver.solve()

    def _fresh(self):
        self.fresh_solves += 1
        A = sparse.csc_matrix((self.data.copy(), self.indices, self.indptr), shape=self.shape)
        self.solver = clarabel.DefaultSolver(self.P, self.q.copy(), A, self.b.copy(), self.cones,
                                             self.settings)
        self._q_pending = False
        return self.solver.solve()
