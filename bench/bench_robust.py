"""Robust SOCO's tick against nominal SOCO's on the same runs, and socovs-sweep's scaling (issue #9).

`python -m bench.run_all bench.bench_robust`:
- tick: closed loops on the paper camera and square (exact projections, exact rigid-body motion),
  driven by robust SOCO (the model of docs/robustness.md); at every tick both controllers answer the
  same measurement, taking turns at being first; times are time.perf_counter around `compute()`.
  Target: robust / nominal median ≤ 1.5x. The ticks on which robust SOCO's twist is nominal SOCO's
  stretched (core.robust_soco: the nominal direction passed) are counted; the others were solved by the
  robust program.
- tick in joint space: exact closed loops of the A255 cases (ARM_CASES: true projections, the joints
  integrated exactly) driven by robust joint-space SOCO with the bounds of config/sweeps/
  a255_robust_1000.yaml, nominal joint-space SOCO answering the same measurements. Same target.
- sweep: SWEEP_TASKS tasks of config/sweeps/robustness_1000.yaml in this process (workers=1), then on
  a process pool with one worker per core; throughput in tasks/s, per core. Target: the pool's
  throughput ≥ 1.7x the single process's on 2 cores (≥ 0.85 x cores in general).
"""
import os
import time

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import integrate_twist, points_in_frame, transform_from_xyz_rpy_deg
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ControllerConfig, ServoGoal, ServoMeasurement
from socovs_ros.core.uncertainty import Uncertainty
from socovs_ros.tools.sweep import load_spec
from socovs_ros.tools.sweep_cli import run_all

CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
SQUARE = np.array([[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]])
MODEL = Uncertainty(focal_rel=0.1, principal_px=20.0, depth_rel=0.2, noise_px=1.0)
BOUNDS = (10.0, 10.0, 500.0, 500.0)
#: (name, start (xyz, rpy deg), goal, image bounds): the paper's cases 1, 3, 2 and 4
RUNS = (
    ('case 1, general 6-DOF', ([-0.4, 0.0, -2.1], [8, 6, 70]), ([0, 0, -1.5], [0, 0, 0]), None),
    ('case 3, 179°', ([0, 0, -1.5], [0, 0, 179]), ([0, 0, -1.5], [0, 0, 0]), None),
    ('case 2, 90° at the border', ([-0.001, 0.001, -1.025], [0, 0, 90]), ([0.001, 0.001, -1.025], [0, 0, 0]),
     BOUNDS),
    ('case 4, 179° at the border', ([-0.001, -0.001, -1.042], [0, 0, 179]),
     ([0.001, 0.001, -1.042], [0, 0, 0]), BOUNDS),
)
TICKS_PER_RUN = 400
ARM_CASES = ('a255_border_rot90', 'a255_exp3_rot60', 'a255_exp1_translation')
#: the robust bounds of config/sweeps/a255_robust_1000.yaml
ARM_MODEL = Uncertainty(focal_rel=0.01, principal_px=2.0, depth_rel=0.05, noise_px=0.3, latency_s=0.02,
                        hand_eye_deg=0.5, hand_eye_m=0.002, joint_rad=0.002)
ARM_TICKS = 300
SPEC = 'config/sweeps/robustness_1000.yaml'
#: enough tasks that the last, slowest ones do not leave a core idle for a large part of the run (with
#: 24: 1.57x on a quiet machine, 96: 2.14x)
SWEEP_TASKS = 96


def seen(T) -> ServoMeasurement:
    in_camera = points_in_frame(T, SQUARE)
    return ServoMeasurement(CAMERA.project(in_camera), in_camera[:, 2], T)


def takes_nominal_direction(robust, nominal) -> bool:
    """Whether a robust twist is the nominal twist stretched (κ ≥ 1): the tick's nominal direction passed."""
    r, n = np.asarray(robust, dtype=float), np.asarray(nominal, dtype=float)
    kappa = float(r @ n) / max(float(n @ n), 1e-300)
    return kappa >= 1.0 - 1e-12 and np.linalg.norm(r - kappa * n) <= 1e-9 * np.linalg.norm(r)


def tick_times():
    """{name: (robust µs list, nominal µs list, statuses, ticks on the nominal direction)} over the RUNS."""
    out = {}
    for name, start, goal, bounds in RUNS:
        goal_pose = transform_from_xyz_rpy_deg(*goal)
        g = seen(goal_pose)
        controllers = [make_controller(ControllerConfig(image_bounds=bounds, uncertainty=u), CAMERA)
                       for u in (MODEL, None)]
        for c in controllers:
            c.set_goal(ServoGoal(g.features_px, g.depths_m, goal_pose))
        T = transform_from_xyz_rpy_deg(*start)
        times, statuses, stretched = ([], []), [], 0
        for k in range(TICKS_PER_RUN):
            outs = take_turns(controllers, seen(T), k, times)
            statuses.append(outs[0].status)
            stretched += takes_nominal_direction(outs[0].twist, outs[1].twist)
            T = integrate_twist(T, outs[0].twist, 0.1)
        out[name] = (*times, statuses, stretched)
    return out


def take_turns(controllers, m, k: int, times):
    """Both controllers' outputs on one measurement, first in turn; their compute() µs appended to times."""
    outs = [None, None]
    for i in ((0, 1) if k % 2 else (1, 0)):
        begin = time.perf_counter()
        outs[i] = controllers[i].compute(m)
        times[i].append((time.perf_counter() - begin) * 1e6)
    return outs


def arm_tick_times():
    """{case: (robust µs, nominal µs, statuses, ticks on the nominal direction)} in joint space."""
    out = {}
    for case in ARM_CASES:
        scenario = load_scenario(f'config/cases/{case}.yaml')
        arm = scenario.robot
        controllers = [make_controller(scenario.controller.replace(uncertainty=u), scenario.camera,
                                       arm.model) for u in (ARM_MODEL, None)]
        goal = points_in_frame(scenario.desired_pose, scenario.target_points)
        for c in controllers:
            c.set_goal(ServoGoal(scenario.camera.project(goal), goal[:, 2], scenario.desired_pose))
        q, times, statuses, stretched = arm.initial_joints.copy(), ([], []), [], 0
        for k in range(ARM_TICKS):
            T = arm.camera_pose(q)
            local = points_in_frame(T, scenario.target_points)
            m = ServoMeasurement(scenario.camera.project(local), local[:, 2], T, q)
            outs = take_turns(controllers, m, k, times)
            statuses.append(outs[0].status)
            stretched += takes_nominal_direction(outs[0].joint_velocities, outs[1].joint_velocities)
            q = q + outs[0].joint_velocities * scenario.dt
        out[f'A255 joint space, {case}'] = (*times, statuses, stretched)
    return out


def sweep_throughput():
    """(tasks/s in one process, tasks/s on the pool, workers, CPU s per task single, pool, load average).

    CPU time (this process and its children, os.times) says whether the pool adds work; the wall-time
    ratio says whether it scales, which needs the cores to be free (the 1-minute load average is printed).
    """
    spec = load_spec(SPEC, SWEEP_TASKS)
    workers = os.cpu_count() or 1
    rates, cpu = [], []
    for n in (1, workers):
        begin, before = time.perf_counter(), os.times()
        run_all(spec, n)
        after = os.times()
        rates.append(SWEEP_TASKS / (time.perf_counter() - begin))
        cpu.append(sum(getattr(after, k) - getattr(before, k)
                       for k in ('user', 'system', 'children_user', 'children_system')) / SWEEP_TASKS)
    return rates[0], rates[1], workers, cpu[0], cpu[1], os.getloadavg()[0]


def run():
    """(markdown report, targets met)."""
    ticks, arm = tick_times(), arm_tick_times()
    robust = np.concatenate([np.array(r) for r, _, _, _ in ticks.values()])
    nominal = np.concatenate([np.array(n) for _, n, _, _ in ticks.values()])
    ratio = np.median(robust) / np.median(nominal)
    arm_ratio = np.median(np.concatenate([r for r, _, _, _ in arm.values()])) / \
        np.median(np.concatenate([n for _, n, _, _ in arm.values()]))
    single, pool, workers, cpu_single, cpu_pool, load = sweep_throughput()
    scaling = pool / single
    checks = {'robust / nominal SOCO tick ≤ 1.5x (median)': ratio <= 1.5,
              'joint space: robust / nominal SOCO tick ≤ 1.5x (median)': arm_ratio <= 1.5,
              f'sweep pool ≥ {0.85 * workers:.2f}x one process': scaling >= 0.85 * workers}
    ticks.update(arm)
    rows = [f'| {name} | {np.median(r):.0f} | {np.median(n):.0f} | {np.median(r) / np.median(n):.2f}x | '
            f'{np.percentile(r, 90):.0f} / {np.percentile(n, 90):.0f} | {k} | {sum(s != "ok" for s in st)} |'
            for name, (r, n, st, k) in ticks.items()]
    lines = [
        '## Robust SOCO (bench/bench_robust.py)', '',
        f'{TICKS_PER_RUN} ticks per run driven by robust SOCO (focal 10%, principal point 20 px, depth 20%, '
        'noise 1 px); both controllers answer the same measurement every tick, in turn first.', '',
        '| run | robust median µs | nominal median µs | ratio | p90 robust / nominal µs '
        '| ticks on the nominal direction | robust non-ok ticks |',
        '|---|---|---|---|---|---|---|',
        *rows, '',
        f'- all runs: robust {np.median(robust):.0f} µs (p99 {np.percentile(robust, 99):.0f}), nominal '
        f'{np.median(nominal):.0f} µs (p99 {np.percentile(nominal, 99):.0f}): **{ratio:.2f}x** '
        '(target ≤ 1.5)',
        f'- the A255 in joint space ({ARM_TICKS} ticks per case, the bounds of a255_robust_1000.yaml): '
        f'**{arm_ratio:.2f}x** (target ≤ 1.5)',
        f'- sweep ({SWEEP_TASKS} tasks of {SPEC}): one process {single:.2f} tasks/s, pool of {workers} '
        f'{pool:.2f} tasks/s ({pool / workers:.2f} per core): **{scaling:.2f}x** (target ≥ '
        f'{0.85 * workers:.2f}); CPU per task {cpu_single:.2f} s in one process, {cpu_pool:.2f} s on the '
        f'pool (the pool adds {cpu_pool / cpu_single - 1:+.0%} work); 1-minute load average {load:.1f} on '
        f'{workers} cores (above {workers - 1}, the cores were not free: the wall ratio cannot show scaling)',
        '',
        *(f'- {"met" if v else "**NOT met**"}: {k}' for k, v in checks.items()), '']
    return '\n'.join(lines), all(checks.values())


if __name__ == '__main__':
    report, _ = run()
    print(report)
