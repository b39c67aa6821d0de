"""core.session.ServoSession without rclpy: the state machine, goals, gates, clock jumps, the joint-state
gates, the robot model fixed while enabled, the latency policy, levels, joint and camera space."""
import math
import re

import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, points_in_frame, transform_from_xyz_rpy_deg
from socovs_ros.core.robot import RobotModel
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.schema import ARRAY, CONTROLLER
from socovs_ros.core.session import ERROR, OK, WARN, ServoSession
from socovs_ros.core.settings import build_settings, live_change_problem
from socovs_ros.core.supervisor import ServoState
from socovs_ros.nodes.runtime import config_dir, resolve_case

CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
POINTS = np.array([[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]])
GOAL = transform_from_xyz_rpy_deg([0.0, 0.0, -1.5], [0.0, 0.0, 0.0])
START = transform_from_xyz_rpy_deg([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])
DT = 0.02


def settings(space='camera', **overrides):
    values = {s.name: (None if s.default is ARRAY else s.default) for s in CONTROLLER if not s.read_only}
    values.update({'rate_hz': 1 / DT, 'linear_velocity_limit': 2.0, 'angular_velocity_limit': 3.0,
                   **overrides})
    return build_settings(values, len(POINTS), space)


def camera_session(enabled=True, **overrides):
    session = ServoSession(settings(**overrides), POINTS, scenario_goal_pose=GOAL, enabled=enabled)
    session.set_camera(CAMERA)
    return session


def measure(session, T_target_camera, stamp, now=None):
    T_camera_target = invert_transform(T_target_camera)
    uv = CAMERA.project(points_in_frame(T_target_camera, POINTS))
    return session.measure(stamp, uv, T_camera_target, stamp if now is None else now)


def test_the_state_machine_from_disabled_to_converged():
    session = ServoSession(settings(), POINTS, scenario_goal_pose=GOAL, enabled=False)
    first = session.tick(1.0)
    assert first.state == ServoState.DISABLED and first.command.publish is False   # nothing to stop yet
    session.set_enabled(True)
    d = session.tick(1.01)
    assert (d.state, d.reason) == (ServoState.WAITING, 'no camera_info yet') and not np.any(d.command.values)
    assert session.level(d) == WARN                  # waiting while enabled is not OK
    session.set_camera(CAMERA)
    assert session.tick(1.02).reason == 'no features yet'
    measure(session, START, 1.03)
    d = session.tick(1.03)
    assert d.state == ServoState.SERVOING and np.any(d.command.values) and session.level(d) == OK
    assert 'feature order changed' in measure(session, GOAL, 1.04)     # no such leap between two images
    assert session.tick(1.04).state == ServoState.LOST
    assert 'feature order changed' in session.tick(1.34).reason     # until a plausible measurement
    measure(session, GOAL, 1.35)
    d = session.tick(1.35)
    assert d.state == ServoState.CONVERGED and not np.any(d.command.values)
    session.set_enabled(False)
    d = session.tick(1.36)
    assert d.state == ServoState.DISABLED and not np.any(d.command.values)   # one zero at the transition
    assert session.tick(1.37).command.publish is False


def test_the_command_stays_inside_the_velocity_box_in_the_tool_frame():
    hand_eye = transform_from_xyz_rpy_deg([0.0, 0.1, 0.3], [0.0, 0.0, 90.0])
    session = ServoSession(settings(linear_velocity_limit=0.05, angular_velocity_limit=0.2), POINTS,
                           scenario_goal_pose=GOAL, hand_eye=hand_eye, enabled=True)
    session.set_camera(CAMERA)
    measure(session, START, 1.0)
    d = session.tick(1.0)
    assert d.state == ServoState.SERVOING
    assert np.all(np.abs(d.command.values[:3]) <= 0.05 + 1e-12)
    assert np.all(np.abs(d.command.values[3:]) <= 0.2 + 1e-12)
    assert not np.allclose(d.command.values, session.last.camera_twist)     # re-expressed in the tool


@pytest.mark.parametrize('jump', [-5.0, 3.0])
def test_a_clock_jump_stops_and_resumes_only_on_data_stamped_after_it(jump):
    session = camera_session()
    for k in range(5):
        measure(session, START, 10.0 + k * DT)
        assert session.tick(10.0 + k * DT).state == ServoState.SERVOING
    after = 10.0 + 4 * DT + jump
    d = session.tick(after)
    assert d.state == ServoState.LOST and 'clock jumped ' + ('back' if jump < 0 else 'forward') in d.reason
    assert not np.any(d.command.values)
    assert 'not after the clock jump' in measure(session, START, after - 0.001, after + DT)
    assert session.tick(after + DT).state == ServoState.LOST
    assert measure(session, START, after + 1.5 * DT, after + 2 * DT) == ''
    assert session.tick(after + 2 * DT).state == ServoState.SERVOING


def test_features_stamped_in_the_future_are_stale():
    session = camera_session()
    measure(session, START, 10.0)
    assert session.tick(10.0).state == ServoState.SERVOING
    d = session.tick(10.0 - 0.04)        # inside the skew of two clocks: still fresh (no jump: 40 ms)
    assert d.state == ServoState.LOST and 'clock jumped back' in d.reason
    session = camera_session()
    measure(session, START, 10.2, now=10.0)
    d = session.tick(10.0)
    assert d.state == ServoState.LOST and 'in the future' in d.reason


def test_a_goal_from_parameters_replaces_a_captured_one_and_an_implausible_one_is_refused():
    session = camera_session()
    measure(session, START, 1.0)
    assert session.capture_goal(1.0)[0]
    np.testing.assert_allclose(session.goal.camera_pose, START)
    with pytest.raises(ConfigError, match='behind the camera'):
        session.check(settings(desired_pose=[0.0, 0.0, 1.5, 0.0, 0.0, 0.0]))
    session.apply(settings(desired_pose=[0.0, 0.0, -1.2, 0.0, 0.0, 0.0]))
    assert session.goals.captured is None and session.goal.camera_pose[2, 3] == pytest.approx(-1.2)


def test_the_image_bounds_must_lie_inside_the_camera_image():
    session = ServoSession(settings(image_bounds=[10.0, 10.0, 630.0, 470.0]), POINTS, scenario_goal_pose=GOAL,
                           enabled=True)
    assert '512x512 image of camera_info' in session.set_camera(CAMERA)   # 630 > 512: refused
    d = session.tick(1.0)
    assert d.state == ServoState.WAITING and d.reason.startswith('camera_info refused: image_bounds')
    session = camera_session(image_bounds=[10.0, 10.0, 500.0, 500.0])
    with pytest.raises(ConfigError, match='do not lie inside the 512x512 image'):
        session.check(settings(image_bounds=[10.0, 10.0, 600.0, 500.0]))       # a live set: refused


def test_the_latency_policy_is_the_feature_age_plus_the_command_latency_capped():
    session = camera_session(uncertainty_latency_s=0.01, max_latency_s=0.05)
    measure(session, START, 1.0)
    session.tick(1.02)
    assert session.last.latency_s == pytest.approx(0.03)
    measure(session, START, 1.04)
    session.tick(1.2)                      # 0.16 s old: capped (and still inside feature_timeout 0.3)
    assert session.last.latency_s == pytest.approx(0.05)


# ---------------------------------------------------------------------------------------- joint space
@pytest.fixture(scope='module')
def arm():
    scenario = load_scenario(resolve_case('a255_exp3_rot60'))
    return scenario


def joint_session(arm, **overrides):
    s = arm
    values = {'image_bounds': None, **overrides}
    session = ServoSession(_arm_settings(s, **values), s.target_points, space='joint',
                           scenario_goal_pose=s.desired_pose, hand_eye=s.robot.hand_eye, enabled=True)
    session.set_camera(s.controller_camera)
    assert session.set_robot(_urdf_model(s)) == ''
    return session


def _arm_settings(s, **overrides):
    values = {sp.name: (None if sp.default is ARRAY else sp.default) for sp in CONTROLLER if not sp.read_only}
    values.update(rate_hz=1 / s.dt, linear_velocity_limit=0.5, angular_velocity_limit=1.0,
                  joint_state_timeout=0.5, feature_timeout=0.5, **overrides)
    return build_settings(values, len(s.target_points), 'joint')


def _urdf_model(s, path=None):
    return RobotModel.from_urdf(path or s.robot.model_path, s.robot.base_link, s.robot.tip_link)


def arm_measure(session, s, q, t):
    T = s.robot.camera_pose(q)
    uv = s.controller_camera.project(points_in_frame(T, s.target_points))
    assert session.measure(t, uv, invert_transform(T), t) == ''


def servo_arm(session, s, ticks=3, t0=1.0):
    q, t = s.robot.initial_joints.copy(), t0
    for _ in range(ticks):
        arm_measure(session, s, q, t)
        assert session.joint_positions(t, q, t) == ''
        d = session.tick(t)
        assert d.state == ServoState.SERVOING, d.reason
        q, t = q + d.command.values * s.dt, t + s.dt
    return q, t, d


def test_joint_space_commands_the_model_joints_inside_their_speed_limits(arm):
    session = joint_session(arm)
    q, t, d = servo_arm(session, arm)
    assert d.command.values.shape == (5,)
    assert np.all(np.abs(d.command.values) <= session.robot.velocity + 1e-12)


def test_the_joint_limits_count_the_motion_committed_since_the_joint_state_was_measured(arm):
    # a joint state 50 ms old when the tick runs: the last command has moved the arm since, for 50 ms
    session = joint_session(arm)
    q, t, d = servo_arm(session, arm)
    arm_measure(session, arm, q, t)
    assert session.joint_positions(t - 0.05, q - d.command.values * 0.05, t) == ''
    assert session.tick(t).state == ServoState.SERVOING
    low, high = session.controller.joint_drift
    step = d.command.values * 0.05
    assert np.any(step != 0.0)
    assert low == pytest.approx(np.minimum(step, 0.0), abs=1e-12)
    assert high == pytest.approx(np.maximum(step, 0.0), abs=1e-12)


@pytest.mark.parametrize('bad, words', [
    ('outside', 'outside its range'), ('jump', 'moved'), ('zeros', 'moved')])
def test_implausible_joint_states_are_refused_and_stop_the_arm(arm, bad, words):
    session = joint_session(arm)
    q, t, _ = servo_arm(session, arm)
    arm_measure(session, arm, q, t)
    wrong = {'outside': np.where(np.arange(5) == 1, session.robot.upper[1] + 0.05, q),
             'jump': q + np.array([1.0, 0, 0, 0, 0]), 'zeros': np.zeros(5)}[bad]
    problem = session.joint_positions(t, wrong, t)
    assert words in problem, problem
    d = session.tick(t)
    assert d.state == ServoState.LOST and words in d.reason and not np.any(d.command.values)
    assert session.joint_positions(t + 0.01, q, t + 0.01) == ''     # the true positions again: servoing
    assert session.tick(t + 0.01).state == ServoState.SERVOING


def test_a_second_joint_states_source_is_refused(arm):
    session = joint_session(arm)
    q, t, _ = servo_arm(session, arm)
    assert 'publishers on joint_states' in session.joint_positions(t, q, t, publishers=2)
    session = joint_session(arm)
    _, t, _ = servo_arm(session, arm)
    q0 = arm.robot.initial_joints
    session.set_enabled(False)               # another source may move the arm: no rate rule
    assert session.joint_positions(t, q0, t, sequence=100) == ''
    assert 'sequence 3 after 100' in session.joint_positions(t + 0.01, q0, t + 0.01, sequence=3)
    answers = [session.joint_positions(t + 0.02 * k, q0, t + 0.02 * k, sequence=100 + k) for k in range(2, 8)]
    assert all(answers[:5]) and answers[5] == ''       # SEQUENCE_SETTLE increasing ones, then used again


def test_a_new_robot_model_while_enabled_faults_and_is_adopted_only_when_disabled(arm, tmp_path):
    session = joint_session(arm)
    servo_arm(session, arm)
    longer = (config_dir() / 'robots' / 'crs_a255.urdf').read_text().replace(
        'xyz="0 0 0.254"', 'xyz="0 0 0.354"', 1)
    assert longer != (config_dir() / 'robots' / 'crs_a255.urdf').read_text()
    path = tmp_path / 'longer.urdf'
    path.write_text(longer)
    old = session.robot
    assert 'changed while enabled' in session.set_robot(_urdf_model(arm, path))
    d = session.tick(10.0)
    assert d.state == ServoState.FAULT and session.level(d) == ERROR
    assert d.command.values.shape == (5,) and not np.any(d.command.values)
    assert session.robot is old                             # the model the arm was enabled with
    session.set_enabled(False)
    assert session.robot is not old and session.model_fault == ''
    d = session.tick(10.1)
    assert session.level(d) == WARN and 'robot model changed' in session.status_values(d)['robot_model']


def test_a_model_faster_than_max_joint_speed_or_with_other_joints_is_refused(arm, tmp_path):
    text = (config_dir() / 'robots' / 'crs_a255.urdf').read_text()
    fast = tmp_path / 'fast.urdf'
    fast.write_text(text.replace('velocity="3.67"', 'velocity="36.7"'))
    session = joint_session(arm)
    session.set_enabled(False)
    assert 'more than max_joint_speed' in session.set_robot(_urdf_model(arm, fast))   # wider than the first
    session = joint_session(arm, max_joint_speed=[3.67, 3.67, 3.67, 11.8, 23.6])
    session.set_enabled(False)
    assert 'more than max_joint_speed 3.67' in session.set_robot(_urdf_model(arm, fast))
    names = ('joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5', 'joint_6')
    assert 'are not those of joint_states' in session.set_robot(_urdf_model(arm, fast), names)
    assert math.isfinite(session.robot.velocity[0]) and session.robot.velocity[0] == pytest.approx(3.67)


# ---------------------------------------------------------- the loop's rules (the node only wires them)
def servo_camera(session, T_target_camera, ticks=5, t0=1.0, **kwargs):
    """Measure and tick `ticks` times every DT at a fixed camera pose; the decisions."""
    decisions = []
    for k in range(ticks):
        t = t0 + k * DT
        measure_view(session, T_target_camera, t, **kwargs)
        decisions.append(session.tick(t))
    return decisions


def measure_view(session, T_target_camera, stamp, features=None, T_camera_target=None):
    """session.measure of the view at T_target_camera, its features or pose replaced when given."""
    uv = CAMERA.project(points_in_frame(T_target_camera, POINTS)) if features is None else features
    pose = invert_transform(T_target_camera) if T_camera_target is None else T_camera_target
    return session.measure(stamp, uv, pose, stamp)


def test_a_singular_law_faults_with_zero_or_falls_back_to_ibvs():
    # looking at the target from the side: pitch 90 deg makes T (eq. 2.7) singular for SOCO
    side = transform_from_xyz_rpy_deg([-1.5, 0.0, 0.0], [0.0, 90.0, 0.0])
    d = servo_camera(camera_session(), side)[-1]
    assert d.state == ServoState.FAULT and 'singular' in d.reason and not np.any(d.command.values)
    d = servo_camera(camera_session(fallback_to_ibvs=True), side)[-1]
    assert d.state == ServoState.SERVOING and 'fallback to ibvs' in d.reason
    assert np.abs(d.command.values).max() > 0


@pytest.mark.parametrize('method, limits', [('ibvs', (0.02, 0.05)), ('pbvs', (0.02, 0.05)),
                                            ('soco', (0.1, 0.3))])
def test_the_velocity_limits_and_the_axis_mask_hold_for_every_method(method, limits):
    # SOCO must reduce the error by 1 - λ per tick: λ close to 1 keeps it feasible under tight limits
    mask = [True, True, True, True, False, True]
    session = camera_session(method=method, linear_velocity_limit=limits[0],
                             angular_velocity_limit=limits[1], axis_mask=mask, **{'lambda': 0.999})
    decisions = servo_camera(session, START, ticks=10)
    assert all(d.state == ServoState.SERVOING for d in decisions), decisions[-1].reason
    twists = np.array([d.command.values for d in decisions])
    assert np.abs(twists[:, :3]).max() <= limits[0] + 1e-12
    assert np.abs(twists[:, 3:]).max() <= limits[1] + 1e-12
    assert np.all(twists[:, 4] == 0.0)
    assert np.abs(twists).max() > (0.5 * limits[0] if method != 'soco' else 1e-3)   # SOCO moves at rate λ


def _implausible_views():
    uv = CAMERA.project(points_in_frame(START, POINTS))
    far, thousand = invert_transform(START), invert_transform(START)
    far[2, 3], thousand[2, 3] = 1e30, 1000.0
    outside = uv.copy()
    outside[0] = (1e4, -1e4)
    aside = invert_transform(transform_from_xyz_rpy_deg([-0.35, 0.0, -2.1], [8.0, 6.0, 70.0]))
    return {'pose_z_1e30': ({'T_camera_target': far}, 'working_range_m'),
            'pose_z_1000': ({'T_camera_target': thousand}, 'working_range_m'),
            'features_outside': ({'features': outside}, 'outside the 512x512 image'),
            'identical_points': ({'features': np.full((4, 2), 200.0)}, 'not distinct'),
            'permuted_points': ({'features': uv[[1, 2, 3, 0]]}, 'disagrees with the features'),
            'pose_contradicts_features': ({'T_camera_target': aside}, 'disagrees with the features')}


@pytest.mark.parametrize('bad', sorted(_implausible_views()))
def test_an_implausible_measurement_stops_the_arm_until_a_plausible_one(bad):
    kwargs, words = _implausible_views()[bad]
    session = camera_session()
    assert servo_camera(session, START)[-1].state == ServoState.SERVOING
    assert words in measure_view(session, START, 1.2, **kwargs)
    d = session.tick(1.2)
    assert d.state == ServoState.LOST and words in d.reason and not np.any(d.command.values)
    assert servo_camera(session, START, t0=1.22)[-1].state == ServoState.SERVOING


def test_an_older_pair_never_replaces_the_newest():
    session = camera_session()
    servo_camera(session, START)
    newest = session.measurement.stamp
    uv, pose = CAMERA.project(points_in_frame(START, POINTS)), invert_transform(START)
    assert session.features(newest - 0.15, uv, newest + 0.01) == (False, '')    # half a pair: waits
    used, problem = session.pose(newest - 0.15, pose, newest + 0.01)
    assert used and 'not newer than the last used pair' in problem
    assert session.measurement.stamp == newest and session.tick(newest + 0.01).state == ServoState.LOST


def test_a_goal_set_before_the_camera_is_checked_when_it_arrives():
    session = ServoSession(settings(desired_features=[1e9] * 8), POINTS, scenario_goal_pose=GOAL,
                           enabled=True)
    session.set_camera(CAMERA)
    d = servo_camera(session, START)[-1]
    assert d.state == ServoState.FAULT and 'desired_features: goal feature 1' in d.reason
    assert not np.any(d.command.values)
    for name, value, words in [
            ('desired_features', [1e9] * 8, 'goal feature 1 at (1e+09, 1e+09) px is outside'),
            ('desired_pose', [0.0, 1.2, -1.5, 0.0, 0.0, 0.0], 'desired_pose: goal feature')]:
        with pytest.raises(ConfigError, match=re.escape(words)):
            camera_session().check(settings(**{name: value}))


@pytest.mark.parametrize('name, value, words', [
    ('lambda', 1.0, 'lambda: must lie in (0, 1)'), ('lambda', 0.0, 'lambda: must lie in (0, 1)'),
    ('gain', 0.0, 'gain: must lie in (0, 1]')])
def test_lambda_and_gain_are_checked_while_the_time_constant_replaces_them(name, value, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        settings(convergence_time_constant=2.0, **{name: value})
    values = {'convergence_time_constant': 2.0, 'lambda': 0.99, 'gain': 0.125}
    assert 'has no effect while convergence_time_constant is 2 s' in live_change_problem(values, {name: 0.5})
    assert live_change_problem(values, {name: 0.5, 'convergence_time_constant': 0.0}) == ''


def test_features_are_fresh_within_the_timeout_and_the_clock_skew_only():
    # the node's timer in tick_on_features mode stays silent exactly while this holds
    session = camera_session(feature_timeout=0.3)
    assert not session.features_fresh(1.0)                   # none yet
    measure(session, START, 1.0)
    assert session.features_fresh(1.0) and session.features_fresh(1.29) and not session.features_fresh(1.31)
    assert session.features_fresh(1.0 - 0.04)                # inside the 50 ms skew of two clocks
    assert not session.features_fresh(1.0 - 0.06)            # stamped in the future: stale


def test_with_acceleration_limits_each_command_changes_by_at_most_a_max_dt_from_the_one_sent(arm, tmp_path):
    """The controller's q̇ₖ₋₁ is the command the session sent last tick (zero before the first and
    after a gap of more than two ticks): at 0.05 rad/s² the tool roll ramps up by a_max Δt per tick,
    beyond a_max Δt from zero (so a zero q̇ₖ₋₁ would fail)."""
    limits = tmp_path / 'limits.yaml'
    limits.write_text('joint_limits:\n' + ''.join(
        f'  {name}: {{has_acceleration_limits: true, max_acceleration: 0.05}}\n'
        for name in arm.robot.model.joint_names))
    session = joint_session(arm, joint_limits_file=str(limits))
    q, t, previous = arm.robot.initial_joints.copy(), 1.0, np.zeros(5)
    for _ in range(4):
        arm_measure(session, arm, q, t)
        assert session.joint_positions(t, q, t) == ''
        d = session.tick(t)
        assert d.state == ServoState.SERVOING, d.reason
        sent = session.commands[-1][1]
        assert np.array_equal(sent, d.command.values)
        assert np.all(np.abs(sent - previous) <= 0.05 * arm.dt + 1e-12)
        q, t, previous = q + sent * arm.dt, t + arm.dt, sent
    assert np.abs(previous).max() > 2.5 * 0.05 * arm.dt
    assert np.array_equal(session.controller.previous_command, session.commands[-2][1])
    assert session._previous_command(t + 3 * arm.dt) is None


def test_a_bad_joint_limits_file_is_a_one_line_error_naming_the_parameter(arm, tmp_path):
    with pytest.raises(ConfigError, match=r'^joint_limits_file: .*cannot read'):
        _arm_settings(arm, joint_limits_file=str(tmp_path / 'missing.yaml'))
