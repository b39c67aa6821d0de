"""End-to-end latency, frame drops and memory of the ROS 2 loop (`python -m bench.run_all bench.bench_ros`).

Size: one benchmark (the loop's latency, drops and memory, with and without the watchdog) and its
report.

The loop of socovs-demo (four processes on a private domain, experiment 3 of the paper: the Firefly
MV's 640x480 images of the 4-dot target) servos with SOCO and never stops: the convergence thresholds are
set unreachably small and the mock renders image noise (σ 2 grey levels), so every tick solves.

- Latency: from an image's header stamp (the mock stamps it just before publishing) to the publication
  of the twist that answers it. The controller reports, on ~/status with every twist, the stamp of the
  features it used (`features_stamp`) and when it published the twist (`command_published`, after the
  solve; the twist's stamp is the time of the tick's decision, before it); each image counts once, at its
  first twist. With `tick_on_features` (event-driven, the default here) each features message is
  answered at once; with the timer (`rate_hz`) the wait for the next tick adds up to one period.
- Raw cost, in the same run: the same DotTracker.process + controller.compute calls on the same kind
  of frames without ROS, back to back (hot caches) and paced at 30 Hz like the loop (a call after a
  33 ms sleep runs about twice as slow on this VM: caches and CPU state go cold). "ROS adds" =
  end-to-end p50 - raw p50 (back to back, as the target asks).
- The floor: bench/ros_chain.py, the loop's three processes with the same topology, messages and QoS in
  bare rclpy with no work in them, measured the same way: what ROS alone costs on this machine.
- Drops at 30 Hz: images published by the mock (its ~/camera_pose, one per image) that the tracker did
  not process (no feature_tracker/status with that stamp) or whose features no twist answered.
- Memory: VmRSS of every node process (from /proc) every 5 s; "flat" = the median of the last third of
  the samples within 5 MB (or 5 %) of the median of the first third after a 10 s warm-up.

- The command watchdog, in the same run: the 30 Hz loop without (the controller's twist straight to the
  mock) and with command_watchdog, alternating, two runs each; the latency from the image stamp to the
  arm's twist topic delivering the answering twist to the recorder. Also paired, per command of the
  runs with it: the arm's twist against the controller's own, both as the recorder receives them; and
  the watchdog's callback alone, in-process.

Full mode runs the 30 Hz loop for 10 minutes; SOCOVS_BENCH_QUICK=1 runs 20 s per configuration.
Targets: ROS adds <= 2 ms at p50; p50 <= 5 ms and p99 <= 15 ms end to end; no frame dropped at 30 Hz;
memory flat; the watchdog adds <= 0.5 ms at p50.
"""
import os
import subprocess
import sys
import time

import numpy as np

from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import (invert_transform, points_in_frame, se3_exp, theta_u, transform,
                                  transform_points)
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ServoGoal, ServoMeasurement
from socovs_ros.nodes.conversions import RECORD_QOS
from socovs_ros.nodes.runtime import config_dir, resolve_case
from socovs_ros.nodes.targets import dot_target
from socovs_ros.tools.loop_parameters import loop_parameters
from socovs_ros.tools.loop_recorder import LoopRecorder
from socovs_ros.tools.ros_processes import (NODES, WATCHDOG, NodeProcesses, private_domain_id,
                                            release_domain_id, ros_environment, stop_processes)
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.tracker import DotTracker

CASE = 'exp3_rot60'
NOISE_SIGMA = 2.0
QUICK = os.environ.get('SOCOVS_BENCH_QUICK', '') not in ('', '0')
LONG_RUN_S = 20.0 if QUICK else 600.0
SHORT_RUN_S = 20.0 if QUICK else 60.0
WARM_UP_S = 3.0
MEMORY_PERIOD_S = 5.0
TARGETS = {'ros_added_p50_ms': 2.0, 'p50_ms': 5.0, 'p99_ms': 15.0, 'watchdog_added_p50_ms': 0.5}
#: the arm's twist input (the mock's): the watchdog's output, or the controller's without the watchdog
ARM_TWIST_TOPIC = 'servo_node/delta_twist_cmds'
CONTROLLER_TWIST_TOPIC = 'visual_servo_controller/twist'      # config/mock_demo.yaml: into the watchdog


def rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def rotation_from_axis_angle(tu: np.ndarray) -> np.ndarray:
    return se3_exp(np.concatenate((np.zeros(3), tu)))[:3, :3]


def raw_cost_ms(frames: int = 300, period_s: float = 0.0) -> np.ndarray:
    """Tracker + SOCO controller per frame without ROS, on noisy 640x480 frames along the servo path.

    The frames are rendered first; with period_s > 0 each call follows a sleep of period_s (the loop's
    cadence), else they run back to back."""
    path = resolve_case(CASE)
    scenario = load_scenario(path)
    target, _ = dot_target(str(path), '')
    tracker = DotTracker(target, scenario.controller_camera)
    points = scenario.target_points
    desired = scenario.desired_pose
    in_camera = points_in_frame(desired, points)
    controller = make_controller(scenario.controller.replace(dt=1 / 30), scenario.controller_camera)
    goal_px = scenario.controller_camera.project(in_camera, distort=False)
    controller.set_goal(ServoGoal(goal_px, in_camera[:, 2], desired))
    costs, images = [], []
    relative = invert_transform(scenario.initial_pose) @ desired
    tu = theta_u(relative[:3, :3])
    for k in range(frames):
        s = k / (frames - 1)     # along the screw from the initial to the desired pose, like the loop
        T = scenario.initial_pose @ transform(rotation_from_axis_angle(s * tu), s * relative[:3, 3])
        images.append(render_target(scenario.camera, target, invert_transform(T),
                                    RenderOptions(noise_sigma=NOISE_SIGMA, seed=k)).image)
    for k, image in enumerate(images):
        if period_s:
            time.sleep(period_s)
        start = time.perf_counter()
        result = tracker.process(image, 'mono8')
        if result.pose is None:
            raise RuntimeError(f'raw cost: the tracker lost the target at frame {k}: {result.reason}')
        pose = result.pose.T_camera_target
        depths = transform_points(pose, points)[:, 2]
        controller.compute(ServoMeasurement(result.points_px, depths, invert_transform(pose)))
        costs.append((time.perf_counter() - start) * 1e3)
    return np.array(costs)


def _measure(processes, recorder, seconds: float):
    """Start the loop, enable it, warm up, record for `seconds` (memory sampled); (start, end, poses
    before, statuses before, memory), the nodes stopped."""
    memory = {name: [] for name in processes.nodes}
    try:
        processes.start()
        if not recorder.spin_until(recorder.ready, 30.0):
            raise RuntimeError(f'the loop did not start (logs in {processes.log_dir})')
        recorder.enable(True)
        recorder.spin(WARM_UP_S)
        start = time.time()
        poses_before, statuses_before = len(recorder.poses), len(recorder.statuses)
        next_sample = time.monotonic()
        while time.time() - start < seconds:
            if time.monotonic() >= next_sample:
                next_sample += MEMORY_PERIOD_S
                for name, process in processes.processes.items():
                    memory[name].append((time.time() - start, rss_mb(process.pid)))
            recorder.spin(0.1)
            if processes.dead():
                raise RuntimeError(f'a node died: {processes.dead()} (logs in {processes.log_dir})')
        end = time.time()
        recorder.spin(0.5)
    finally:
        processes.stop()
        recorder.close()
    return start, end, poses_before, statuses_before, memory


def ros_run(fps: float, seconds: float, tick_on_features: bool = True, watchdog: bool = True) -> dict:
    """Run the loop at `fps` (camera and controller) for `seconds`; latency, drops and memory.

    `watchdog` False: without command_watchdog, the controller's twist straight to the mock."""
    path = resolve_case(CASE)
    scenario = load_scenario(path)
    extra = {'rate_hz': float(fps), 'tick_on_features': tick_on_features, 'converged_feature_px': 1e-6,
             'converged_position_m': 1e-9, 'converged_rotation_deg': 1e-9, 'feature_timeout': 0.5,
             **({} if watchdog else {'twist_topic': ARM_TWIST_TOPIC})}
    parameters = loop_parameters(path, scenario, 'soco', extra)
    parameters['mock_camera_robot'].update({'fps': float(fps), 'noise_sigma': NOISE_SIGMA})
    processes = NodeProcesses(config_dir() / 'mock_demo.yaml', parameters,
                              nodes=NODES if watchdog else tuple(n for n in NODES if n != WATCHDOG))
    recorder = LoopRecorder(processes.domain_id, watchdog=watchdog)
    tracked = {}      # image stamp text -> (tracker receive time s, tracking ms)
    arrived = arrivals(recorder, ARM_TWIST_TOPIC)      # the arm's twists (the watchdog's output)
    sent = arrivals(recorder, CONTROLLER_TWIST_TOPIC) if watchdog else {}    # the controller's
    from diagnostic_msgs.msg import DiagnosticStatus

    def on_tracker_status(msg):
        values = {kv.key: kv.value for kv in msg.values}
        tracked[values['stamp']] = (float(values['received']), float(values['time_ms']))

    recorder.node.create_subscription(DiagnosticStatus, 'feature_tracker/status', on_tracker_status,
                                      RECORD_QOS)
    start, end, poses_before, statuses_before, memory = _measure(processes, recorder, seconds)
    answers = first_answers(recorder.statuses[statuses_before:])
    answered = {k: (float(v['features_received']), float(v['command_published'])) for k, v in answers.items()}
    images = window_images(recorder.poses[poses_before:], start, end)
    at_arm = [(float(k), arrived.get(_microseconds(float(answers[k]['twist_stamp']))))
              for k in images if k in answers]
    both = [k for k in images if k in tracked and k in answered]
    stamp = np.array([float(k) for k in both])
    t_received, tracking_ms = np.array([tracked[k] for k in both]).reshape(-1, 2).T
    c_received, twist = np.array([answered[k] for k in both]).reshape(-1, 2).T
    stages = {'image hop': (t_received - stamp) * 1e3, 'tracking': tracking_ms,
              'features hop': (c_received - t_received) * 1e3 - tracking_ms,
              'control': (twist - c_received) * 1e3}
    return {'fps': fps, 'mode': 'features' if tick_on_features else 'timer', 'images': len(images),
            'not_tracked': sum(k not in tracked for k in images),
            'not_answered': sum(k not in answered for k in images),
            'latency_ms': (twist - stamp) * 1e3, 'stages_ms': stages, 'memory': memory,
            'states': _states(recorder.statuses[statuses_before:]),
            'arm_latency_ms': np.array([(t - s) * 1e3 for s, t in at_arm if t is not None]),
            'hop_ms': np.array([(t - sent[k]) * 1e3 for k, t in arrived.items() if k in sent])}


def arrivals(recorder, topic: str) -> dict:
    """twist stamp (µs) -> when the recorder received the TwistStamped on `topic` (s); filled as it spins."""
    from geometry_msgs.msg import TwistStamped
    received = {}
    recorder.node.create_subscription(
        TwistStamped, topic, lambda m: received.setdefault(
            _microseconds(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), time.time()), RECORD_QOS)
    return received


def _microseconds(seconds: float) -> int:
    """A stamp as an integer key: the controller's status and the twist's header give it within 1 ns."""
    return round(seconds * 1e6)


def chain_run(fps: float, seconds: float) -> dict:
    """The bare rclpy chain (bench/ros_chain.py) at `fps` for `seconds`: latency and unanswered images."""
    domain = private_domain_id()
    env = ros_environment(domain)
    processes = [subprocess.Popen([sys.executable, '-m', 'bench.ros_chain', role, str(fps)], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
                 for role in ('controller', 'tracker', 'camera')]
    recorder = None
    try:
        recorder = LoopRecorder(domain)
        if not recorder.spin_until(lambda: len(recorder.statuses) > 10, 30.0):
            raise RuntimeError('the bare rclpy chain did not start')
        recorder.spin(WARM_UP_S)
        start = time.time()
        poses_before, statuses_before = len(recorder.poses), len(recorder.statuses)
        recorder.spin(seconds)
        end = time.time()
        recorder.spin(0.5)
    finally:
        stop_processes(processes, 10.0)
        if recorder is not None:
            recorder.close()
        release_domain_id(domain)
    answered = {k: float(v['command_published'])
                for k, v in first_answers(recorder.statuses[statuses_before:]).items()}
    images = window_images(recorder.poses[poses_before:], start, end)
    both = [k for k in images if k in answered]
    return {'images': len(images), 'not_answered': len(images) - len(both),
            'latency_ms': np.array([(answered[k] - float(k)) * 1e3 for k in both])}


def first_answers(statuses) -> dict:
    """Image stamp text -> the values of the first 'servoing' controller status that answered it."""
    answered = {}
    for _, state, values in statuses:
        if state == 'servoing':
            answered.setdefault(values['features_stamp'], values)
    return answered


def window_images(poses, start: float, end: float) -> list:
    """The stamps of the images (one camera pose each) inside [start, end - 0.5 s], as the nodes write
    them (text)."""
    return [f'{t:.9f}' for t, _ in poses if start <= t <= end - 0.5]


def _states(statuses) -> dict:
    counts = {}
    for _, state, _ in statuses:
        counts[state] = counts.get(state, 0) + 1
    return counts


def memory_growth(samples, warm_up_s: float = 10.0):
    """(first-third median, last-third median) of the RSS samples after the warm-up (MB)."""
    values = np.array([mb for t, mb in samples if t >= warm_up_s] or [mb for _, mb in samples])
    third = max(1, len(values) // 3)
    return float(np.median(values[:third])), float(np.median(values[-third:]))


def watchdog_callback_us(commands: int = 2000) -> np.ndarray:
    """The watchdog's own work per joint command (µs): its subscription callback in-process (check and
    publish of the serialized Float64MultiArray), without the executor, the wake-up and DDS."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from socovs_ros.nodes.command_watchdog import CommandWatchdogNode
    domain = private_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    urdf = load_scenario(resolve_case('a255_exp3_rot60')).robot.model_path
    try:
        node = CommandWatchdogNode(context=context, parameter_overrides=[
            Parameter('space', value='joint'), Parameter('robot_description_file', value=urdf)])
        data = serialize_message(Float64MultiArray(data=[0.01] * node.robot.n))
        costs = []
        for _ in range(commands):
            node.gate.heartbeat(time.monotonic())
            start = time.perf_counter()
            node._on_joint_command(data)
            costs.append((time.perf_counter() - start) * 1e6)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        release_domain_id(domain)
    return np.array(costs)


def watchdog_comparison(seconds: float) -> tuple:
    """The 30 Hz loop without and with command_watchdog, alternating (two runs each of seconds / 2):
    image stamp to the arm's twist topic delivering the answering twist here; (report lines, checks)."""
    pooled, hops = {False: [], True: []}, []
    for watchdog in (False, True, False, True):
        result = ros_run(30.0, seconds / 2, watchdog=watchdog)
        pooled[watchdog].append(result['arm_latency_ms'])
        hops.append(result['hop_ms'])
    latency = {w: np.concatenate(parts) for w, parts in pooled.items()}
    hop = np.concatenate(hops)
    if not all(v.size for v in latency.values()):
        return ['', f'Command watchdog: no answered image ({ {w: v.size for w, v in latency.items()} })'], \
            [('command_watchdog: images answered', False)]
    added = np.percentile(latency[True], 50) - np.percentile(latency[False], 50)
    lines = ['', f'Command watchdog: image stamp to the arm\'s twist topic ({ARM_TWIST_TOPIC}) delivering '
             f'the answering twist (to the recorder), 30 Hz, runs alternating without / with it '
             f'({seconds / 2:g} s each, two of each):', '',
             '| loop | images | p50 (ms) | p99 (ms) |', '|---|---|---|---|']
    for watchdog, name in ((False, 'controller -> mock'), (True, 'controller -> command_watchdog -> mock')):
        v = latency[watchdog]
        lines.append(f'| {name} | {v.size} | {np.percentile(v, 50):.2f} | {np.percentile(v, 99):.2f} |')
    target = TARGETS['watchdog_added_p50_ms']
    own = watchdog_callback_us()
    lines += ['', f'The watchdog adds {added:.2f} ms at p50 (target <= {target:g} ms). Paired, per command '
              f'of the runs with it: the arm\'s twist arrives {np.percentile(hop, 50):.2f} ms (p50; p90 '
              f'{np.percentile(hop, 90):.2f} ms) after the controller\'s own ({hop.size} commands). The '
              f'watchdog\'s own work per joint command (its callback in-process): p50 '
              f'{np.percentile(own, 50):.1f} µs, p90 {np.percentile(own, 90):.1f} µs; the rest of the hop is '
              'the wake-up of a fourth process, the rclpy executor and DDS.']
    return lines, [(f'command_watchdog adds <= {target:g} ms at p50', added <= target)]


def _memory_lines(memory: dict, checks: list) -> list:
    """The memory table of the long run; a flat-memory check per node appended to `checks`."""
    lines = ['', f'Memory (VmRSS, MB) over the {LONG_RUN_S:g} s run at 30 Hz: median of the first vs the '
             'last third of the samples after 10 s (5 s apart):', '', '| node | first | last | growth |',
             '|---|---|---|---|']
    for name, samples in memory.items():
        first, last = memory_growth(samples)
        checks.append((f'memory of {name} flat', last - first <= max(5.0, 0.05 * first)))
        lines.append(f'| {name} | {first:.1f} | {last:.1f} | {last - first:+.1f} |')
    return lines


def run():
    raw = raw_cost_ms()
    raw_p50 = float(np.percentile(raw, 50))
    raw_paced = raw_cost_ms(period_s=1.0 / 30.0)
    runs = [ros_run(30.0, LONG_RUN_S), ros_run(100.0, SHORT_RUN_S), ros_run(30.0, SHORT_RUN_S / 2, False)]
    chains = {fps: chain_run(fps, SHORT_RUN_S) for fps in (30.0, 100.0)}
    watchdog_lines, checks = watchdog_comparison(SHORT_RUN_S)
    lines = [f'## ROS 2 loop: end-to-end latency, drops, memory ({"quick" if QUICK else "full"} mode)', '',
             f'Case {CASE} (640x480, 4 dots, image noise σ {NOISE_SIGMA:g}), SOCO servoing on every tick, '
             f'four node processes (controller -> command_watchdog -> mock). Long run {LONG_RUN_S:g} s at '
             f'30 Hz, short runs {SHORT_RUN_S:g} s'
             f'{" (SOCOVS_BENCH_QUICK=1)" if QUICK else ""}.', '',
             f'Raw DotTracker.process + SOCO compute without ROS, same frames: p50 {raw_p50:.2f} ms, '
             f'p99 {np.percentile(raw, 99):.2f} ms back to back ({len(raw)} frames); paced at 30 Hz: p50 '
             f'{np.percentile(raw_paced, 50):.2f} ms, p99 {np.percentile(raw_paced, 99):.2f} ms.', '',
             'The floor, bench/ros_chain.py (the same three processes, topics, messages and QoS in bare '
             'rclpy, no work): ' + '; '.join(
                 f'{fps:g} Hz p50 {np.percentile(c["latency_ms"], 50):.2f} ms, p99 '
                 f'{np.percentile(c["latency_ms"], 99):.2f} ms, {c["not_answered"]} of {c["images"]} '
                 'unanswered' for fps, c in chains.items()) + '.', '',
             '| asked rate | tick | images (achieved Hz) | latency p50 (ms) | p99 (ms) | max (ms) '
             '| ROS adds at p50 (ms) | not tracked | not answered |', '|---|---|---|---|---|---|---|---|---|']
    for r in runs:
        lat = r['latency_ms']
        duration = LONG_RUN_S if r is runs[0] else (SHORT_RUN_S if r is runs[1] else SHORT_RUN_S / 2)
        achieved = r['images'] / max(duration - 0.5, 1e-9)
        if lat.size == 0:
            lines.append(f'| {r["fps"]:g} Hz | {r["mode"]} | {r["images"]} | no answered image: '
                         f'{r["states"]} |')
            checks.append((f'{r["fps"]:g} Hz {r["mode"]}: images answered', False))
            continue
        p50, p99 = np.percentile(lat, 50), np.percentile(lat, 99)
        lines.append(f'| {r["fps"]:g} Hz | {r["mode"]} | {r["images"]} ({achieved:.0f} Hz) | {p50:.2f} '
                     f'| {p99:.2f} | {lat.max():.2f} | {p50 - raw_p50:.2f} | {r["not_tracked"]} '
                     f'| {r["not_answered"]} |')
        if r['mode'] == 'features':
            name = f'{r["fps"]:g} Hz'
            checks += [(f'{name}: ROS adds <= {TARGETS["ros_added_p50_ms"]:g} ms at p50', p50 - raw_p50
                        <= TARGETS['ros_added_p50_ms']),
                       (f'{name}: p50 <= {TARGETS["p50_ms"]:g} ms', p50 <= TARGETS['p50_ms']),
                       (f'{name}: p99 <= {TARGETS["p99_ms"]:g} ms', p99 <= TARGETS['p99_ms'])]
            if r['fps'] == 30.0:
                checks.append(('30 Hz: no frame dropped', r['not_tracked'] == 0 and r['not_answered'] == 0))
    lines += ['', 'Where the time goes (event-driven ticks; ms, p50 / p90): image hop = image stamp to the '
              "tracker's callback; features hop = end of tracking to the controller holding features and "
              "pose (the tracker's messages, DDS, the controller's two callbacks); control = to the twist's "
              'stamp.',
              '', '| asked rate | image hop | tracking | features hop | control |', '|---|---|---|---|---|']
    for r in runs:
        if r['mode'] == 'features' and r['latency_ms'].size:
            cells = ' | '.join(f'{np.percentile(v, 50):.2f} / {np.percentile(v, 90):.2f}'
                               for v in r['stages_ms'].values())
            lines.append(f'| {r["fps"]:g} Hz | {cells} |')
    lines += _memory_lines(runs[0]['memory'], checks) + watchdog_lines + ['', 'Targets:', '']
    lines += [f'- {"met" if good else "NOT met"}: {what}' for what, good in checks]
    lines += ['', 'The timer row (controller at rate_hz, camera at the same rate) adds the wait for the next '
              'tick: up to one period.', '']
    return '\n'.join(lines), all(good for _, good in checks)


if __name__ == '__main__':
    report, _ = run()
    print(report)
