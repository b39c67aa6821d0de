"""socovs-demo: the closed loop through ROS 2 (`make demo CASE=... METHOD=...`).

    socovs-demo --case a255_exp3_rot60 --method soco --out out     # make demo's default

Starts mock_camera_robot, feature_tracker, command_watchdog and visual_servo_controller as four
processes on a private ROS_DOMAIN_ID (controller -> watchdog -> mock; ros_processes.NodeProcesses, with
loop_parameters.loop_parameters), teaches the goal by showing, enables the controller once it reports no
missing input, records the true camera pose, the features, the twist and the controller status, with an
arm also its joint states and joint commands (loop_recorder.LoopRecorder), and stops at 'converged'
(exit 0) or when --timeout runs out or the loop fails (exit 1, with the reason). Writes the paper-style
figures (with an arm: the joint trajectories within their limits), <case>_<method>_ros.json / .md
summaries (with an arm: the joint metrics of the EXECUTED joint states, as socovs-sim's) and the run as
a rosbag2 in MCAP (<case>_<method>_ros_bag/, run_bag.RunBag; --no-bag: without) into --out. Progress
goes to stderr every few seconds. The processes are stopped on every exit path, Ctrl-C included.

    socovs-demo --keystore keystore                 # security enforced (make demo SECURE=1)

With --keystore (socovs-keystore create), every node runs as its /socovs/<node> enclave and the
recorder as --enclave (the operator's), with ROS_SECURITY_STRATEGY=Enforce; an incomplete keystore, or
a middleware that refuses it, is a one-line error (exit 2) before anything starts.
"""
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import List

from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.loop_parameters import loop_parameters
from socovs_ros.tools.loop_recorder import (LoopRecorder, build_trajectory, executed_joints, joint_summary,
                                            longest_gap, run_loop, sample_times)
from socovs_ros.tools.ros_processes import CONTROLLER, NodeProcesses
from socovs_ros.tools.track_sources import BAG_TARGET
from socovs_ros.vision.target import target_from_mapping, target_yaml


def write_summary(out_dir: Path, stem: str, summary: dict) -> List[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out_dir / f'{stem}.json', out_dir / f'{stem}.md'
    json_path.write_text(json.dumps(summary, indent=2) + '\n')
    rows = '\n'.join(f'| {k} | {_cell(v)} |' for k, v in summary.items())
    md_path.write_text(f'# {stem}\n\nsocovs-demo through ROS 2 (four processes, private domain).\n\n'
                       f'| quantity | value |\n|---|---|\n{rows}\n')
    return [json_path, md_path]


def _cell(value) -> str:
    return f'{value:.6g}' if isinstance(value, float) else str(value)


def _progress(elapsed: float, state, values: dict) -> None:
    print(f'  t {elapsed:5.1f} s  tick {values.get("tick", "?"):>5}  {state:<9}  '
          f'feature error {values.get("feature_error_max_px", "?")} px  '
          f'position {values.get("position_error_m", "?")} m  '
          f'rotation {values.get("rotation_error_deg", "?")} deg',
          file=sys.stderr, flush=True)


def write_bag_target(bag: Path, scenario) -> None:
    """The target the run used as <bag>/target.yaml: `socovs-track --bag` replays with it by default."""
    target = target_from_mapping(scenario.target_points, scenario.target, where=f'{scenario.name}: target')
    (bag / BAG_TARGET).write_text(target_yaml(target, f'The target of {scenario.name}, as the demo used it '
                                              '(socovs-track --bag reads it from here).'), encoding='utf-8')


def _parser():
    from socovs_ros.core.servo import METHODS
    parser = OneLineParser(prog='socovs-demo',
                           description='Servo the mock robot through ROS 2 to convergence.')
    parser.add_argument('--case', default='a255_exp3_rot60',
                        help='case name in config/cases or a scenario file')
    parser.add_argument('--method', default='soco', choices=METHODS)
    parser.add_argument('--out', default='out', help='directory for the figures, the summary and the bag')
    parser.add_argument('--timeout', type=float, default=90.0, help='seconds of servoing before giving up')
    parser.add_argument('--params-file', help='ros__parameters file (default: config/mock_demo.yaml)')
    parser.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='extra controller parameter (repeatable), '
                        'e.g. -p convergence_time_constant:=1.0')
    parser.add_argument('--no-bag', action='store_true', help='do not write the run as a rosbag2 (MCAP)')
    parser.add_argument('--keystore', type=Path, help='SROS2 keystore: run with security enforced')
    parser.add_argument('--enclave', default='/socovs/operator', help="the recorder's enclave (--keystore)")
    return parser


def main(argv=None) -> int:
    from socovs_ros.core.errors import ConfigError
    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.core.schema import check_parameters
    from socovs_ros.nodes.runtime import config_dir, resolve_case

    args = _parser().parse_args(argv)
    try:
        path = resolve_case(args.case)
        scenario = load_scenario(path)
        params_file = Path(args.params_file) if args.params_file else config_dir() / 'mock_demo.yaml'
        if not params_file.is_file():
            raise ConfigError(f'{params_file}: no such parameters file')
        extra = check_parameters(CONTROLLER, dict(_parse_param(p) for p in args.param))
    except ConfigError as error:
        print(f'socovs-demo: error: {error}', file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):   # stop the nodes, even when started with SIGINT ignored
        signal.signal(sig, _interrupt)
    out_dir, stem = Path(args.out), f'{scenario.name}_{args.method}_ros'
    parameters = loop_parameters(path, scenario, args.method, extra)
    args.debug_image = _debug_image(args, parameters)
    processes = NodeProcesses(params_file, parameters, log_dir=out_dir / f'{stem}_logs',
                              keystore=args.keystore)
    problem = _security_problem(args.keystore, args.enclave, processes)
    if problem:
        processes.stop()
        print(f'socovs-demo: error: {problem}', file=sys.stderr)
        return 2
    print(f'socovs-demo: {scenario.name} with {args.method} on ROS_DOMAIN_ID {processes.domain_id} '
          f'(node logs in {processes.log_dir}){" with security enforced" if args.keystore else ""}',
          file=sys.stderr)
    space = parameters[CONTROLLER].get('space', 'camera')
    try:
        outcome = _run(args, scenario, processes, out_dir, stem, extra, space)
    except KeyboardInterrupt:
        print('socovs-demo: interrupted; stopping the nodes', file=sys.stderr)
        return 130
    return outcome if isinstance(outcome, int) else _print_outcome(*outcome, space)


def _run(args, scenario, processes: NodeProcesses, out_dir: Path, stem: str, extra: dict, space: str):
    """Run the loop with the recorder: (status, reason, servo_s, summary, written), or 1 without data."""
    from socovs_ros.core.metrics import trajectory_metrics
    wall_start, recorder = time.monotonic(), None
    bag = None if args.no_bag else out_dir / f'{stem}_bag'
    try:
        recorder = LoopRecorder(processes.domain_id, bag=bag, enclave=args.enclave if args.keystore else None,
                                debug_image=args.debug_image)
        processes.start()
        status, reason, servo_s = run_loop(recorder, processes, args.timeout, _progress)
        recorder.spin(0.2)
        processes.stop()
        if not recorder.poses:
            print(f'socovs-demo: {status}: {reason}', file=sys.stderr)
            return 1
        trajectory = build_trajectory(recorder, scenario, recorder.enabled_at)
        last = recorder.statuses[-1][2] if recorder.statuses else {}
        summary = {'case': scenario.name, 'method': args.method, 'status': status, 'reason': reason,
                   'controller_ticks': int(last.get('tick', 0)), 'servo_time_s': round(servo_s, 3),
                   'wall_time_s': round(time.monotonic() - wall_start, 3), 'samples': len(trajectory.times),
                   'rate_hz_and_tau': _rate_note(processes.params_file, extra),
                   'features_received': len(recorder.features),
                   'longest_features_gap_s': round(longest_gap([t for t, _ in recorder.features]), 4),
                   **trajectory_metrics(trajectory)}
        arm = scenario.robot if recorder.joint_states else None
        if arm is not None:
            summary.update({'space': space, **joint_summary(recorder, arm.model, recorder.enabled_at)})
        if recorder.bag is not None:
            recorder.close()                  # the bag is complete once the recorder is closed
            summary['bag_messages'] = sum(recorder.bag.counts.values())
            write_bag_target(bag, scenario)
        written = write_summary(out_dir, stem, summary) + _plots(recorder, scenario, arm, trajectory, out_dir,
                                                                 args.method)
    finally:
        processes.stop()
        if recorder is not None:
            recorder.close()
    return status, reason, servo_s, summary, written + ([bag] if bag is not None else [])


def _debug_image(args, parameters: dict) -> bool:
    """With a bag, the tracker draws its debug image with the taught s* and the image bounds, and the bag
    records it (JPEG, at debug_image_rate); not under security: the policy grants no ~/debug_image."""
    if args.no_bag or args.keystore:
        return False
    controller = parameters[CONTROLLER]
    overlays = {key: controller[source] for key, source in (('debug_desired_features', 'desired_features'),
                                                            ('debug_image_bounds', 'image_bounds'))
                if controller.get(source)}
    parameters['feature_tracker'].update({'debug_image': True, **overlays})
    return True


def _plots(recorder, scenario, arm, trajectory, out_dir: Path, method: str) -> list:
    from socovs_ros.tools.plots import JointRecord, plot_trajectory
    joints = None
    if arm is not None:
        times = sample_times(recorder, recorder.enabled_at)
        joints = JointRecord(*executed_joints(recorder, arm.model, times), arm.model,
                             scenario.controller.joint_limit_margin)
    return plot_trajectory(trajectory, out_dir, f'{scenario.name} {method} ros', joints)


def _print_outcome(status: str, reason: str, servo_s: float, summary: dict, written: list, space: str) -> int:
    print(f'socovs-demo: {status}: {reason}; final feature error {summary["final_feature_error_px"]:.3f} px, '
          f'camera retreat {summary["max_retreat_m"]:.3f} m, {servo_s:.1f} s of servoing')
    if 'min_joint_margin' in summary:
        print(f'  arm ({space} space): min joint margin {summary["min_joint_margin"]:.4f}'
              f'{" (limits VIOLATED)" if summary["joint_limits_violated"] else ""}, '
              f'max |q̇|/limit {summary["max_joint_speed_ratio"]:.3f} (executed joint states)')
    for path in written:
        print(f'  wrote {path}')
    return 0 if status == 'converged' else 1


def _security_problem(keystore, enclave: str, processes: NodeProcesses) -> str:
    """'' without a keystore, or when every enclave of the run is complete and the middleware starts a
    node with the recorder's, security enforced (then this process's environment enforces it too)."""
    if keystore is None:
        return ''
    from socovs_ros.tools.keystore import KeystoreError, check_keystore, probe
    from socovs_ros.tools.ros_processes import secure_environment
    from socovs_ros.tools.security_policy import enclave_path
    try:
        check_keystore(keystore, [enclave_path(node) for node in processes.nodes] + [enclave])
    except KeystoreError as error:
        return str(error)
    refused = probe(keystore, enclave, processes.domain_id)
    if refused:
        return f'security enforced, but the middleware refuses enclave {enclave}: {refused}'
    os.environ.update(secure_environment(keystore))
    return ''


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _parse_param(text: str) -> tuple:
    import yaml
    from socovs_ros.core.errors import ConfigError
    name, sep, value = text.partition(':=')
    if not sep or not name:
        raise ConfigError(f'-p {text!r}: expected NAME:=VALUE, e.g. convergence_time_constant:=1.0')
    return name, yaml.safe_load(value)


def _rate_note(params_file: Path, extra: dict) -> str:
    import yaml
    data = yaml.safe_load(params_file.read_text()) or {}
    values = {**data.get('/**', {}).get('ros__parameters', {}),
              **data.get(CONTROLLER, {}).get('ros__parameters', {}), **extra}
    return (f'rate_hz {values.get("rate_hz")}, '
            f'convergence_time_constant {values.get("convergence_time_constant")}')


if __name__ == '__main__':
    sys.exit(main())
