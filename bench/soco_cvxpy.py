"""The SOCO tick (eqs. 3.16-3.23) written in cvxpy as a typical user would: the benchmark's reference.

`soco_tick_cvxpy`: the paper's 22-variable form (v, e_c(t_{k+1}), e_s(t_{k+1}), τ_c, τ_s), rebuilt every
tick from the same inputs as the controller's and solved by Clarabel through cvxpy: the speed reference of
bench_controller.py. `program_cvxpy`: every variant of core.cone_program (joint space, the boxes, the
fastest feasible decrease, robust), straight from the equations: the independent reference that
test/test_cone_program.py checks the builder against.
"""
import cvxpy as cp
import numpy as np


def line_projector(u: np.ndarray) -> np.ndarray:
    """A_u = I - uuᵀ/uᵀu, and I when u = 0."""
    uu = float(u @ u)
    if uu == 0.0:
        return np.eye(len(u))
    return np.eye(len(u)) - np.outer(u, u) / uu


def soco_tick_cvxpy(e_c, e_s, G, L, s, dt, lam, w, alpha, v_lower, v_upper, s_lo=None, s_hi=None):
    """(twist (6,), objective α τ_c + τ_s) of one SOCO tick; masked axes have v_lower = v_upper = 0."""
    v = cp.Variable(6)
    e_c_next = cp.Variable(6)
    e_s_next = cp.Variable(len(e_s))
    tau_c = cp.Variable()
    tau_s = cp.Variable()
    current = np.concatenate((e_c, w * e_s))
    constraints = [
        cp.norm(cp.hstack([e_c_next, w * e_s_next])) <= lam * np.linalg.norm(current),   # (3.17)
        e_s_next - L @ v * dt == e_s,                                                     # (3.18)
        e_c_next - G @ v * dt == e_c,                                                     # (3.19)
        cp.norm(line_projector(e_c) @ e_c_next) <= tau_c,                                 # (3.20)
        cp.norm(line_projector(e_s) @ e_s_next) <= tau_s,                                 # (3.21)
    ]
    lower, upper = np.asarray(v_lower, dtype=float), np.asarray(v_upper, dtype=float)
    fixed = lower == upper
    if fixed.any():
        constraints.append(v[np.flatnonzero(fixed)] == lower[fixed])
    for j in np.flatnonzero(~fixed):                                                      # (3.23)
        if np.isfinite(upper[j]):
            constraints.append(v[j] <= upper[j])
        if np.isfinite(lower[j]):
            constraints.append(v[j] >= lower[j])
    if s_lo is not None:                                                                  # (3.22)
        s_star = s - e_s
        constraints += [s_star + e_s_next >= np.minimum(s_lo, s), s_star + e_s_next <= np.maximum(s_hi, s)]
    problem = cp.Problem(cp.Minimize(alpha * tau_c + tau_s), constraints)
    problem.solve(solver=cp.CLARABEL)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or v.value is None:
        raise RuntimeError(f'cvxpy/Clarabel: {problem.status}')
    return np.asarray(v.value, dtype=float), float(problem.value)


def program_cvxpy(structure, tick):
    """(status 'ok' / 'infeasible', x over σ, ρ or None, objective) of core.cone_program's program for a
    Structure and Tick, written from the equations (no substitution tricks, no QR, no caps), over σ.

    With `robust` (R, G_R and D on x's coordinates, P = L T the pixel map of x): ‖E/σ + J x‖ + t_r ≤ λ
    (+ ρ), ‖[G_R; w R] y_e‖ ≤ t_r, y_e ≥ Δt |x|, y ≥ |D/σ + Δt x| and P (D/σ + Δt x) ± R y inside the
    noise-tightened, relaxed bounds. The test of the builder compares them.
    """
    s, t = structure, tick
    m, sigma, dt = s.m, t.sigma, t.dt
    T = t.T if s.free is None else np.eye(6)[:, list(s.free)]
    x, tau_c, tau_s = cp.Variable(m), cp.Variable(), cp.Variable()
    rho = cp.Variable() if s.rate else None
    d = dt * (T @ x)
    rate = t.lam + (rho if s.rate and t.reduced else 0.0)
    ahead = cp.hstack([t.e_c / sigma + t.G @ d, t.w * (t.e_s / sigma + t.L @ d)])
    constraints = [cp.norm(line_projector(t.e_c) @ (t.G @ d)) <= tau_c,                   # (3.20)
                   cp.norm(line_projector(t.e_s) @ (t.L @ d)) <= tau_s]                   # (3.21)
    P = t.L @ T
    if s.robust:
        y, t_r = cp.Variable(m), cp.Variable()
        y_e = cp.Variable(m) if s.delayed else y
        delta, step = t.D / sigma + dt * x, dt * x
        GR = np.zeros((6, m)) if t.GR is None else t.GR
        constraints += [cp.norm(ahead) + t_r <= rate,                                     # (3.17) robust
                        cp.norm(np.vstack((GR, t.w * t.R)) @ y_e) <= t_r,
                        y >= delta, y >= -delta, y_e >= step, y_e >= -step]
    else:
        constraints.append(cp.norm(ahead) <= rate)                                        # (3.17)
        delta = x * dt
    if s.image_bounds is not None:                                                        # (3.22)
        s_lo, s_hi = s.image_limits()
        nu = np.broadcast_to(t.noise_px, (2, len(t.s)))                                   # (upper, lower)
        hi, lo = s_hi - nu[0] - t.s, t.s - nu[1] - s_lo
        shift = P @ t.D / sigma if s.robust else 0.0
        worst = t.R @ y if s.robust else 0.0
        pending = t.R @ np.abs(t.D) / sigma if s.robust else 0.0
        # a coordinate already outside in the worst case (after the pending motion) may not move further out
        constraints += [P @ delta + worst <= np.maximum(hi / sigma, shift + pending),
                        -(P @ delta) + worst <= np.maximum(lo / sigma, -shift + pending)]
    rows = list(s.twist_rows)
    if rows:                                                                              # (3.23)
        nt = len(rows)
        constraints += [(T @ x)[rows] <= t.twist_bounds[:nt] / sigma,
                        -(T @ x)[rows] <= t.twist_bounds[nt:] / sigma]
    if s.joint_box:
        constraints += [x <= t.x_bounds[:m] / sigma, -x <= t.x_bounds[m:] / sigma]
    if s.rate:
        constraints += [rho >= 0.0, rho <= 1.0 - t.lam]
    lines = t.alpha * tau_c + tau_s
    objective = rho + s.rate_epsilon * lines if s.rate and t.reduced else lines
    problem = cp.Problem(cp.Minimize(objective), constraints)
    problem.solve(solver=cp.CLARABEL)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return 'infeasible', None, None, None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x.value is None:
        raise RuntimeError(f'cvxpy/Clarabel: {problem.status}')
    return 'ok', np.asarray(x.value, dtype=float), None if rho is None else float(rho.value), \
        float(problem.value)
