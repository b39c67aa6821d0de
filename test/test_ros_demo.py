"""socovs-demo (`make demo`): runs the loop to convergence, writes figures, summaries and a rosbag2
(MCAP, read back here with rosbags' reader), cleans up; on the A255 (make demo's default) in joint space
with the joint trajectories and metrics."""
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.loop_recorder import longest_gap

DEMO = str(Path(sys.executable).parent / 'socovs-demo')
CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
#: What the demo's bag must hold: topic -> ROS 2 type (the free-flying mock of Case 1 publishes no joint
#: states)
DEBUG_IMAGE = '/feature_tracker/debug_image/compressed'
BAG_TYPES = {'/camera/image_raw': 'sensor_msgs/msg/Image',
             '/camera/camera_info': 'sensor_msgs/msg/CameraInfo',
             '/feature_tracker/features': 'geometry_msgs/msg/PolygonStamped',
             '/feature_tracker/target_pose': 'geometry_msgs/msg/PoseStamped',
             '/feature_tracker/status': 'diagnostic_msgs/msg/DiagnosticStatus',
             '/mock_camera_robot/camera_pose': 'geometry_msgs/msg/PoseStamped',
             '/servo_node/delta_twist_cmds': 'geometry_msgs/msg/TwistStamped',
             '/visual_servo_controller/status': 'diagnostic_msgs/msg/DiagnosticStatus',
             '/command_watchdog/status': 'diagnostic_msgs/msg/DiagnosticStatus',
             '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
             DEBUG_IMAGE: 'sensor_msgs/msg/CompressedImage'}


def node_processes_using(marker: str):
    """PIDs of live processes whose command line mentions `marker`."""
    pids = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
            except OSError:
                continue
            if marker in cmdline and 'socovs-demo' not in cmdline:
                pids.append(int(entry.name))
    return pids


@pytest.mark.parametrize('args, message', [
    (['--case', 'no_such_case'], "scenario 'no_such_case': no such file"),
    (['--method', 'mpc'], "argument --method: invalid choice: 'mpc'"),
    (['-p', 'lambda=0.9'], 'expected NAME:=VALUE'),
])
def test_bad_arguments_exit_2_with_one_line(args, message):
    result = subprocess.run([DEMO, *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_demo_converges_and_writes_figures_and_summaries(tmp_path):
    out = tmp_path / 'out'
    command = [DEMO, '--case', 'case1_general', '--out', str(out), '--timeout', '40',
               '-p', 'convergence_time_constant:=1.0']
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'case1_general_soco_ros.json').read_text())
    assert summary['status'] == 'converged' and summary['method'] == 'soco'
    assert summary['final_feature_error_px'] < 1.0 and summary['controller_ticks'] > 100
    assert (out / 'case1_general_soco_ros.md').read_text().startswith('# case1_general_soco_ros')
    assert list(out.glob('*.png'))
    assert 'converged' in result.stdout and 'wrote' in result.stdout
    assert 'tick' in result.stderr    # progress every few seconds
    check_bag(out / 'case1_general_soco_ros_bag', summary)


def twist_values(msg) -> tuple:
    twist = msg.twist
    return (twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z)


def check_bag(path: Path, summary: dict):
    """The rosbag2 read back: topics, types, counts, and the run's end (arm at the goal, zero twist)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    # the bag, and the target the run used (socovs-track --bag reads it)
    assert {p.name for p in path.iterdir()} == {'metadata.yaml', f'{path.name}.mcap', 'target.yaml'}
    assert (path / f'{path.name}.mcap').read_bytes()[:8] == b'\x89MCAP0\r\n'   # the MCAP magic
    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == BAG_TYPES
        counts, times, last = dict.fromkeys(types, 0), {topic: [] for topic in types}, {}
        servo_start = None        # the first moving twist (the watchdog sends zeros from its start on)
        for connection, receive_ns, data in reader.messages():
            counts[connection.topic] += 1
            times[connection.topic].append(receive_ns * 1e-9)
            last[connection.topic] = data
            if connection.topic == '/servo_node/delta_twist_cmds' and servo_start is None and \
                    any(twist_values(typestore.deserialize_cdr(data, 'geometry_msgs/msg/TwistStamped'))):
                servo_start = receive_ns * 1e-9
        assert counts == {c.topic: c.msgcount for c in reader.connections}   # file and metadata agree
        image = next(typestore.deserialize_cdr(data, 'sensor_msgs/msg/Image') for connection, _, data
                     in reader.messages([c for c in reader.connections if c.topic == '/camera/image_raw']))
        debug = [typestore.deserialize_cdr(data, 'sensor_msgs/msg/CompressedImage') for connection, _, data
                 in reader.messages([c for c in reader.connections if c.topic == DEBUG_IMAGE])]
    features = counts['/feature_tracker/features']
    assert features == summary['features_received']          # the messages the summary was computed on
    # each topic is recorded from the moment discovery matched its publisher: compare rates, not counts
    rate = {topic: (len(t) - 1) / (t[-1] - t[0]) for topic, t in times.items() if len(t) > 1}

    def servo_gap(stamps):
        return longest_gap([t for t in stamps if t >= servo_start])

    for topic in ('/camera/image_raw', '/camera/camera_info', '/feature_tracker/status',
                  '/feature_tracker/target_pose', '/mock_camera_robot/camera_pose',
                  '/visual_servo_controller/status'):
        # one per image, like the features (the controller ticks on each); images and CameraInfo
        # best effort, as the tracker receives them
        assert rate[topic] >= 0.9 * rate['/feature_tracker/features'], (topic, rate)
        # while servoing, no longer hole than the loop itself had (a loaded machine stalls the features too)
        assert servo_gap(times[topic]) < servo_gap(times['/feature_tracker/features']) + 0.1, topic
    assert counts['/servo_node/delta_twist_cmds'] > 100
    check_debug_image(debug, rate[DEBUG_IMAGE], (image.width, image.height))
    assert (image.width, image.height, image.encoding) == (512, 512, 'mono8')
    assert len(image.data) == image.step * image.height
    velocity = twist_values(typestore.deserialize_cdr(last['/servo_node/delta_twist_cmds'],
                                                      'geometry_msgs/msg/TwistStamped'))
    assert not any(velocity)                                     # stopped at the goal
    pose = typestore.deserialize_cdr(last['/mock_camera_robot/camera_pose'], 'geometry_msgs/msg/PoseStamped')
    goal = load_scenario(CASES / 'case1_general.yaml').desired_pose[:3, 3]
    position = np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])
    assert np.linalg.norm(position - goal) < 0.002               # 2x the convergence threshold of Case 1


def check_debug_image(debug: list, rate: float, size: tuple):
    """The tracker's JPEG debug image, at most debug_image_rate (5 Hz): the last frame shows the found
    dots (green) and the taught desired features (magenta diamonds)."""
    assert len(debug) > 10 and rate < 5.5 and debug[-1].format == 'bgr8; jpeg compressed bgr8'
    last = cv2.imdecode(np.frombuffer(bytes(debug[-1].data), np.uint8), cv2.IMREAD_COLOR).astype(int)
    assert (last.shape[1], last.shape[0]) == size
    blue, green, red = last[..., 0], last[..., 1], last[..., 2]
    assert np.count_nonzero((green > 150) & (blue < 90) & (red < 90)) > 40
    assert np.count_nonzero((red > 170) & (blue > 170) & (green < 110)) > 20


#: and with an arm, besides those (joint space: no twist)
ARM_BAG_TYPES = {**{k: v for k, v in BAG_TYPES.items() if k != '/servo_node/delta_twist_cmds'},
                 '/joint_states': 'sensor_msgs/msg/JointState',
                 '/forward_velocity_controller/commands': 'std_msgs/msg/Float64MultiArray'}


def png_size(path: Path) -> tuple:
    """(width, height) from the PNG's IHDR chunk."""
    return struct.unpack('>II', path.read_bytes()[16:24])


def test_demo_on_the_a255_reports_the_executed_joints(tmp_path):
    out = tmp_path / 'out'
    result = subprocess.run([DEMO, '--case', 'a255_exp3_rot60', '--out', str(out), '--timeout', '40'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'a255_exp3_rot60_soco_ros.json').read_text())
    assert summary['status'] == 'converged' and summary['space'] == 'joint'
    assert summary['joint_limits_violated'] is False and 0.0 < summary['min_joint_margin']
    assert 0.0 < summary['max_joint_speed_ratio'] <= 1.0
    assert summary['joint_states_received'] > 100 and summary['joint_commands_received'] > 100
    assert 'arm (joint space): min joint margin' in result.stdout
    assert png_size(out / 'a255_exp3_rot60_soco_ros.png') == (800, 900)   # three rows: (e), (f) the joints
    robot = load_scenario(CASES / 'a255_exp3_rot60.yaml').robot.model
    with Reader(out / 'a255_exp3_rot60_soco_ros_bag') as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == ARM_BAG_TYPES
        typestore = get_typestore(Stores.ROS2_JAZZY)
        states = [typestore.deserialize_cdr(data, 'sensor_msgs/msg/JointState') for _, _, data in
                  reader.messages([c for c in reader.connections if c.topic == '/joint_states'])]
    assert tuple(states[-1].name) == tuple(robot.joint_names)
    q = np.array([s.position for s in states])
    speed_ratio = np.abs(np.array([s.velocity for s in states]) / robot.velocity).max()
    # the bag holds the whole run, the summary the part from enabling on
    margin = np.minimum(q - robot.lower, robot.upper - q).min()
    assert 0.0 < margin <= summary['min_joint_margin'] + 1e-12
    assert summary['max_joint_speed_ratio'] == pytest.approx(speed_ratio, abs=1e-12)
    # the bag replays through socovs-track with no flag but --out: its target.yaml is the run's target
    replay = subprocess.run([str(Path(DEMO).parent / 'socovs-track'), '--bag',
                             str(out / 'a255_exp3_rot60_soco_ros_bag'), '--out', str(tmp_path / 'replay')],
                            capture_output=True, text=True, timeout=300)
    frames = json.loads((tmp_path / 'replay' / 'frames.json').read_text())
    ok = sum(f['status'] == 'ok' for f in frames)
    assert len(frames) > 100 and ok >= 0.99 * len(frames), replay.stdout[-1000:] + replay.stderr


def test_demo_stops_its_nodes_on_ctrl_c(tmp_path):
    scenario = tmp_path / 'marked_case.yaml'   # a unique path on the nodes' command lines
    shutil.copy(CASES / 'case1_general.yaml', scenario)
    demo = subprocess.Popen([DEMO, '--case', str(scenario), '--out', str(tmp_path / 'out')],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while len(node_processes_using(str(scenario))) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(node_processes_using(str(scenario))) == 3
        time.sleep(2.0)
        demo.send_signal(signal.SIGINT)
        _, stderr = demo.communicate(timeout=30)
    finally:
        if demo.poll() is None:
            demo.kill()
        for pid in node_processes_using(str(scenario)):
            os.kill(pid, signal.SIGKILL)
    assert demo.returncode == 130 and 'interrupted' in stderr
    assert node_processes_using(str(scenario)) == []
