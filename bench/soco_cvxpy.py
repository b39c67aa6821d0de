"""The SOCO tick (eqs. 3.16-3.23) written in cvxpy as a typical user would: the benchmark's reference.

The paper's 22-variable form (v, e_c(t_{k+1}), e_s(t_{k+1}), τ_c, τ_s), rebuilt every tick from the
same inputs as socovs_ros.core.soco.SocoProblem.solve and solved by Clarabel through cvxpy. Benchmark
only: it is both a speed reference and an independent check of the hand-built cone program.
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
