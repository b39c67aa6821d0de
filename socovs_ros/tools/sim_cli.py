"""socovs-sim: run one scenario in closed loop, print a summary, optionally write metrics JSON and plots.

Exit status: 0 when the run converged, 1 when it ended otherwise (max_steps, features_lost, ...),
2 for a malformed scenario file or bad arguments (one line on stderr).

    socovs-sim config/cases/case3_rot180.yaml --method ibvs --set controller.gain=0.2 \
        --json out.json --plot out/
"""
import json
import sys
from pathlib import Path

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.scenario import Scenario, load_scenario
from socovs_ros.core.servo import METHODS
from socovs_ros.core.simulator import SimulationResult, run_scenario
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.vision.pose_estimation import estimate_pose


def simulate(scenario: Scenario, method=None, progress=None) -> SimulationResult:
    """run_scenario with the OpenCV pose estimator: the one path every tool and test uses."""
    return run_scenario(scenario, method, pose_estimator=estimate_pose, progress=progress)


def terminal_progress(step: int, total: int) -> None:
    """Tick counter on stderr, every 100 ticks, only for a terminal."""
    if step % 100 == 0 and sys.stderr.isatty():
        print(f'\r  tick {step}/{total}', end='', file=sys.stderr, flush=True)


def summary(result: SimulationResult) -> str:
    m = result.metrics
    alpha = '' if m['alpha'] is None else f', alpha {m["alpha"]:.4g}'
    bounds = '' if m['visibility_violated'] is None else \
        f', bounds {"violated" if m["visibility_violated"] else "held"}'
    return '\n'.join((
        f'{m["name"]} [{m["method"]}]: {m["status"]} after {m["steps"]} ticks ({m["reason"]}){alpha}',
        f'  final error: {m["final_feature_error_px"]:.3f} px, {m["final_position_error_m"] * 1000:.2f} mm, '
        f'{m["final_rotation_error_deg"]:.3f} deg',
        f'  camera path {m["camera_path_m"]:.3f} m (straight {m["camera_straight_m"]:.3f} m), '
        f'retreat {m["max_retreat_m"]:.3f} m',
        f'  feature path {m["feature_path_px_mean"]:.1f} px mean '
        f'(straight {m["feature_straight_px_mean"]:.1f} px), '
        f'min image margin {m["min_image_margin_px"]:.1f} px{bounds}',
        *_arm_summary(m)))


def _arm_summary(m: dict) -> tuple:
    """The joint-space line of a run with a robot (none without)."""
    if 'space' not in m:
        return ()
    cone = '' if m['error_cone_violations'] is None else \
        f', error cone (3.17) of the executed twist violated on {m["error_cone_violations"]} ticks'
    return (f'  arm ({m["space"]} space): min joint margin {m["min_joint_margin"]:.4f}'
            f'{" (limits VIOLATED)" if m["joint_limits_violated"] else ""}, max |q̇|/limit '
            f'{m["max_joint_speed_ratio"]:.3f}, twist mismatch {100 * m["max_twist_mismatch"]:.2f}%{cone}',)


def trajectory_record(result: SimulationResult) -> dict:
    """The executed motion, one entry per tick, for anyone's own check of the margins: the twist (and q̇)
    of an entry is what acted from its time to the next entry's."""
    t = result.trajectory
    ticks = []
    for k, time in enumerate(t.times):
        tick = {'time_s': float(time), 'T_target_camera': t.camera_poses[k].tolist(),
                'executed_twist': t.twists[k].tolist(), 'image_points_px': t.features_px[k].tolist()}
        if result.joint_positions is not None:
            tick.update(joints=result.joint_positions[k].tolist(),
                        joint_velocities=result.joint_velocities[k].tolist())
        ticks.append(tick)
    return {'name': result.metrics['name'], 'method': result.metrics['method'],
            'image_bounds': None if t.image_bounds is None else list(t.image_bounds),
            'image_size': list(t.image_size), 'ticks': ticks}


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-sim', description='Simulate one visual-servoing scenario.')
    parser.add_argument('scenario', help='scenario YAML file (see config/cases/)')
    parser.add_argument('--method', choices=METHODS, help='controller to use instead of the file\'s')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='override a scenario field, e.g. controller.lambda=0.95 (repeatable)')
    parser.add_argument('--json', metavar='OUT', help='write the metrics as JSON')
    parser.add_argument('--trajectory', metavar='OUT',
                        help='write the executed motion tick by tick as JSON (time, true camera pose in the '
                        'target frame, executed twist, joints, true image points)')
    parser.add_argument('--plot', metavar='DIR', help='write the paper-style figure (PNG) into DIR')
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario, args.set)
        result = simulate(scenario, args.method, terminal_progress)
    except ConfigError as exc:
        print(f'socovs-sim: error: {exc}', file=sys.stderr)
        return 2
    if sys.stderr.isatty():
        print('\r', end='', file=sys.stderr)
    print(summary(result))
    try:
        if args.json:
            Path(args.json).write_text(json.dumps(result.metrics, indent=2) + '\n')
        if args.trajectory:
            Path(args.trajectory).write_text(json.dumps(trajectory_record(result)) + '\n')
        if args.plot:
            from socovs_ros.tools.plots import JointRecord, plot_trajectory
            title = f'{scenario.name} {result.metrics["method"]}'
            joints = None
            if scenario.robot is not None:
                title += f' ({result.metrics["space"]} space)'
                joints = JointRecord(result.joint_positions, result.joint_velocities, scenario.robot.model,
                                     scenario.controller.joint_limit_margin)
            for path in plot_trajectory(result.trajectory, args.plot, title, joints):
                print(f'  wrote {path}')
    except OSError as exc:
        print(f'socovs-sim: error: cannot write output: {exc}', file=sys.stderr)
        return 2
    return 0 if result.status == 'converged' else 1


if __name__ == '__main__':
    sys.exit(main())
