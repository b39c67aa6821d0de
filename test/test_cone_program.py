"""The one cone-program builder (core.cone_program) against the two it replaces, on recorded ticks.

Every solve of the old programs (core.soco.SocoProblem, core.robust_soco.RobustSocoProblem) is recorded
during real closed loops: the paper's cases, nominal and robust (noise, latency, velocity limits: the
reduced-rate phase), and the A255 cases in joint space (the joint box, the camera velocity rows, the
fastest feasible decrease of `rate_variable`). Each old program's sequence of ticks is then replayed on
one new program (the same persistent-solver history), and the two must agree:
- the same status on every tick;
- nominal programs (camera and joint space, with and without rate_variable) are the same program: the
  same x to 1e-8 relative, the same achieved rate;
- robust programs differ in (3.20)'s form (QR-compressed here, a dense projector there), so they agree
  to the solver's tolerances (feasibility 1e-7 on bounds up to VISIBILITY_CAP/w ~ 4e3, duality gap
  1e-6): the same ρ to 2e-4, the same objective (3.16) to 5e-4 relative, and on reduced-rate ticks the
  same ρ + ε(α τ_c + τ_s) to 2e-4.
"""
import numpy as np
import pytest

from socovs_ros.core import robust_soco, soco
from socovs_ros.core.cone_program import ConeProgram, Structure, Tick
from socovs_ros.core.controllers import ControlFailure
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

MODEL = 'controller.uncertainty={focal_rel: 0.1, principal_px: 20.0, depth_rel: 0.2, noise_px: 1.0%s}'
LIMITED = 'velocity_limits={linear: %g, angular: %g}'
RUNS = [(case, []) for case in ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
                                'case5_ibvs_local_minimum', 'case6_noncoplanar', 'case7_noisy_miscalibrated',
                                'a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60',
                                'a255_border_rot90', 'a255_border_rot90_far')]
RUNS += [('case2_rot90_border', [MODEL % '', 'noise_px=1.0']),
         ('case4_rot180_border', [MODEL % ', latency_s: 0.1', 'latency_s=0.1']),
         ('case3_rot180', [LIMITED % (0.02, 0.1), 'controller.lambda=0.9']),
         ('a255_exp3_rot60', [LIMITED % (0.01, 0.05), 'controller.lambda=0.95']),
         ('a255_border_rot90', ['controller.lambda=0.9'])]
MAX_STEPS = 250


@pytest.fixture(scope='module')
def records(monkeypatch_module):
    """(program id, kind, constructor arguments, tick arguments, status, result, rate) of every solve."""
    out = []
    for cls, kind in ((soco.SocoProblem, 'nominal'), (robust_soco.RobustSocoProblem, 'robust')):
        monkeypatch_module.setattr(cls, '__init__', _recording_init(cls.__init__, kind))
        monkeypatch_module.setattr(cls, 'solve', _recording_solve(cls.solve, out))
    for case, overrides in RUNS:
        simulate(load_scenario(f'config/cases/{case}.yaml', overrides + [f'max_steps={MAX_STEPS}']))
    return out


@pytest.fixture(scope='module')
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def _recording_init(init, kind):
    serial = iter(range(10 ** 9))

    def recording(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.recorded, self.serial = (kind, args, kwargs), (kind, next(serial))
    return recording


def _recording_solve(solve, out):
    def recording(self, *args, **kwargs):
        try:
            result = solve(self, *args, **kwargs)
        except ControlFailure as exc:
            out.append((self.serial, self.recorded, args, kwargs, exc.status, None, None))
            raise
        out.append((self.serial, self.recorded, args, kwargs, 'ok', result, getattr(self, 'rate', None)))
        return result
    return recording


def _blocked(interleaved):
    """[hi_0, -lo_0, hi_1, ...] -> [hi; -lo]."""
    return None if interleaved is None else np.concatenate((interleaved[0::2], interleaved[1::2]))


def _nominal(ctor_args, ctor_kwargs, args):
    names = ('n_points', 'm', 'bounded', 'image_bounds', 'twist_rows', 'free', 'x_bounds', 'rate_variable')
    p = dict(zip(names, ctor_args), **ctor_kwargs)
    bounded, free, rate = list(p['bounded']), p.get('free'), p.get('rate_variable', False)
    tick = args[:11]
    if free is not None:
        free = tuple(int(f) for f in free)
        structure = Structure(p['n_points'], p['m'], free, p.get('image_bounds'),
                              tuple(free[j] for j in bounded))
        return structure, Tick(*tick, twist_bounds=_blocked(p['x_bounds']) if bounded else None)
    T, x_bounds, x_cap, twist_bounds = (list(args[11:]) + [None] * 4)[:4]
    structure = Structure(p['n_points'], p['m'], None, p.get('image_bounds'),
                          tuple(int(r) for r in p.get('twist_rows', ())), joint_box=bool(bounded), rate=rate,
                          rate_epsilon=soco.JOINT_RATE_EPSILON if rate else 1.0)
    return structure, Tick(*tick, T=T, x_bounds=_blocked(x_bounds), x_cap=x_cap, twist_bounds=twist_bounds,
                           reduced=rate)


def _robust(ctor_args, ctor_kwargs, args, reduced):
    names = ('n_points', 'T', 'v_lower', 'v_upper', 'image_bounds', 'delayed')
    p = dict(zip(names, ctor_args), **ctor_kwargs)
    T = np.asarray(p['T'])
    free = tuple(int(np.flatnonzero(T[:, j])[0]) for j in range(T.shape[1]))
    upper, lower = np.asarray(p['v_upper'], float), np.asarray(p['v_lower'], float)
    bounded = np.flatnonzero(np.any(T != 0.0, axis=1) & np.isfinite(upper))
    structure = Structure(p['n_points'], T.shape[1], free, p.get('image_bounds'), tuple(bounded.tolist()),
                          rate=True, robust=True, delayed=p.get('delayed', False),
                          rate_epsilon=robust_soco.REDUCED_RATE_EPSILON)
    e_c, e_s, G, L, R, s, D, sigma, degenerate, dt, lam, w, alpha, noise_px = args
    return structure, Tick(e_c, e_s, G, L, s, sigma, degenerate, dt, lam, w, alpha, R=R, D=D,
                           noise_px=noise_px, twist_bounds=np.concatenate((upper[bounded], -lower[bounded])),
                           reduced=reduced)


def line_objective(structure, tick, x_unit):
    """α ‖A_{e_c} G d‖ + ‖A_{e_s} L d‖ of a unit-σ x, evaluated here (neither program's form)."""
    T = tick.T if structure.free is None else np.eye(6)[:, list(structure.free)]
    d = T @ x_unit * tick.dt

    def off_line(u, v):
        uu = float(u @ u)
        return float(np.linalg.norm(v - u * (u @ v) / uu)) if uu > 1e-24 else float(np.linalg.norm(v))
    return tick.alpha * off_line(tick.e_c, tick.G @ d) + off_line(tick.e_s, tick.L @ d)


def replay(records):
    """Each recorded tick on a new program, in the old programs' order: dicts of old and new outcomes."""
    programs, rows = {}, []
    for pid, (kind, ctor_args, ctor_kwargs), args, kwargs, status, result, rate in records:
        if kind == 'nominal':
            structure, tick = _nominal(ctor_args, ctor_kwargs, args)
        else:
            structure, tick = _robust(ctor_args, ctor_kwargs, args, kwargs['reduced'])
        program = programs.get(pid)
        if program is None or program.structure != structure:
            program = programs[pid] = ConeProgram(structure)
        row = dict(kind=kind, structure=structure, tick=tick, old=status)
        try:
            x, _ = program.solve(tick)
            row['new'] = 'ok'
        except ControlFailure as exc:
            row['new'] = exc.status
        if status == 'ok' and row['new'] == 'ok':
            rho = program.value('rho') if structure.rate else None
            if kind == 'nominal':
                row.update(x_old=np.asarray(result[0]) / tick.sigma, x_new=np.asarray(x) / tick.sigma,
                           rate_old=rate, rate_new=None if rho is None else tick.lam + max(0.0, rho))
            else:
                row.update(x_old=np.asarray(result[0])[list(structure.free)],
                           x_new=np.asarray(x) / tick.sigma, rate_old=result[2], rate_new=max(0.0, rho))
        rows.append(row)
    return rows


def test_the_new_builder_gives_the_old_programs_solutions_on_recorded_ticks(records):
    rows = replay(records)
    kinds = {(r['kind'], r['structure'].free is None, r['structure'].rate, r['tick'].reduced, r['old'])
             for r in rows}
    # every variant was exercised: camera and joint space, the boxes, rate_variable, robust and reduced
    assert {('nominal', False, False, False, 'ok'), ('nominal', True, False, False, 'ok'),
            ('nominal', True, True, True, 'ok'), ('robust', False, True, False, 'ok'),
            ('robust', False, True, True, 'ok'), ('nominal', False, False, False, 'infeasible')} <= kinds
    assert any(r['structure'].joint_box and r['structure'].twist_rows for r in rows)
    assert any(r['structure'].delayed for r in rows)
    mismatched = [(r['kind'], r['old'], r['new']) for r in rows if r['old'] != r['new']]
    assert not mismatched, mismatched[:5]
    for r in rows:
        if 'x_old' not in r:
            continue
        structure, tick, x_old, x_new = r['structure'], r['tick'], r['x_old'], r['x_new']
        if r['kind'] == 'nominal':
            assert np.abs(x_new - x_old).max() <= 1e-8 * max(1.0, np.abs(x_old).max())
            if structure.rate:
                assert abs(r['rate_new'] - r['rate_old']) <= 1e-8
            continue
        assert abs(r['rate_new'] - r['rate_old']) <= 2e-4
        old, new = line_objective(structure, tick, x_old), line_objective(structure, tick, x_new)
        if tick.reduced:
            epsilon = structure.rate_epsilon
            assert abs((r['rate_new'] + epsilon * new) - (r['rate_old'] + epsilon * old)) <= 2e-4
        else:
            assert abs(new - old) <= 5e-4 * (1.0 + old)
