"""Joint-space SOCO on the CRS-A255: its tick against camera-space SOCO, and the forward kinematics.

One run (`python -m bench.run_all bench.bench_joint_space`):
- forward kinematics plus the camera-frame Jacobian of the 5-joint A255 chain base_link -> tool0
  (`RobotModel.camera_jacobian`) against pinocchio's (`computeFrameJacobian`, LOCAL, after
  `framesForwardKinematics`: the same T and J) on the same random configurations, one call at a time,
  the two taking turns;
- the joint-space SOCO tick (`SocoController.compute()` with the robot model: FK, Jacobian and its SVD,
  the joint box, the cone program in q̇) against the camera-space SOCO tick (the ω_y mask, no robot) on
  the SAME measurements: exact closed loops of the five A255 cases driven by the joint-space controller
  (true projections, exact depths and pose, the joints integrated exactly), both controllers called
  REPEATS times on every measurement, taking turns at being first; a tick's time is the smallest of its
  repeats (a tick is deterministic given the measurement: repeating it changes nothing but the time,
  and the minimum drops the preemptions of a machine shared with other jobs).
- the joint-space tick with config/crs_a255.yaml's drive_lag_s (its visibility check also follows the
  lagging drive) against the same with none, alike.
Targets: FK + Jacobian ≤ FK_RATIO_TARGET x pinocchio's (medians); joint-space tick ≤ 1.3x the
camera-space tick (medians); the tick with the lag ≤ 1.3x the one without (medians).
"""
import time
from pathlib import Path

import numpy as np

from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import points_in_frame
from socovs_ros.core.robot import RobotModel
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ServoGoal, ServoMeasurement

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
A255_CASES = ('a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60', 'a255_border_rot90',
              'a255_border_rot90_far')
FK_CALLS = 20_000
MAX_TICKS = 800
REPEATS = 3
#: compiled C++ (pinocchio) against Python float arithmetic: 2.84-2.93x measured on the 2-core CI VM
#: (the generated straight-line code this replaced, main at a60ab0f: 2.97x in the same runs)
FK_RATIO_TARGET = 4.0
A255_URDF = Path(__file__).resolve().parents[1] / 'config' / 'robots' / 'crs_a255.urdf'
RATIO_TARGET = 1.3
#: config/crs_a255.yaml's drive_lag_s (the NOMINAL A255 drives: a 50 ms loop, saturating)
DRIVE_LAG_S = 0.067
#: robust SOCO as config/mock_demo.yaml runs it: a latency bound of 20 ms, the loop's latency that long
ROBUST = ('controller.uncertainty_latency_s=0.02', 'latency_s=0.02')


def fk_jacobian_cost(calls: int = FK_CALLS, seed: int = 0):
    """{'ours': (median, p99), 'pinocchio': (median, p99)} µs of one FK + Jacobian call of the A255."""
    import pinocchio
    robot = RobotModel.from_urdf(A255_URDF, 'base_link', 'tool0')
    model = pinocchio.buildModelFromUrdf(str(A255_URDF))
    data, tool = model.createData(), model.getFrameId('tool0')

    def theirs(q):
        pinocchio.framesForwardKinematics(model, data, q)
        return data.oMf[tool], pinocchio.computeFrameJacobian(model, data, q, tool, pinocchio.LOCAL)

    rng = np.random.default_rng(seed)
    configurations = rng.uniform(robot.lower, robot.upper, (calls, robot.n))
    clock, samples = time.perf_counter, {'ours': [], 'pinocchio': []}
    for k, q in enumerate(configurations):
        for label, call in (('ours', robot.camera_jacobian), ('pinocchio', theirs))[::1 if k % 2 else -1]:
            start = clock()
            call(q)
            samples[label].append(clock() - start)
    return {label: (float(np.median(t) * 1e6), float(np.percentile(t, 99) * 1e6))
            for label, t in samples.items()}


def paired_ticks(name: str, lag: bool = False, max_ticks: int = MAX_TICKS, overrides=()):
    """Times (µs) of two SOCO ticks on the measurements of one exact loop driven by the first: joint and
    camera space, or (lag) joint space with drive_lag_s = DRIVE_LAG_S (visibility also checked through
    the lagging drive) and with 0, both told each tick the command sent (`set_previous_command`) and the
    scenario's latency_s (`set_latency`); `overrides`: the scenario's (--set)."""
    scenario = load_scenario(CASES / f'{name}.yaml', list(overrides))
    arm, points, camera = scenario.robot, scenario.target_points, scenario.camera

    def observe(T):
        in_camera = points_in_frame(T, points)
        return camera.project(in_camera), in_camera[:, 2]

    goal = ServoGoal(*observe(scenario.desired_pose), scenario.desired_pose)
    joint = scenario.controller.replace(space='joint')
    if lag:
        pair = {'lag': make_controller(joint.replace(drive_lag_s=DRIVE_LAG_S), camera, arm.model),
                'no lag': make_controller(joint, camera, arm.model)}
    else:
        pair = {'joint': make_controller(joint, camera, arm.model),
                'camera': make_controller(scenario.controller.replace(space='camera'), camera)}
    for controller in pair.values():
        controller.set_goal(goal)
    q, clock, driver = arm.initial_joints.copy(), time.perf_counter, next(iter(pair))
    times, command = {label: [] for label in pair}, None
    for k in range(max_ticks):
        T = arm.camera_pose(q)
        features, depths = observe(T)
        if np.abs(features - goal.features_px).max() < scenario.convergence.feature_px:
            break
        m = ServoMeasurement(features, depths, T, q)
        best = dict.fromkeys(pair, np.inf)
        for controller in pair.values() if lag else ():
            controller.set_previous_command(None if command is None else command.joint_velocities)
            controller.set_latency(scenario.latency_s)
        for r in range(REPEATS):
            for label, controller in list(pair.items())[::1 if (k + r) % 2 else -1]:
                start = clock()
                out = controller.compute(m)
                best[label] = min(best[label], clock() - start)
                if label == driver and r == 0:
                    sent = out
        command = sent
        for label, value in best.items():
            times[label].append(value)
        if command.status != 'ok':
            break
        q = q + command.joint_velocities * scenario.dt
    return times


def run():
    """(markdown report, targets met)."""
    fk_costs = fk_jacobian_cost()
    (fk, fk99), (pin, pin99) = fk_costs['ours'], fk_costs['pinocchio']
    rows, joint_all, camera_all = [], [], []
    for name in A255_CASES:
        times = paired_ticks(name)
        joint_all += times['joint']
        camera_all += times['camera']
        j, c = np.median(times['joint']) * 1e6, np.median(times['camera']) * 1e6
        rows.append(f'| {name} | {len(times["joint"])} | {j:.0f} | {c:.0f} | {j / c:.2f} |')
    joint, camera = np.median(joint_all) * 1e6, np.median(camera_all) * 1e6
    ratio = joint / camera
    lag_rows, lagged, still, worst = lag_table()
    checks = {f'FK + Jacobian ≤ {FK_RATIO_TARGET:g}x pinocchio (medians)': fk <= FK_RATIO_TARGET * pin,
              f'joint-space SOCO tick ≤ {RATIO_TARGET:g}x camera-space (medians)': ratio <= RATIO_TARGET,
              f'the tick checking the lagging drive too ≤ {RATIO_TARGET:g}x without (medians)':
                  lagged <= RATIO_TARGET * still,
              f'... and on each run of that table (worst {worst:.2f}x)': worst <= RATIO_TARGET}
    lines = [
        '## Joint-space SOCO on the A255 (bench/bench_joint_space.py)', '',
        f'Forward kinematics + tool-frame Jacobian of the 5-joint A255 chain, {FK_CALLS:,} random '
        f'configurations: median **{fk:.1f} µs** (p99 {fk99:.1f}), pinocchio {pin:.1f} µs (p99 {pin99:.1f}): '
        f'**{fk / pin:.2f}x**.', '',
        f'SOCO ticks (`compute()`, µs, medians over the ticks of the best of {REPEATS} calls) on the same '
        'measurements of exact closed loops driven by joint-space SOCO; camera space = the ω_y mask, no '
        'robot:', '',
        '| case | ticks | joint space | camera space | ratio |', '|---|---|---|---|---|', *rows,
        f'| all | {len(joint_all)} | {joint:.0f} | {camera:.0f} | **{ratio:.2f}** |', '',
        f'The joint-space tick with drive_lag_s = {DRIVE_LAG_S:g} s (config/crs_a255.yaml: the visibility '
        'check also follows the lagging drive, core.visibility) against drive_lag_s = 0, on the same '
        'measurements of loops driven by the first:', '',
        '| case | ticks | with the lag | without | ratio |', '|---|---|---|---|---|', *lag_rows,
        f'| all | | {lagged:.0f} | {still:.0f} | **{lagged / still:.2f}** |', '',
        *[f'- {"met" if ok else "**not met**"}: {check}' for check, ok in checks.items()], '',
    ]
    return '\n'.join(lines), all(checks.values())


def lag_table(runs=tuple((name, ()) for name in A255_CASES) + (('a255_border_rot90', ROBUST),)):
    """(rows, median µs with the lag, without, the largest ratio of a run) of `paired_ticks(..., lag=True)`
    over the A255 cases, and robust SOCO (ROBUST) on the border case."""
    rows, lagged, still, worst = [], [], [], 0.0
    for name, overrides in runs:
        times = paired_ticks(name, lag=True, overrides=overrides)
        lagged += times['lag']
        still += times['no lag']
        a, b = np.median(times['lag']) * 1e6, np.median(times['no lag']) * 1e6
        label = f'{name}, robust (latency 0.02 s)' if overrides else name
        rows.append(f'| {label} | {len(times["lag"])} | {a:.0f} | {b:.0f} | {a / b:.2f} |')
        worst = max(worst, a / b)
    return rows, float(np.median(lagged) * 1e6), float(np.median(still) * 1e6), worst


if __name__ == '__main__':
    print(run()[0])
