"""The one cone-program builder (core.cone_program) on recorded ticks of real closed loops.

Every solve of a program is recorded during real runs: the paper's cases, nominal and robust (noise,
latency, velocity limits: the reduced-rate phase), and the A255 cases in joint space (the joint box, the
camera velocity rows, the fastest feasible decrease of `rate_variable`). On those ticks:
- each row block is its equation: b - A z, with A from the derived pattern alone (what Clarabel gets),
  equals the constraint written out here for random z (a term missing from the pattern would drop
  entries);
- the program gives the solution of an independent formulation (bench/soco_cvxpy.program_cvxpy: cvxpy
  from the equations, without the substitution, the QR compression and the caps): the same status and
  the same optimum.
Before the two builders this one replaced (core.soco.SocoProblem, core.robust_soco.RobustSocoProblem)
were deleted, commit 42372da replayed every solve of theirs in these runs on this builder: the same
status on all 4,409 ticks, the same x to 6e-12 relative for the nominal programs (1.7e-9 with
rate_variable), and for the robust ones ρ to 1.9e-5 and the objective to the solver's tolerance.
"""
import numpy as np
import pytest
from scipy import sparse

from bench.soco_cvxpy import line_projector, program_cvxpy
from socovs_ros.core.cone_program import VELOCITY_CAP, VISIBILITY_CAP, ConeProgram, Tick
from socovs_ros.core.controllers import ControlFailure
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

#: robust SOCO's model bounds (controller parameters); + LATENCY when the controller is told the latency
MODEL = ['controller.uncertainty_focal_rel=0.1', 'controller.uncertainty_principal_px=20.0',
         'controller.uncertainty_depth_rel=0.2', 'controller.uncertainty_noise_px=1.0']
LATENCY = ['controller.uncertainty_latency_s=0.1']


def limited(linear, angular):
    """Overrides of the velocity box (3.23)."""
    return [f'controller.linear_velocity_limit={linear}', f'controller.angular_velocity_limit={angular}']


RUNS = [(case, []) for case in ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
                                'case5_ibvs_local_minimum', 'case6_noncoplanar', 'case7_noisy_miscalibrated',
                                'a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60',
                                'a255_border_rot90', 'a255_border_rot90_far')]
RUNS += [('case2_rot90_border', [*MODEL, 'noise_px=1.0']),
         ('case4_rot180_border', [*MODEL, *LATENCY, 'latency_s=0.1']),
         ('case3_rot180', [*limited(0.02, 0.1), 'controller.lambda=0.9']),
         ('a255_exp3_rot60', [*limited(0.01, 0.05), 'controller.lambda=0.95']),
         ('a255_border_rot90', ['controller.lambda=0.9']),
         ('a255_border_rot90', [*MODEL, 'controller.uncertainty_hand_eye_deg=1.0',
                                'controller.uncertainty_hand_eye_m=0.005',
                                'controller.uncertainty_joint_rad=0.002'])]
MAX_STEPS = 250
#: recorded ticks checked per variant (structure kind, reduced, status), evenly spaced over the runs
PER_VARIANT = 25
FIELDS = ('e_c', 'e_s', 'G', 'L', 's', 'sigma', 'degenerate', 'dt', 'lam', 'w', 'alpha', 'T', 'R', 'D',
          'noise_px', 'x_bounds', 'x_cap', 'twist_bounds', 'reduced')


@pytest.fixture(scope='module')
def ticks():
    """{variant: [(structure, tick, status), ...]}: a few ticks of each variant the runs solved."""
    recorded, solve = [], ConeProgram.solve

    def recording(self, tick):
        copy = Tick(*(_copy(getattr(tick, name)) for name in FIELDS[:-1]), reduced=tick.reduced,
                    GR=_copy(tick.GR),
                    tighten=None if tick.tighten is None else tuple(map(_copy, tick.tighten)))
        try:
            result = solve(self, tick)
        except ControlFailure as exc:
            recorded.append((self.structure, copy, exc.status))
            raise
        recorded.append((self.structure, copy, 'ok'))
        return result
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(ConeProgram, 'solve', recording)
        for case, overrides in RUNS:
            simulate(load_scenario(f'config/cases/{case}.yaml', overrides + [f'max_steps={MAX_STEPS}']))
    variants = {}
    for structure, tick, status in recorded:
        variants.setdefault(_variant(structure, tick, status), []).append((structure, tick, status))
    return {key: [found[i] for i in np.linspace(0, len(found) - 1, min(PER_VARIANT, len(found)), dtype=int)]
            for key, found in variants.items()}


def _copy(value):
    return value.copy() if isinstance(value, np.ndarray) else value


def _variant(structure, tick, status):
    space = 'joint' if structure.free is None else 'camera'
    kind = 'robust' if structure.robust else 'rate' if structure.rate else 'nominal'
    boxes = 'boxed' if structure.joint_box or structure.twist_rows else ''
    delayed, reduced = 'delayed' if structure.delayed else '', 'reduced' if tick.reduced else ''
    return space, kind, boxes, delayed, reduced, status


def test_the_runs_exercise_every_variant(ticks):
    variants = set(ticks)
    for wanted in [
            ('camera', 'nominal', '', '', '', 'ok'), ('camera', 'nominal', 'boxed', '', '', 'infeasible'),
            ('joint', 'nominal', '', '', '', 'ok'), ('joint', 'nominal', 'boxed', '', '', 'ok'),
            ('joint', 'rate', 'boxed', '', 'reduced', 'ok'), ('camera', 'robust', '', '', '', 'ok'),
            ('camera', 'robust', '', 'delayed', '', 'ok'),
            ('camera', 'robust', 'boxed', '', 'reduced', 'ok'), ('joint', 'robust', 'boxed', '', '', 'ok')]:
        assert wanted in variants, (wanted, sorted(variants))


def expected_rows(program, tick, z):
    """{block: (b - A z) as the constraint says it}, for the blocks present; SOC blocks as (t, ‖u‖)."""
    s, c, t = program.structure, program.columns, tick
    x, sigma = z[c['x']], tick.sigma
    T = t.T if s.free is None else np.eye(6)[:, list(s.free)]
    d = t.dt * (T @ x)
    part = {name: z[c[name]] for name in ('tau_c', 'tau_s', 'rho', 'y', 't_r', 'y_e') if name in c}
    rho = part['rho'][0] if 'rho' in part and t.reduced else 0.0
    t_r = part['t_r'][0] if s.robust else 0.0
    E = np.concatenate((t.e_c, t.w * t.e_s)) / sigma
    lines = [np.eye(len(u)) if degenerate else line_projector(u)
             for u, degenerate in ((t.e_c, t.degenerate[0]), (t.e_s, t.degenerate[1]))]
    ahead = E + np.concatenate((t.G @ d, t.w * (t.L @ d)))
    out = {'error_reduction': (t.lam + rho - t_r, np.linalg.norm(ahead)),
           'pose_line': (part['tau_c'][0], np.linalg.norm(lines[0] @ t.G @ d)),
           'image_line': (part['tau_s'][0], np.linalg.norm(lines[1] @ t.L @ d))}
    worst = 0.0
    P = t.L @ T                                   # the pixel map of x
    if s.robust:
        delta, step = t.D / sigma + t.dt * x, t.dt * x
        GR = np.zeros((6, s.m)) if t.GR is None else t.GR
        out['interaction_error'] = (part['t_r'][0], np.linalg.norm(np.vstack((GR, t.w * t.R)) @ part['y_e']))
        out['displacement'] = np.concatenate((part['y'] - delta, part['y'] + delta))
        if s.delayed:
            out['error_displacement'] = np.concatenate((part['y_e'] - step, part['y_e'] + step))
        worst = t.R @ part['y']
    if s.image_bounds is not None:
        s_lo, s_hi = s.image_limits()
        shift = P @ t.D if s.robust else 0.0
        cap = VISIBILITY_CAP / t.w + ((np.abs(P) + t.R) @ np.abs(t.D) / sigma if s.robust else 0.0)
        theta = (0.0, 0.0) if t.tighten is None else (t.tighten[0] / sigma, t.tighten[1] / sigma)
        nu = np.broadcast_to(t.noise_px, (2, len(t.s)))
        RD = t.R @ np.abs(t.D) if s.robust else 0.0      # the worst case of the pending motion alone
        hi = np.maximum((s_hi - nu[0] - t.s - shift - RD) / sigma, 0.0) + RD / sigma
        lo = np.maximum((t.s - nu[1] - s_lo + shift - RD) / sigma, 0.0) + RD / sigma
        hi, lo = np.minimum(hi - theta[0], cap), np.minimum(lo - theta[1], cap)
        out['visibility'] = np.concatenate((hi - t.L @ d - worst, lo + t.L @ d - worst))
    if s.twist_rows:
        v, nt = (T @ x)[list(s.twist_rows)], len(s.twist_rows)
        bounds = np.minimum(t.twist_bounds / sigma, VELOCITY_CAP / t.dt)
        out['velocity_box'] = np.concatenate((bounds[:nt] - v, bounds[nt:] + v))
    if s.joint_box:
        bounds = np.minimum(t.x_bounds / sigma, t.x_cap)
        out['joint_box'] = np.concatenate((bounds[:s.m] - x, bounds[s.m:] + x))
    if s.rate:
        out['rate_bound'] = np.array([part['rho'][0], 1.0 - t.lam - part['rho'][0]])
    return out


def test_each_row_block_is_its_equation_through_the_derived_pattern(ticks):
    rng = np.random.default_rng(0)
    for variant, found in ticks.items():
        for structure, tick, _ in found:
            program = ConeProgram(structure)
            program.load(tick)
            A = sparse.csc_matrix((program.data, program.indices, program.indptr), shape=program.shape)
            z = rng.normal(size=program.shape[1])
            got = program.b - A @ z
            expected = expected_rows(program, tick, z)
            assert set(expected) == set(program.rows), variant
            for name, rows in program.rows.items():
                value, want = got[rows], expected[name]
                if isinstance(want, tuple):   # a second-order cone: the scalar, and the norm of the rest
                    value, want = np.array([value[0], np.linalg.norm(value[1:])]), np.array(want)
                assert np.allclose(value, want, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(want).max())), \
                    (variant, name, value, want)


def test_the_program_has_the_optimum_of_an_independent_cvxpy_formulation(ticks):
    """The same status, and the same optimum (3.16) to the solvers' tolerances (ours: feasibility 1e-7 on
    bounds up to VISIBILITY_CAP/w ~ 4e3 after σ-scaling, duality gap 1e-6)."""
    for variant, found in ticks.items():
        for structure, tick, status in found:
            if tick.tighten is not None:   # core.visibility's re-solves: the formulation has no tightening
                continue
            program = ConeProgram(structure)
            try:
                program.solve(tick)
                ours = 'ok'
            except ControlFailure as exc:
                ours = exc.status
            theirs, _, rho, optimum = program_cvxpy(structure, tick)
            assert ours == theirs == status, variant
            if ours != 'ok':
                continue
            value = float(np.asarray(program.q) @ np.asarray(program.solution.x))
            assert abs(value - optimum) <= 1e-4 * (1.0 + abs(optimum)), (variant, value, optimum)
            if structure.rate and tick.reduced:
                assert abs(program.value('rho') - rho) <= 1e-4, (variant, program.value('rho'), rho)


def test_a_line_cone_whose_error_is_zero_is_the_norm_and_the_next_tick_forgets_it(ticks):
    """A_u = I for u ≈ 0 (R of M alone, partly in the spill rows when R[1:, 1:] of [u M] is short), then
    the same program on an ordinary tick: every block is its equation again."""
    rng = np.random.default_rng(1)
    for variant in (('camera', 'nominal', '', '', '', 'ok'), ('joint', 'nominal', 'boxed', '', '', 'ok'),
                    ('camera', 'robust', '', '', '', 'ok')):
        structure, tick, _ = ticks[variant][len(ticks[variant]) // 2]
        program = ConeProgram(structure)
        at_goal = Tick(*(_copy(getattr(tick, name)) for name in FIELDS[:-1]), reduced=tick.reduced)
        at_goal.e_c, at_goal.degenerate = np.zeros(6), (True, False)
        for t in (at_goal, tick):
            program.load(t)
            A = sparse.csc_matrix((program.data, program.indices, program.indptr), shape=program.shape)
            z = rng.normal(size=program.shape[1])
            got, want = program.b - A @ z, expected_rows(program, t, z)['pose_line']
            rows = got[program.rows['pose_line']]
            assert np.allclose([rows[0], np.linalg.norm(rows[1:])], want, rtol=1e-10), (variant, t.degenerate)
