"""Per-tick cost of the SOCO controller against the classical IBVS law and the same SOCO in cvxpy.

One run, side by side on the same closed-loop data (`python -m bench.bench_controller`):
- SOCO: `SocoController.compute()` (checks, errors, G_c, L, the cone program built in place and solved
  by a persistent Clarabel solver), timed with time.perf_counter around the call;
- the IBVS law -gain·L⁺e on the same measurement (L by the same `servo_interaction_matrix`, numpy pinv),
  and, for reference, the whole `IbvsController.compute()`;
- the same SOCO tick written in cvxpy as a typical user would (bench/soco_cvxpy.py, Clarabel backend),
  on every CVXPY_EVERY-th tick, which also cross-checks the hand-built program (objective values).
The closed loops are exact: true projections of the paper's camera and ±0.25 m square, exact rigid-body
integration of the SOCO twist. The three timed calls take turns at being first in a tick, so that none
profits systematically from the caches the one before it warmed. Then 10,000 more SOCO ticks (runs
repeated, a fresh solver per run) under tracemalloc, for the memory check, and the robustness loops:
ROBUSTNESS_TICKS ticks each, on to the noise floor of the exact simulation (where the σ-scaled bounds are
largest), with noise and a miscalibrated camera, limits, masked axes, bounds. Targets: SOCO median ≤ 2x
the IBVS law, ≥ 10x faster than cvxpy, no solver failure, memory flat.
"""
import math
import resource
import sys
import time
import tracemalloc
import warnings

import numpy as np

from bench.soco_cvxpy import soco_tick_cvxpy
from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.methods import make_controller
from socovs_ros.core.interaction import servo_interaction_matrix
from socovs_ros.core.pose import (integrate_twist, points_in_frame, pose_error, pose_jacobian, pose_vector,
                                  transform_from_xyz_rpy_deg)
from socovs_ros.core.servo import ControllerConfig, ServoGoal, ServoMeasurement
from socovs_ros.core.cone_program import Tick
from socovs_ros.core.soco import DEGENERATE_NORM

CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
SQUARE = np.array([[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]])
#: (name, initial pose, desired pose, extra config): poses (xyz m, [roll, pitch, yaw] deg) in the target frame
RUNS = (
    ('general 6-DOF', ([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0]), ([0.0, 0.0, -1.5], [0, 0, 0]), {}),
    ('179° about the optical axis', ([0.0, 0.0, -1.5], [0, 0, 179.0]), ([0.0, 0.0, -1.5], [0, 0, 0]), {}),
    ('90° at the border, bounds 10..500 px', ([0.0, 0.0, -1.05], [0, 0, 90.0]),
     ([0.0, 0.0, -1.05], [0, 0, 0]), {'image_bounds': (10.0, 10.0, 500.0, 500.0)}),
    ('limits 0.02 m/s, 0.1 rad/s, ωx = ωy = 0', ([0.2, -0.1, -1.9], [0, 0, 40.0]),
     ([0.0, 0.0, -1.5], [0, 0, 0]),
     {'linear_velocity_limit': 0.02, 'angular_velocity_limit': 0.1,
      'axis_mask': (True, True, True, False, False, True)}),
)
TICKS_PER_RUN = 900
BOUNDS = (10.0, 10.0, 500.0, 500.0)
MISCALIBRATED = CAMERA.with_intrinsics(fx=850.0, fy=1150.0, cx=230.0, cy=276.0)
#: (name, initial pose, desired pose, extra config, believed camera, uniform pixel noise ±): untimed loops of
#: ROBUSTNESS_TICKS ticks; every tick must be 'ok', except 'infeasible' at the noise floor of a noisy run
ROBUSTNESS_RUNS = (
    ('general 6-DOF', ([-0.4, 0.0, -2.1], [8, 6, 70]), ([0, 0, -1.5], [0, 0, 0]), {}, CAMERA, 0.0),
    ('179°', ([0, 0, -1.5], [0, 0, 179]), ([0, 0, -1.5], [0, 0, 0]), {}, CAMERA, 0.0),
    ('179°, pixel weight', ([0, 0, -1.5], [0, 0, 179]), ([0, 0, -1.5], [0, 0, 0]), {'feature_weight': 1.0},
     CAMERA, 0.0),
    ('90° at the border, bounds', ([0, 0, -1.05], [0, 0, 90]), ([0, 0, -1.05], [0, 0, 0]),
     {'image_bounds': BOUNDS}, CAMERA, 0.0),
    ('179° at the border, bounds', ([0, 0, -1.05], [0, 0, 179]), ([0, 0, -1.05], [0, 0, 0]),
     {'image_bounds': BOUNDS}, CAMERA, 0.0),
    ('±2 px noise, miscalibrated (case 7)', ([-0.4, 0.0, -2.1], [8, 6, 70]), ([0, 0, -1.5], [0, 0, 0]),
     {'image_bounds': (0.0, 0.0, 512.0, 512.0)}, MISCALIBRATED, 2.0),
    ('limits 0.02 m/s, 0.1 rad/s', ([0.2, -0.1, -1.9], [0, 0, 40]), ([0, 0, -1.5], [0, 0, 0]),
     {'linear_velocity_limit': 0.02, 'angular_velocity_limit': 0.1}, CAMERA, 0.0),
    ('ωx = ωy = 0', ([0.2, -0.1, -1.9], [0, 0, 40]), ([0, 0, -1.5], [0, 0, 0]),
     {'axis_mask': (True, True, True, False, False, True)}, CAMERA, 0.0),
    ('λ = 0.95, bounds', ([0.3, 0.2, -2.0], [-10, 5, -60]), ([0, 0, -1.5], [0, 0, 0]),
     {'image_bounds': (0.0, 0.0, 512.0, 512.0), 'error_reduction_rate': 0.95}, CAMERA, 0.0),
    ('λ = 0.95, limits 0.1 m/s, 0.5 rad/s', ([0.2, -0.1, -1.9], [0, 0, 40]), ([0, 0, -1.5], [0, 0, 0]),
     {'linear_velocity_limit': 0.1, 'angular_velocity_limit': 0.5, 'error_reduction_rate': 0.95},
     CAMERA, 0.0),
    ('λ = 0.9, ωx = ωy = 0, bounds', ([0.2, -0.1, -1.9], [0, 0, 40]), ([0, 0, -1.5], [0, 0, 0]),
     {'axis_mask': (True, True, True, False, False, True), 'error_reduction_rate': 0.9,
      'image_bounds': BOUNDS}, CAMERA, 0.0),
)
ROBUSTNESS_TICKS = 1500
CVXPY_EVERY = 10
MEMORY_TICKS = 10_000
#: memory is flat when, between tick 1,000 and the end, traced Python memory grows less than this ...
MAX_TRACED_GROWTH_BYTES = 64 * 1024
#: ... and the resident set less than this
MAX_RSS_GROWTH_BYTES = 4 * 1024 * 1024


def observe(T_target_camera):
    """True pixels and depths of the square seen from T_target_camera."""
    in_camera = points_in_frame(T_target_camera, SQUARE)
    return CAMERA.project(in_camera), in_camera[:, 2]


def goal_of(T_desired) -> ServoGoal:
    features, depths = observe(T_desired)
    return ServoGoal(features, depths, T_desired)


def ibvs_law(config, goal, m):
    """The classical IBVS law -gain·L⁺e, nothing else (no checks, no limits)."""
    L = servo_interaction_matrix(CAMERA, m.features_px, m.depths_m, goal.features_px, goal.depths_m,
                                 config.depth_mode)
    return -(config.gain / config.dt) * (np.linalg.pinv(L) @ (m.features_px - goal.features_px).reshape(-1))


def tick_data(config, goal, m):
    """(e_c, e_s, G_c, L) of a measurement, as SocoController computes them."""
    P = pose_vector(m.camera_pose)
    e_c = pose_error(P, pose_vector(goal.camera_pose))
    e_s = (m.features_px - goal.features_px).reshape(-1)
    L = servo_interaction_matrix(CAMERA, m.features_px, m.depths_m, goal.features_px, goal.depths_m,
                                 config.depth_mode)
    return e_c, e_s, pose_jacobian(P), L


def cvxpy_tick(controller, goal, m):
    """The same SOCO tick through cvxpy: (twist, objective)."""
    config = controller.config
    s_lo = s_hi = None
    if config.image_bounds is not None:
        u_min, v_min, u_max, v_max = config.image_bounds
        s_lo, s_hi = np.tile([u_min, v_min], len(SQUARE)), np.tile([u_max, v_max], len(SQUARE))
    lower, upper = config.velocity_box()
    return soco_tick_cvxpy(*tick_data(config, goal, m), m.features_px.reshape(-1), config.dt,
                           config.error_reduction_rate, controller.feature_weight, controller.alpha,
                           lower, upper, s_lo, s_hi)


def soco_objective(controller, goal, m, twist):
    """α d_c + d_s of eq. (3.9) for a twist: what both formulations minimise."""
    config = controller.config
    e_c, e_s, G, L = tick_data(config, goal, m)
    c_next = e_c + G @ twist * config.dt
    s_next = e_s + L @ twist * config.dt
    return controller.alpha * _off_line(e_c, c_next) + _off_line(e_s, s_next)


def _off_line(u, x):
    return float(np.linalg.norm(x - u * (u @ x) / (u @ u)))


def closed_loops():
    """Time SOCO, the IBVS law, IbvsController and (every CVXPY_EVERY-th tick) cvxpy on the SOCO loops."""
    times = {'soco': [], 'law': [], 'ibvs': [], 'soco_sub': [], 'cvxpy': []}
    statuses, iterations, objective_gaps, rows, inaccurate = {}, [], [], [], 0
    clock = time.perf_counter
    for name, (xyz0, rpy0), (xyz_d, rpy_d), extra in RUNS:
        config = ControllerConfig(**extra)
        soco = make_controller(config, CAMERA)
        ibvs = make_controller(config.replace(method='ibvs'), CAMERA)
        goal = goal_of(transform_from_xyz_rpy_deg(xyz_d, rpy_d))
        soco.set_goal(goal)
        ibvs.set_goal(goal)
        T = transform_from_xyz_rpy_deg(xyz0, rpy0)
        calls = {'soco': lambda m: soco.compute(m), 'law': lambda m: ibvs_law(config, goal, m),
                 'ibvs': lambda m: ibvs.compute(m)}
        order = list(calls)
        for tick in range(TICKS_PER_RUN):
            features, depths = observe(T)
            m = ServoMeasurement(features, depths, T)
            for name_call in order[tick % 3:] + order[:tick % 3]:     # each call first in turn
                start = clock()
                result = calls[name_call](m)
                times[name_call].append(clock() - start)
                if name_call == 'soco':
                    out = result
            statuses[out.status] = statuses.get(out.status, 0) + 1
            iterations.append(out.iterations)
            if tick % CVXPY_EVERY == 0 and out.status == 'ok':
                times['soco_sub'].append(times['soco'][-1])
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter('always')
                    start = clock()
                    twist, _ = cvxpy_tick(soco, goal, m)
                    times['cvxpy'].append(clock() - start)
                inaccurate += any('inaccurate' in str(w.message) for w in caught)
                mine, theirs = soco_objective(soco, goal, m, out.twist), soco_objective(soco, goal, m, twist)
                objective_gaps.append((mine - theirs) / max(1.0, abs(theirs)))
            T = integrate_twist(T, out.twist, config.dt)
        final = np.abs(observe(T)[0] - goal.features_px).max()
        rows.append(f'| {name} | {TICKS_PER_RUN} | {final:.3g} px | α = {soco.alpha:.1f} |')
    return times, statuses, iterations, objective_gaps, rows, inaccurate


def memory_check():
    """(traced growth, traced peak, RSS growth, failures) over MEMORY_TICKS SOCO ticks, runs repeated."""
    tracemalloc.start()
    failures, tick, baseline, rss0 = 0, 0, None, None
    while tick < MEMORY_TICKS:
        for name, (xyz0, rpy0), (xyz_d, rpy_d), extra in RUNS:
            soco = make_controller(ControllerConfig(**extra), CAMERA)
            goal = goal_of(transform_from_xyz_rpy_deg(xyz_d, rpy_d))
            soco.set_goal(goal)
            T = transform_from_xyz_rpy_deg(xyz0, rpy0)
            for _ in range(min(TICKS_PER_RUN, MEMORY_TICKS - tick)):
                features, depths = observe(T)
                out = soco.compute(ServoMeasurement(features, depths, T))
                failures += out.status != 'ok'
                T = integrate_twist(T, out.twist, soco.config.dt)
                tick += 1
                if tick == 1000:
                    baseline, rss0 = tracemalloc.get_traced_memory()[0], _rss_bytes()
            if tick >= MEMORY_TICKS:
                break
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return current - baseline, peak, _rss_bytes() - rss0, failures


def _rss_bytes() -> int:
    try:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * resource.getpagesize()
    except OSError:  # not Linux: the high-water mark instead
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _us(values, q=None):
    a = np.asarray(values) * 1e6
    return float(np.median(a)) if q is None else float(np.percentile(a, q))


def robustness():
    """(table rows, failures, iterations) of the ROBUSTNESS_RUNS loops (untimed)."""
    rng = np.random.default_rng(0)
    rows, failures, iterations = [], 0, []
    for name, (xyz0, rpy0), (xyz_d, rpy_d), extra, believed, noise in ROBUSTNESS_RUNS:
        soco = make_controller(ControllerConfig(**extra), believed)
        goal = goal_of(transform_from_xyz_rpy_deg(xyz_d, rpy_d))
        soco.set_goal(goal)
        T = transform_from_xyz_rpy_deg(xyz0, rpy0)
        statuses = {}
        for _ in range(ROBUSTNESS_TICKS):
            features, depths = observe(T)
            measured = features + rng.uniform(-noise, noise, features.shape) if noise else features
            out = soco.compute(ServoMeasurement(measured, depths, T))
            statuses[out.status] = statuses.get(out.status, 0) + 1
            iterations.append(out.iterations)
            T = integrate_twist(T, out.twist, soco.config.dt)
        allowed = ('ok', 'infeasible') if noise else ('ok',)
        failures += sum(n for status, n in statuses.items() if status not in allowed)
        retries = soco._problem.fresh_solves - 1
        final = np.abs(observe(T)[0] - goal.features_px).max()
        counts = ', '.join(f'{status} {n}' for status, n in statuses.items())
        rows.append(f'| {name} | {counts} | {retries} | {final:.2g} px |')
    return rows, failures, iterations


def run():
    """(markdown report, targets met)."""
    times, statuses, iterations, gaps, rows, inaccurate = closed_loops()
    traced, peak, rss, memory_failures = memory_check()
    robust_rows, robust_failures, robust_iterations = robustness()
    soco, law, ibvs = _us(times['soco']), _us(times['law']), _us(times['ibvs'])
    soco_sub, cvx = _us(times['soco_sub']), _us(times['cvxpy'])
    ratio_law, ratio_cvxpy = soco / law, cvx / soco_sub
    failures = sum(n for status, n in statuses.items() if status != 'ok') + memory_failures + robust_failures
    flat = traced < MAX_TRACED_GROWTH_BYTES and rss < MAX_RSS_GROWTH_BYTES
    checks = {'SOCO ≤ 2x the IBVS law (median)': ratio_law <= 2.0,
              'SOCO ≥ 10x faster than cvxpy (median)': ratio_cvxpy >= 10.0,
              'no solver failure (timed, memory and robustness runs)': failures == 0,
              f'memory flat over {MEMORY_TICKS:,} ticks': flat}
    ok = all(checks.values())
    cost, iterations_now = cost_breakdown()
    floor = cost['L (core.interaction)'] + cost['Clarabel solve()']
    lines = [
        '## Controller tick cost (bench/bench_controller.py)', '',
        f'{len(times["soco"])} closed-loop SOCO ticks (λ = 0.99, Δt = 0.1 s, the paper camera and square); '
        f'cvxpy on every {CVXPY_EVERY}th tick ({len(times["cvxpy"])} ticks). Times: time.perf_counter around '
        'each call, in µs; SOCO, the IBVS law and IbvsController take turns at being first in a tick.', '',
        '| run | ticks | final max feature error | |', '|---|---|---|---|', *rows, '',
        '| per tick | median µs | p99 µs |', '|---|---|---|',
        f'| SOCO `compute()` (persistent Clarabel, in-place update) | {soco:.0f} | '
        f'{_us(times["soco"], 99):.0f} |',
        f'| IBVS law -gain·L⁺e (servo_interaction_matrix + numpy pinv) | {law:.0f} | '
        f'{_us(times["law"], 99):.0f} |',
        f'| IbvsController `compute()` (with the checks and limits) | {ibvs:.0f} | '
        f'{_us(times["ibvs"], 99):.0f} |',
        f'| SOCO `compute()` on the cvxpy ticks | {soco_sub:.0f} | {_us(times["soco_sub"], 99):.0f} |',
        f'| SOCO in cvxpy (bench/soco_cvxpy.py, Clarabel) | {cvx:.0f} | {_us(times["cvxpy"], 99):.0f} |', '',
        f'- SOCO / IBVS law: **{ratio_law:.2f}x** (target ≤ 2); SOCO / IbvsController: {soco / ibvs:.2f}x',
        f'- cvxpy / SOCO: **{ratio_cvxpy:.1f}x** (target ≥ 10)',
        f'- Clarabel iterations per tick: median {np.median(iterations):.0f}, max {max(iterations)}',
        f'- controller statuses: {statuses}; memory run: {memory_failures} non-ok of {MEMORY_TICKS:,}',
        f'- objective α·d_c + d_s of the twist, hand-built minus cvxpy, relative: median '
        f'{np.median(gaps):.1e}, max {max(gaps):.1e} (≤ 0: the hand-built optimum is no worse); '
        f'cvxpy reported "inaccurate" on {inaccurate} of {len(times["cvxpy"])} ticks',
        f'- memory over {MEMORY_TICKS:,} ticks: traced Python growth after tick 1,000 '
        f'{traced / 1024:.1f} kB, '
        f'tracemalloc peak {peak / 1024:.0f} kB, RSS growth {rss / 1024:.0f} kB',
        '', *[f'- [{"x" if passed else " "}] {name}' for name, passed in checks.items()], '',
        f'Robustness: {len(ROBUSTNESS_RUNS)} untimed loops of {ROBUSTNESS_TICKS:,} ticks, on past '
        'convergence to the noise floor (exact simulation: errors down to 1e-6 px); "retries" are ticks that '
        'the persistent solver did not solve and a fresh solver did (or found infeasible). Clarabel '
        'iterations: median '
        f'{np.median(robust_iterations):.0f}, mean {np.mean(robust_iterations):.2f}, '
        f'max {max(robust_iterations)}.',
        '', '| loop | statuses | retries | final max feature error |', '|---|---|---|---|', *robust_rows, '',
        'Where one mid-run tick goes (general 6-DOF run, tick 300; parts timed round-robin, so each starts '
        f'with caches warmed by the others; median µs; {iterations_now} interior-point iterations):', '',
        '| part | µs | x IBVS law |', '|---|---|---|',
        *[f'| {name} | {us:.0f} | {us / cost["IBVS law"]:.2f} |' for name, us in cost.items()], '',
        f'The floor of the ratio: L and Clarabel\'s solve() alone, with nothing else in the tick (no checks, '
        f'no cone data, no update), {floor:.0f} µs = **{floor / cost["IBVS law"]:.2f}x** the IBVS law.', '',
    ]
    return '\n'.join(lines), ok


def tick_arguments(controller, goal, m):
    """The cone_program.Tick of a measurement, as SocoController._twist builds it."""
    config = controller.config
    e_c, e_s, G, L = tick_data(config, goal, m)
    w = controller.feature_weight
    norm2_c, norm2_s = float(e_c @ e_c), float(e_s @ e_s)
    degenerate = (norm2_c <= DEGENERATE_NORM ** 2, norm2_s <= DEGENERATE_NORM ** 2)
    return Tick(e_c, e_s, G, L, m.features_px.reshape(-1), math.sqrt(norm2_c + w * w * norm2_s), degenerate,
                config.dt, config.error_reduction_rate, w, controller.alpha,
                twist_bounds=controller._camera_bounds)


def cost_breakdown(repeats=300):
    """Median µs of each part of one mid-run SOCO tick, the parts timed round-robin (same load)."""
    config = ControllerConfig()
    controller = make_controller(config, CAMERA)
    goal = goal_of(transform_from_xyz_rpy_deg([0.0, 0.0, -1.5], [0, 0, 0]))
    controller.set_goal(goal)
    T = transform_from_xyz_rpy_deg([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])
    for _ in range(300):
        features, depths = observe(T)
        T = integrate_twist(T, controller.compute(ServoMeasurement(features, depths, T)).twist, config.dt)
    features, depths = observe(T)
    m = ServoMeasurement(features, depths, T)
    controller.compute(m)
    problem, goal_P, P = controller._problem, pose_vector(goal.camera_pose), pose_vector(T)
    tick = tick_arguments(controller, goal, m)
    L = tick.L
    parts = {
        'measurement checks': lambda: controller._check_measurement(m),
        'P and e_c (core.pose)': lambda: pose_error(pose_vector(T), goal_P),
        'G_c (core.pose.pose_jacobian)': lambda: pose_jacobian(P),
        'L (core.interaction)': lambda: servo_interaction_matrix(CAMERA, features, depths, goal.features_px,
                                                                 goal.depths_m),
        'cone data (3 QRs, b, gather)': lambda: problem.load(tick),
        'Clarabel update()': problem.push,
        'Clarabel solve()': problem.solver.solve,
        'IBVS law': lambda: ibvs_law(config, goal, m),
        'numpy pinv of L (in the IBVS law)': lambda: np.linalg.pinv(L),
        'compute() total': lambda: controller.compute(m),
    }
    samples = {name: [] for name in parts}
    clock = time.perf_counter
    for _ in range(repeats):
        for name, f in parts.items():
            start = clock()
            f()
            samples[name].append(clock() - start)
    cost = {name: float(np.median(v) * 1e6) for name, v in samples.items()}
    outside = ('IBVS law', 'numpy pinv of L (in the IBVS law)', 'compute() total')
    cost['rest of compute() (twist, limits, output)'] = cost['compute() total'] - sum(
        v for name, v in cost.items() if name not in outside)
    return cost, controller.compute(m).iterations


def main() -> int:
    report, ok = run()
    print(report)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
