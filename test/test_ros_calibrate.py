"""socovs-calibrate online against mock_camera_robot (images with noise of 3 grey levels), as
docs/real_robot.md's steps 6 and 7: the arm driven through the stations, the bag solved, the mock's
(off-nominal) mount recovered within 1 mm and 0.2 degrees; then config/crs_a255.yaml with that
hand-eye file servos the mock arm to convergence. And the gate: the arm stopped when joint_states stop."""
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from socovs_ros.core.metrics import trajectory_metrics
from socovs_ros.core.pose import transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.tools.hand_eye_sim import hand_eye_error
from socovs_ros.tools.loop_recorder import run_loop
from socovs_ros.tools.ros_processes import (executable, private_domain_id, release_domain_id, ros_environment,
                                            stop_processes)

ROOT = Path(__file__).resolve().parents[1]
#: experiment 1 on the A255: config/crs_a255.yaml's goal is this experiment's
CASE = ROOT / 'config' / 'cases' / 'a255_exp1_translation.yaml'
#: the mock's true mount: 6 mm further along tool0's z and turned 2 degrees about it, off the nominal
#: (0, 0, 50 mm) the calibration plans with. Only along and about the roll axis, so that the 5-DOF arm
#: can still reach the case's goal pose exactly (an x/y offset or a tilt of the camera moves the goal
#: off the arm's reachable poses: servoing then stops short, at 1.7 px here, for want of a sixth joint).
TRUE_HAND_EYE = transform_from_xyz_rpy_deg([0.0, 0.0, 0.056], [0.0, 0.0, 2.0])


def true_mount_case(tmp_path: Path) -> Path:
    """The case with the mock's camera at TRUE_HAND_EYE (the calibration plans with the nominal)."""
    data = yaml.safe_load(CASE.read_text())
    xyz, rpy = xyz_rpy_deg_from_transform(TRUE_HAND_EYE)
    data['robot']['model'] = str(ROOT / 'config' / 'robots' / 'crs_a255.urdf')
    data['robot']['hand_eye'] = {'xyz': [float(v) for v in xyz], 'rpy_deg': [float(v) for v in rpy]}
    path = tmp_path / 'true_mount.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope='module')
def calibrated(tmp_path_factory):
    """(case, hand_eye.yaml, the run) of `socovs-calibrate online` through the mock of the true mount."""
    tmp_path = tmp_path_factory.mktemp('online')
    case = true_mount_case(tmp_path)
    domain = private_domain_id()
    env = ros_environment(domain)
    log = open(tmp_path / 'mock.log', 'w')
    mock = subprocess.Popen([executable('mock_camera_robot'), '--ros-args', '-p', f'scenario:={case}',
                             '-p', 'fps:=15.0', '-p', 'noise_sigma:=3.0'],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
    try:
        out = tmp_path / 'hand_eye.yaml'
        run = subprocess.run([executable('socovs-calibrate'), 'online', '--target', str(case),
                              '--out', str(out), '--bag-dir', str(tmp_path / 'bag'), '--stations', '15',
                              '--rest-s', '1.2', '--max-joint-speed', '0.6'],
                             capture_output=True, text=True, timeout=600, env=env)
    finally:
        stop_processes([mock])
        log.close()
        release_domain_id(domain)
    return case, out, run


def test_online_calibration_through_the_mock_recovers_the_mount(calibrated):
    _, out, run = calibrated
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert run.stdout.count('recorded') == 15
    values = yaml.safe_load(out.read_text())['visual_servo_controller']['ros__parameters']['hand_eye']
    mm, deg = hand_eye_error(transform_from_xyz_rpy_deg(values[:3], values[3:]), TRUE_HAND_EYE)
    assert mm < 1.0 and deg < 0.2, run.stdout[-1500:]


def test_the_crs_a255_config_with_the_calibrated_hand_eye_servos_the_mock_arm(calibrated, loop):
    """Step 7: config/crs_a255.yaml plus the hand-eye file, the URDF on robot_description (as
    robot_state_publisher), sped up as test_ros_arm's test of the same file. This shows the bring-up,
    not that the calibration was needed: with the placeholder hand-eye the loop converges too (the
    image feedback absorbs a 6 mm, 2 degree mount error on this task; measured once)."""
    from std_msgs.msg import String

    from socovs_ros.nodes.conversions import DESCRIPTION_QOS
    case, out, run = calibrated
    assert run.returncode == 0, run.stderr[-1000:]
    hand_eye = yaml.safe_load(out.read_text())['visual_servo_controller']['ros__parameters']['hand_eye']
    scenario_target = {'target_file': ''}   # the dots the mock renders
    faster = {'convergence_time_constant': 2.0, 'linear_velocity_limit': 0.2, 'angular_velocity_limit': 1.0}
    servo = loop(str(case), 'soco', {**faster, **scenario_target, 'hand_eye': hand_eye},
                 params_file='crs_a255.yaml', tracker=scenario_target, fast=False)
    recorder = servo.recorder
    assert recorder.spin_until(lambda: recorder.statuses and 'robot_description' in recorder.statuses[-1][2]
                               .get('reason', ''), 30.0), recorder.statuses[-1:]
    publisher = recorder.node.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
    publisher.publish(String(data=(ROOT / 'config' / 'robots' / 'crs_a255.urdf').read_text()))
    status, reason, _ = run_loop(recorder, servo.processes, 60.0)
    assert status == 'converged', reason
    metrics = trajectory_metrics(servo.trajectory())
    assert metrics['final_feature_error_px'] < 2 * servo.scenario.convergence.feature_px
    assert metrics['final_position_error_m'] < 2 * servo.scenario.convergence.position_m


def test_online_calibration_stops_the_arm_when_joint_states_stop(ros_domain, tmp_path):
    """The mock killed after the first station: the routine commands zero and exits 2 with the reason."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray
    case = true_mount_case(tmp_path)
    mock = subprocess.Popen([executable('mock_camera_robot'), '--ros-args', '-p', f'scenario:={case}',
                             '-p', 'fps:=15.0'], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node('command_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    commands = []
    node.create_subscription(Float64MultiArray, 'forward_velocity_controller/commands',
                             lambda m: commands.append(list(m.data)), 10)
    routine = subprocess.Popen([executable('socovs-calibrate'), 'online', '--target', str(case), '--out',
                                str(tmp_path / 'hand_eye.yaml'), '--bag-dir', str(tmp_path / 'bag')],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = routine.stdout.readline()          # 'station 1/15 recorded', then the arm moves on
        assert 'station 1/15 recorded' in first, routine.stderr.read() if routine.poll() is not None else ''
        deadline = time.monotonic() + 20.0
        while not any(any(v != 0.0 for v in c) for c in commands[-3:]) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)      # moving towards station 2
        assert any(any(v != 0.0 for v in c) for c in commands), 'the arm never moved'
        stop_processes([mock])
        deadline = time.monotonic() + 20.0
        while routine.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
        _, stderr = routine.communicate(timeout=10)
    finally:
        if routine.poll() is None:
            routine.kill()
        stop_processes([mock])
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert routine.returncode == 2 and 'no joint_states for 0.5 s: stopped' in stderr
    assert commands and all(v == 0.0 for v in commands[-1])      # the arm's last command: zero
    assert not (tmp_path / 'hand_eye.yaml').exists()
