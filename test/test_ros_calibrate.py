"""socovs-calibrate online against mock_camera_robot (images with noise of 3 grey levels): the arm
driven through the stations, the bag solved, the mock's (off-nominal) mount recovered within 1 mm and
0.2 degrees."""
import subprocess
import time
from pathlib import Path

import yaml

from socovs_ros.tools.hand_eye_sim import CASE, TRUE_HAND_EYE, hand_eye_error
from socovs_ros.core.pose import transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.tools.ros_processes import executable, stop_processes

ROOT = Path(__file__).resolve().parents[1]


def true_mount_case(tmp_path: Path) -> Path:
    """The rig's case with the mock's camera at TRUE_HAND_EYE (the calibration plans with the nominal)."""
    data = yaml.safe_load(Path(CASE).read_text())
    xyz, rpy = xyz_rpy_deg_from_transform(TRUE_HAND_EYE)
    data['robot']['model'] = str(ROOT / 'config' / 'robots' / 'crs_a255.urdf')
    data['robot']['hand_eye'] = {'xyz': [float(v) for v in xyz], 'rpy_deg': [float(v) for v in rpy]}
    path = tmp_path / 'true_mount.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_online_calibration_through_the_mock_recovers_the_mount(ros_domain, tmp_path):
    case = true_mount_case(tmp_path)
    log = open(tmp_path / 'mock.log', 'w')
    mock = subprocess.Popen([executable('mock_camera_robot'), '--ros-args', '-p', f'scenario:={case}',
                             '-p', 'fps:=15.0', '-p', 'noise_sigma:=3.0'],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        out = tmp_path / 'hand_eye.yaml'
        run = subprocess.run([executable('socovs-calibrate'), 'online', '--target', str(case),
                              '--out', str(out),
                              '--bag-dir', str(tmp_path / 'bag'), '--stations', '15', '--rest-s', '1.2',
                              '--max-joint-speed', '0.6'],
                             capture_output=True, text=True, timeout=600)
    finally:
        stop_processes([mock])
        log.close()
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert run.stdout.count('recorded') == 15
    values = yaml.safe_load(out.read_text())['visual_servo_controller']['ros__parameters']['hand_eye']
    mm, deg = hand_eye_error(transform_from_xyz_rpy_deg(values[:3], values[3:]), TRUE_HAND_EYE)
    assert mm < 1.0 and deg < 0.2, run.stdout[-1500:]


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
