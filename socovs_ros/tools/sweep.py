"""The Monte Carlo study of socovs-sweep: the spec, the random tasks, one task's runs, the statistics.

A spec (config/sweeps/*.yaml, format in docs/robustness.md) names a base scenario (camera, target,
bounds, Δt, convergence thresholds), the methods (each a `controller` mapping of the scenario format)
and the ranges the tasks are drawn from. Task i is drawn from numpy's generator seeded with
(seed, i) alone, so a task, its runs and therefore the table do not depend on how the tasks are
spread over processes or machines: same seed, same table.

A base with a `robot:` section is a study on that arm: its desired pose and arm are kept, a task starts
from the base's initial_joints moved by `joint_start_rad` (redrawn, from the same generator, until the
target is inside the bounds and every joint inside its range less the controller's margin), and the
controller also believes a hand-eye off by `hand_eye_deg` and `hand_eye_m` and measures joints off by
`joint_offset_rad` (robot.controller_hand_eye, robot.joint_offset_rad of the scenario format).
"""
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import (points_in_frame, se3_exp, transform_from_xyz_rpy_deg,
                                  xyz_rpy_deg_from_transform)
from socovs_ros.core.robot import joint_margins
from socovs_ros.core.scenario import _mapping, _number, _reject_unknown, _vector, scenario_from_dict

SPEC_KEYS = ('name', 'tasks', 'seed', 'base', 'max_steps', 'controller', 'methods', 'draw')
#: draw key -> kind: 'range' is [low, high], 'bound' is b for a uniform draw in [-b, b] (hand_eye_deg and
#: hand_eye_m: an error of uniform size in [0, b] about / along a uniformly random axis)
DRAW_KEYS = {'rotation_deg': 'bound', 'tilt_deg': 'bound', 'translation_m': 'bound',
             'start_margin_px': 'range', 'goal_margin_px': 'range', 'focal_rel': 'bound',
             'principal_px': 'bound', 'noise_px': 'range', 'latency_s': 'range',
             'joint_start_rad': 'bound', 'hand_eye_deg': 'bound', 'hand_eye_m': 'bound',
             'joint_offset_rad': 'bound'}
#: the draws of a camera task, and of a task on an arm (a base with a robot: section)
CAMERA_DRAWS = ('rotation_deg', 'tilt_deg', 'translation_m', 'goal_margin_px')
ARM_DRAWS = ('joint_start_rad', 'hand_eye_deg', 'hand_eye_m', 'joint_offset_rad')
#: the base scenario's keys a task keeps (+ ARM_BASE_KEYS on an arm)
BASE_KEYS = ('camera', 'target_points', 'controller', 'target')
ARM_BASE_KEYS = ('robot', 'desired_pose')
#: an arm task redraws its start this many times at most before the spec is an error
MAX_START_DRAWS = 1000
#: a run kept its points in the bounds along the whole motion when min_bounds_margin_px is above this
CONTINUOUS_SLACK_PX = -0.01
#: the rates of the table: name -> predicate on one run's metrics
RATES = {
    'converged': lambda m: m['status'] == 'converged',
    'bounds held': lambda m: m['visibility_violated'] is False,
    'features kept': lambda m: m['status'] not in ('features_lost', 'behind_camera'),
    'converged inside the bounds': lambda m: m['status'] == 'converged' and m['visibility_violated'] is False,
    'continuous margin >= -0.01 px': lambda m: m['min_bounds_margin_px'] >= CONTINUOUS_SLACK_PX,
}
#: the metrics one run keeps (+ time_s: steps x Δt)
RUN_KEYS = ('status', 'steps', 'visibility_violated', 'min_image_margin_px', 'max_retreat_m', 'camera_path_m',
            'min_bounds_margin_px')


@dataclass(frozen=True)
class SweepSpec:
    """A validated spec: `base` is the base scenario mapping, `methods` name -> controller mapping."""

    name: str
    tasks: int
    seed: int
    base: dict
    max_steps: int
    controller: dict
    methods: Dict[str, dict]
    draw: Dict[str, Tuple[float, float]]   # key -> (low, high) of a uniform draw


def load_spec(path, tasks=None) -> SweepSpec:
    """Read and validate a sweep spec; `tasks` overrides its number of tasks. ConfigError names the field."""
    path = Path(path)
    data = read_yaml_mapping(path, 'sweep spec (name, tasks, seed, base, methods, draw)')
    _reject_unknown(data, SPEC_KEYS, 'sweep spec')
    name = data.get('name', path.stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(f'name: expected a non-empty string, got {name!r}')
    count = _count(data.get('tasks') if tasks is None else tasks, 'tasks')
    seed = _count(data.get('seed', 0), 'seed', minimum=0)
    base = _base(path, data.get('base'))
    methods = _mapping(data.get('methods'), 'methods')
    if not methods:
        raise ConfigError('methods: expected at least one method')
    controller = _mapping(data.get('controller', {}), 'controller')
    ranges = _ranges(_mapping(data.get('draw', {}), 'draw'), 'robot' in base)
    spec = SweepSpec(name, count, seed, base, _count(data.get('max_steps', 3000), 'max_steps'),
                     dict(controller),
                     {str(k): dict(_mapping(v, f'methods.{k}')) for k, v in methods.items()},
                     ranges)
    for method in spec.methods:   # every method's scenario must load (names the bad field)
        task_scenario(spec, 0, method)
    return spec


def _base(spec_path: Path, base_name) -> dict:
    """The base scenario's keys a task keeps; an arm's model and joint_limits paths made absolute."""
    if not isinstance(base_name, str):
        raise ConfigError(f'base: expected the path of a scenario file, got {base_name!r}')
    base_path = spec_path.parent / base_name
    base_data = read_yaml_mapping(base_path, 'scenario file (camera, target_points, ...)')
    arm = base_data.get('robot') is not None
    base = {k: base_data[k] for k in BASE_KEYS + (ARM_BASE_KEYS if arm else ()) if k in base_data}
    if arm:
        robot = base['robot'] = dict(_mapping(base['robot'], 'base: robot'))
        for key in ('model', 'joint_limits'):
            if isinstance(robot.get(key), str):
                robot[key] = str(base_path.parent / robot[key])
    return base


def _ranges(draw: dict, arm: bool) -> Dict[str, Tuple[float, float]]:
    """draw key -> (low, high) of its uniform draw; a draw the task's kind does not make is refused."""
    _reject_unknown(draw, tuple(DRAW_KEYS), 'draw')
    ranges = {}
    for key, kind in DRAW_KEYS.items():
        value = draw.get(key, 0.0)
        if kind == 'bound':
            b = _number(value, f'draw.{key}', minimum=0.0)
            ranges[key] = (-b, b)
        else:
            low, high = _vector(value if isinstance(value, list) else [value, value], 2, f'draw.{key}')
            if not 0.0 <= low <= high:
                raise ConfigError(f'draw.{key}: expected [low, high] with 0 <= low <= high, got {value!r}')
            ranges[key] = (float(low), float(high))
    if arm and 'start_margin_px' not in draw:    # an arm's start: anywhere inside the bounds
        ranges['start_margin_px'] = (0.0, math.inf)
    for key in CAMERA_DRAWS if arm else ARM_DRAWS:
        if any(ranges[key]):
            why = ('the start of a task on an arm is drawn by joint_start_rad' if arm else
                   'an arm\'s draw: the base scenario has no robot: section')
            raise ConfigError(f'draw.{key}: {why}')
    return ranges


def _count(value, where: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f'{where}: expected an integer >= {minimum}, got {value!r}')
    return value


def _depth_for_margin(camera, points, image_bounds, xy, rpy, margin) -> float:
    """The distance along the target's z at which the smallest image margin to the bounds is `margin`."""
    lo_b, hi_b = np.array(image_bounds[:2]), np.array(image_bounds[2:])

    def smallest(z):
        in_camera = points_in_frame(transform_from_xyz_rpy_deg([xy[0], xy[1], -z], rpy), points)
        if np.any(in_camera[:, 2] <= 0.0):
            return -math.inf
        uv = camera.project(in_camera)
        return float(min((uv - lo_b).min(), (hi_b - uv).min()))

    near, far = 0.2, 50.0
    for _ in range(60):   # bisection: the image shrinks towards the principal point as z grows
        mid = 0.5 * (near + far)
        near, far = (mid, far) if smallest(mid) < margin else (near, mid)
    return far


def draw_task(spec: SweepSpec, index: int) -> dict:
    """Task `index`: its scenario mapping (no controller) and what was drawn, from (seed, index) alone."""
    rng = np.random.default_rng([spec.seed, index])
    if 'robot' in spec.base:
        return _draw_arm_task(spec, index, rng)
    d = {k: float(rng.uniform(*spec.draw[k]))
         for k in ('rotation_deg', 'start_margin_px', 'goal_margin_px', 'noise_px', 'latency_s')}
    tilt = rng.uniform(*spec.draw['tilt_deg'], size=2)
    xy = rng.uniform(*spec.draw['translation_m'], size=2)
    belief = rng.uniform(*spec.draw['focal_rel'], size=2), rng.uniform(*spec.draw['principal_px'], size=2)
    scenario = scenario_from_dict({**spec.base, 'desired_pose': {'xyz': [0, 0, -1], 'rpy_deg': [0, 0, 0]},
                                   'initial_pose': {'xyz': [0, 0, -1], 'rpy_deg': [0, 0, 0]}})
    bounds = scenario.image_bounds or (0.0, 0.0, float(scenario.camera.width), float(scenario.camera.height))
    points, camera = scenario.target_points, scenario.camera
    goal_z = _depth_for_margin(camera, points, bounds, (0.0, 0.0), (0.0, 0.0, 0.0), d['goal_margin_px'])
    start_rpy = (float(tilt[0]), float(tilt[1]), d['rotation_deg'])
    start_z = _depth_for_margin(camera, points, bounds, xy, start_rpy, d['start_margin_px'])
    drawn = {'rotation_deg': d['rotation_deg'], 'tilt_deg': tilt.tolist(), 'translation_m': xy.tolist(),
             'start_depth_m': start_z, 'goal_depth_m': goal_z, 'noise_px': d['noise_px'],
             'latency_s': d['latency_s']}
    return {'drawn': drawn, 'scenario': {
        **spec.base, 'name': f'{spec.name}_{index}', 'seed': index, 'max_steps': spec.max_steps,
        'desired_pose': {'xyz': [0.0, 0.0, -goal_z], 'rpy_deg': [0.0, 0.0, 0.0]},
        'initial_pose': {'xyz': [float(xy[0]), float(xy[1]), -start_z], 'rpy_deg': list(start_rpy)},
        'controller_camera': {'fx': camera.fx * (1 + belief[0][0]), 'fy': camera.fy * (1 + belief[0][1]),
                              'cx': camera.cx + belief[1][0], 'cy': camera.cy + belief[1][1]},
        'noise_px': d['noise_px'], 'latency_s': d['latency_s']}}


def _draw_arm_task(spec: SweepSpec, index: int, rng) -> dict:
    """A task on the base's arm: the start (`_arm_start`), then the belief's errors and the loop's."""
    base = scenario_from_dict({**spec.base, 'controller': {**spec.base.get('controller', {}),
                                                           **spec.controller}})
    robot, camera, n = base.robot, base.camera, base.robot.model.n
    q, tries = _arm_start(spec, base, rng, index)
    noise, latency = (float(rng.uniform(*spec.draw[k])) for k in ('noise_px', 'latency_s'))
    focal, principal = (rng.uniform(*spec.draw[k], size=2) for k in ('focal_rel', 'principal_px'))
    angle_deg, shift_m = (float(rng.uniform(0.0, spec.draw[k][1])) for k in ('hand_eye_deg', 'hand_eye_m'))
    axis, direction = (_unit(rng.normal(size=3)) for _ in range(2))
    offset = rng.uniform(*spec.draw['joint_offset_rad'], size=n)
    error = se3_exp(np.concatenate((np.zeros(3), np.radians(angle_deg) * axis)))
    error[:3, 3] = shift_m * direction
    xyz, rpy_deg = xyz_rpy_deg_from_transform(robot.hand_eye @ error)   # T_tip_camera · ΔT
    drawn = {'joint_start_rad': (q - robot.initial_joints).tolist(), 'start_draws': tries,
             'hand_eye_deg': angle_deg, 'hand_eye_m': shift_m, 'joint_offset_rad': offset.tolist(),
             'focal_rel': focal.tolist(), 'principal_px': principal.tolist(), 'noise_px': noise,
             'latency_s': latency}
    arm = {**spec.base['robot'], 'initial_joints': q.tolist(), 'joint_offset_rad': offset.tolist(),
           'controller_hand_eye': {'xyz': xyz.tolist(), 'rpy_deg': rpy_deg.tolist()}}
    return {'drawn': drawn, 'scenario': {
        **spec.base, 'name': f'{spec.name}_{index}', 'seed': index, 'max_steps': spec.max_steps, 'robot': arm,
        'controller_camera': {'fx': camera.fx * (1 + focal[0]), 'fy': camera.fy * (1 + focal[1]),
                              'cx': camera.cx + principal[0], 'cy': camera.cy + principal[1]},
        'noise_px': noise, 'latency_s': latency}}


def _arm_start(spec: SweepSpec, base, rng, index: int):
    """(q0, draws): the base's initial joints moved by joint_start_rad, redrawn until the smallest margin
    of the target points to the bounds (the image without) lies in start_margin_px (default: >= 0) and
    every joint is inside its range less joint_limit_margin."""
    robot, camera = base.robot, base.camera
    bounds = base.image_bounds or (0.0, 0.0, float(camera.width), float(camera.height))
    low, high = spec.draw['start_margin_px']
    for tries in range(1, MAX_START_DRAWS + 1):
        q = robot.initial_joints + rng.uniform(*spec.draw['joint_start_rad'], size=robot.model.n)
        if np.all(joint_margins(robot.model, q) >= base.parameters['joint_limit_margin']):
            in_camera = points_in_frame(robot.camera_pose(q), base.target_points)
            if np.all(in_camera[:, 2] > 0.0):
                uv = camera.project(in_camera)
                margin = min((uv - bounds[:2]).min(), (np.array(bounds[2:]) - uv).min())
                if low <= margin <= high:
                    return q, tries
    raise ConfigError(f'draw.joint_start_rad: task {index} found no start with the target {low:g}..{high:g} '
                      f'px inside the bounds and the joints inside their ranges in {MAX_START_DRAWS} draws')


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def task_scenario(spec: SweepSpec, index: int, method: str, task=None):
    """The validated Scenario of task `index` run with `method` (the spec's controller + the method's);
    `task`: draw_task(spec, index) if already drawn."""
    task = (draw_task(spec, index) if task is None else task)['scenario']
    try:
        controller = {**task.get('controller', {}), **spec.controller, **spec.methods[method]}
        return scenario_from_dict({**task, 'controller': controller})
    except ConfigError as exc:
        raise ConfigError(f'methods.{method}: {exc}') from None


def run_task(spec: SweepSpec, index: int) -> dict:
    """Every method on task `index`: {'index', 'drawn', 'runs': {method: RUN_KEYS metrics}}."""
    from socovs_ros.tools.sim_cli import simulate   # OpenCV's pose estimation, imported in the worker
    task, runs = draw_task(spec, index), {}
    for method in spec.methods:
        scenario = task_scenario(spec, index, method, task)
        metrics = simulate(scenario).metrics
        runs[method] = {**{k: metrics[k] for k in RUN_KEYS}, 'time_s': metrics['steps'] * scenario.dt}
    return {'index': index, 'drawn': task['drawn'], 'runs': runs}


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> Tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% for the default z)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # clipped to hold p itself: at p = 0 or 1 rounding put the bound just past it (a negative error bar)
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))


def statistics(spec: SweepSpec, results: List[dict]) -> Dict[str, dict]:
    """Per method: each rate (count, n, p, Wilson 95% interval), retreat median/p95, the continuous
    margin min/p5/median over every run (px), ticks and time to goal (s) median/p95 of the converged."""
    table = {}
    for method in spec.methods:
        runs = [r['runs'][method] for r in results]
        n = len(runs)
        row = {'n': n}
        for rate, holds in RATES.items():
            k = sum(1 for m in runs if holds(m))
            row[rate] = {'count': k, 'p': k / n if n else 0.0, 'ci': wilson_interval(k, n)}
        retreat = np.array([m['max_retreat_m'] for m in runs])
        ticks = np.array([m['steps'] for m in runs if m['status'] == 'converged'])
        seconds = np.array([m['time_s'] for m in runs if m['status'] == 'converged'])
        margins = np.array([m['min_bounds_margin_px'] for m in runs])
        row['retreat_m'] = tuple(float(np.percentile(retreat, q)) if n else math.nan for q in (50, 95))
        row['ticks'] = tuple(float(np.percentile(ticks, q)) if ticks.size else math.nan for q in (50, 95))
        row['time_s'] = tuple(float(np.percentile(seconds, q)) if seconds.size else math.nan
                              for q in (50, 95))
        # 'lower': a sample, not an interpolation (a point behind the camera makes a margin -inf)
        row['margin_px'] = tuple(float(np.percentile(margins, q, method='lower')) if n else math.nan
                                 for q in (0, 5, 50))
        table[method] = row
    return table


def markdown_table(spec: SweepSpec, table: Dict[str, dict]) -> str:
    """The statistics as a Markdown table (rates in %, Wilson 95% intervals in brackets)."""
    head = ['method', *RATES, 'continuous margin min / p5 / median (px)', 'retreat median / p95 (m)',
            'ticks to converge median / p95', 'time to goal median / p95 (s)']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for method, row in table.items():
        cells = [method] + [f'{row[r]["p"]:.1%} [{row[r]["ci"][0]:.1%}, {row[r]["ci"][1]:.1%}]'
                            for r in RATES]
        cells.append('{:.2f} / {:.2f} / {:.2f}'.format(*row['margin_px']))
        cells.append('{:.3f} / {:.3f}'.format(*row['retreat_m']))
        cells.append('{:.0f} / {:.0f}'.format(*row['ticks']))
        cells.append('{:.1f} / {:.1f}'.format(*row['time_s']))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)
