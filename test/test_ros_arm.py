"""The CRS-A255 in joint space through ROS: three processes, the arm's joint_states and joint commands.

mock_camera_robot is the kinematic arm of the case's robot: section (joint_states, the
JointGroupVelocityController's `forward_velocity_controller/commands`), visual_servo_controller plans
the joint velocity with joint-space SOCO, with config/mock_demo.yaml as `make demo` uses it (τ = 2 s at
30 Hz). From the recording of the whole run: convergence; every joint inside its range and every joint
speed inside its limit, both from the EXECUTED joint states (the limits read from the URDF here with
ElementTree, not through core.robot; the speeds both as reported and as the difference quotient of the
positions); the TRUE image points (the mock's ~/camera_pose, projected) inside the image bounds within
the latency allowance of the other loop tests.
"""
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from socovs_ros.core.metrics import past_bounds_px, trajectory_metrics
from socovs_ros.nodes import conversions as c
from socovs_ros.nodes.conversions import RECORD_QOS
from socovs_ros.tools.loop_recorder import joint_summary, run_loop
from test_ros_border_cases import BOUNDS_TOLERANCE_PX

SERVO_TIMEOUT_S = 40.0
#: |Δq/Δt| between two joint states: the stamps are the mock's clock at publishing, the positions its
#: integration up to then; their quotient is an average of the executed q̇, within the limit up to
#: rounding of the stamps (ns).
SPEED_TOLERANCE = 1e-6
#: rad of joint_limit_margin the loop may use (see the test).
JOINT_MARGIN_ALLOWANCE = 0.005
CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'


def urdf_limits(path: str, names) -> tuple:
    """(lower, upper, velocity) of the named joints, read from the URDF's <limit> tags (the robot's own
    <joint> elements, not those of its <ros2_control> section)."""
    joints = {j.get('name'): j.find('limit') for j in ET.parse(path).getroot().findall('joint')}
    limits = np.array([[float(joints[n].get(k)) for k in ('lower', 'upper', 'velocity')] for n in names])
    return limits[:, 0], limits[:, 1], limits[:, 2]


def in_model_order(states, names) -> tuple:
    """Stamps (N,), positions and velocities (N, n) of the recorded joint states, in `names`' order."""
    stamps = np.array([s[0] for s in states])
    index = [[list(s[1]).index(n) for n in names] for s in states]
    q = np.array([s[2][k] for s, k in zip(states, index)])
    qdot = np.array([s[3][k] for s, k in zip(states, index)])
    return stamps, q, qdot


@pytest.mark.parametrize('case', ['a255_exp3_rot60', 'a255_border_rot90'])
def test_joint_space_soco_through_ros_holds_the_joint_limits_and_the_image_bounds(case, loop):
    run = loop(case, 'soco', fast=False)
    tracker = []     # the tracker's statuses other than ok: why a loop went lost, if it does

    def not_ok(m):
        if m.message != 'ok':
            tracker.append((m.message, c.diagnostic_values(m).get('reason', '')))
    run.recorder.node.create_subscription(DiagnosticStatus, 'feature_tracker/status', not_ok, RECORD_QOS)
    status, reason, servo_s = run_loop(run.recorder, run.processes, SERVO_TIMEOUT_S)
    assert status == 'converged', (reason, run.processes.dead(), tracker[-3:])
    run.recorder.spin(0.2)
    scenario, recorder = run.scenario, run.recorder
    trajectory = run.trajectory()
    metrics = trajectory_metrics(trajectory)
    assert metrics['final_feature_error_px'] < 2 * scenario.convergence.feature_px
    assert metrics['final_position_error_m'] < 2 * scenario.convergence.position_m

    # the joints: every state the mock reported, from start-up on
    names = scenario.robot.model.joint_names
    lower, upper, speed = urdf_limits(scenario.robot.model_path, names)
    stamps, q, qdot = in_model_order(sorted(recorder.joint_states, key=lambda s: s[0]), names)
    assert len(stamps) > 300 and recorder.joint_states[-1][1] == tuple(names)
    margin = np.minimum(q - lower, upper - q)
    worst = names[margin.min(axis=0).argmin()]
    assert margin.min() > 0.0, f'{worst} left its range by {-margin.min():.4f} rad'
    # the margin holds over the time a command is held, from the joint state moved by the commands sent
    # since it was measured (measured 0.0195-0.0198 rad of 0.02, with 3 CPU burners too; 0.0146 under a
    # CI load before that motion was counted): what is left is the hop from the controller to the arm
    assert margin.min() > scenario.controller.joint_limit_margin - JOINT_MARGIN_ALLOWANCE
    assert np.abs(qdot / speed).max() <= 1.0
    quotient = np.diff(q, axis=0) / np.diff(stamps)[:, None]
    assert np.abs(quotient / speed).max() <= 1.0 + SPEED_TOLERANCE
    # the arm moved on the controller's joint commands (not on a twist), each inside the speed box
    commands = np.array([values for _, values in recorder.joint_commands])
    assert len(commands) > 100 and not recorder.twists
    assert np.abs(commands / speed).max() <= 1.0
    # the demo's summary of the same recording agrees with the URDF's limits
    summary = joint_summary(recorder, scenario.robot.model, recorder.enabled_at)
    after = stamps >= stamps[stamps <= recorder.enabled_at].max(initial=-np.inf)
    assert summary['min_joint_margin'] == pytest.approx(margin[after].min(), abs=1e-12)
    assert summary['joint_limits_violated'] is False
    assert summary['max_joint_speed_ratio'] == pytest.approx(np.abs(qdot[after] / speed).max(), abs=1e-12)

    # the true image points, from enabling on (each camera pose projected with the true camera)
    points = trajectory.features_px
    assert len(points) > 100
    bounds = scenario.image_bounds or (0.0, 0.0, scenario.camera.width, scenario.camera.height)
    outside = past_bounds_px(points, bounds)
    assert outside <= BOUNDS_TOLERANCE_PX, f'a point went {outside:.2f} px beyond the bounds'
    print(f'\n{scenario.name}: converged in {servo_s:.1f} s of servoing, final error '
          f'{metrics["final_feature_error_px"]:.3f} px, {-outside:.2f} px inside the bounds, '
          f'smallest joint margin {margin.min():.4f} rad ({worst}), '
          f'largest |q̇|/limit {np.abs(qdot / speed).max():.3f}')


def test_the_crs_a255_config_servos_the_arm_in_joint_space_on_the_robot_description_topic(loop):
    """config/crs_a255.yaml in the tracker and the controller (space: joint, the URDF from the
    robot_description topic, published here as robot_state_publisher would), on experiment 1 placed in
    the A255's workspace (the file's goal is experiment 1's), sped up: τ = 2 s and higher camera limits."""
    from std_msgs.msg import String

    from socovs_ros.nodes.conversions import DESCRIPTION_QOS
    scenario_target = {'target_file': ''}   # the dots the mock renders, not those of crs_a255_dots.yaml
    faster = {'convergence_time_constant': 2.0, 'linear_velocity_limit': 0.1, 'angular_velocity_limit': 0.5}
    run = loop('a255_exp1_translation', 'soco', {**faster, **scenario_target}, params_file='crs_a255.yaml',
               tracker=scenario_target, fast=False)
    recorder = run.recorder
    assert recorder.spin_until(lambda: recorder.statuses and 'robot_description' in recorder.statuses[-1][2]
                               .get('reason', ''), 30.0), recorder.statuses[-1:]
    publisher = recorder.node.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
    publisher.publish(String(data=Path(run.scenario.robot.model_path).read_text()))
    status, reason, _ = run_loop(recorder, run.processes, SERVO_TIMEOUT_S)
    assert status == 'converged', reason
    metrics = trajectory_metrics(run.trajectory())
    assert metrics['final_feature_error_px'] < 2 * run.scenario.convergence.feature_px
    commands = np.array([values for _, values in recorder.joint_commands])
    _, _, speed = urdf_limits(run.scenario.robot.model_path, run.scenario.robot.model.joint_names)
    assert len(commands) > 100 and not recorder.twists and np.abs(commands / speed).max() <= 1.0
    summary = joint_summary(recorder, run.scenario.robot.model, recorder.enabled_at)
    assert summary['min_joint_margin'] > 0.05       # the file's joint_limit_margin


def test_executed_joints_reorders_by_name_and_differentiates_states_without_velocities():
    # a joint_state_broadcaster without velocity interfaces: empty velocity, names in its own order
    from types import SimpleNamespace

    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.tools.loop_recorder import executed_joints
    robot = load_scenario(CASES / 'a255_exp3_rot60.yaml').robot.model
    names = list(reversed(robot.joint_names))
    rate = np.array([0.1, -0.2, 0.3, -0.4, 0.5])            # rad/s, in the model's order
    times = np.array([0.0, 0.05, 0.08, 0.2])
    states = [(t, tuple(names), (0.01 + rate * t)[::-1], np.array([])) for t in times]
    q, qdot = executed_joints(SimpleNamespace(joint_states=states), robot, start=0.06)
    assert q.shape == (3, 5) and np.allclose(q[0], 0.01 + rate * 0.05)   # from the last state before 0.06
    assert np.allclose(qdot, rate)
    sampled, _ = executed_joints(SimpleNamespace(joint_states=states), robot, times=np.array([0.1, 0.3]))
    assert np.allclose(sampled, [0.01 + rate * 0.08, 0.01 + rate * 0.2])
