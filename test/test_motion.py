"""Acceleration limits and a lagging velocity loop (issue #15 part 4): the ros2_control joint_limits
reader, the drive's closed-form step against numerical integration, the joint box (J.1)-(J.2), and the
A255 cases in the simulator judged on the EXECUTED motion (lagged and saturated)."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from socovs_ros.core.drive import Drive, drive_step
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.joint_limits import (acceleration_box, acceleration_vector, joint_accelerations,
                                          joint_box, load_joint_accelerations, merge_change, scale_change)
from socovs_ros.core.metrics import acceleration_ratio
from socovs_ros.core.robot import Joint, RobotModel
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / 'config' / 'cases'
LIMITS_FILE = ROOT / 'config' / 'ros2_control' / 'crs_a255_joint_limits.yaml'
LIMITS = 'robot.joint_limits=../ros2_control/crs_a255_joint_limits.yaml'
#: the nominal drive of the A255 cases: a 50 ms velocity loop saturating at the file's accelerations
DRIVE = (LIMITS, 'robot.time_constant_s=0.05', 'robot.saturate_acceleration=true')
MARGIN = 0.02
ARM_JOINTS = ('waist', 'shoulder', 'elbow', 'wrist_pitch', 'tool_roll')


def ode_step(v, u, h, tau, a_max):
    """(v(h), ∫v) of dv/dt = clip((u - v)/τ, ±a_max) by scipy's RK45: the reference of drive_step."""
    def rate(t, y):
        return [float(np.clip((u - y[0]) / tau, -a_max, a_max)), y[0]]
    sol = solve_ivp(rate, (0.0, h), [v, 0.0], rtol=1e-10, atol=1e-12, max_step=h / 50)
    return sol.y[0, -1], sol.y[1, -1]


def test_the_drives_displacements_at_many_times_are_its_step():
    """Drive.displacements (the lagged visibility path's, vectorised) against drive_step one time at a time,
    saturating or not, with and without a velocity loop."""
    rng = np.random.default_rng(4)
    times = np.linspace(0.0, 0.3, 13)[1:]
    for k in range(300):
        drive = Drive((0.0, 0.05, 0.067)[k % 3], () if k % 3 and k % 4 == 0 else
                      tuple(rng.choice([2.0, 4.0, 8.0, math.inf], 5)))
        v, u = rng.normal(0.0, 0.5, 5), rng.normal(0.0, 0.5, 5)
        expected = [[drive_step(vi, ui, t, drive.time_constant_s, ai)[1]
                     for vi, ui, ai in zip(v, u, drive.acceleration or (math.inf,) * 5)] for t in times]
        assert np.allclose(drive.displacements(v, u, times), expected, rtol=0.0, atol=1e-12)


# ------------------------------------------------------------------------------------------ the file
def test_the_a255_file_gives_every_joint_a_nominal_acceleration_limit():
    limits = dict(load_joint_accelerations(LIMITS_FILE))
    assert set(limits) == set(ARM_JOINTS)
    assert all(0.0 < a < math.inf for a in limits.values())
    assert 'NOMINAL' in LIMITS_FILE.read_text()


def test_a_joint_without_acceleration_limits_has_none_and_a_node_parameters_file_is_read():
    data = {'arm_controller': {'ros__parameters': {'joint_limits': {
        'a': {'has_acceleration_limits': True, 'max_acceleration': 3},
        'b': {'has_acceleration_limits': False, 'max_acceleration': 1.0}, 'c': {}}}}}
    limits = joint_accelerations(data)
    assert limits == (('a', 3.0),)
    assert acceleration_vector(limits, ('c', 'a', 'b')) == [math.inf, 3.0, math.inf]


@pytest.mark.parametrize('text, message', [
    ('joint_limits: {a: {has_acceleration_limits: true}}', 'joint_limits.a.max_acceleration'),
    ('joint_limits: {a: {has_acceleration_limits: true, max_acceleration: -1}}', 'finite number > 0'),
    ('joint_limits: {a: {has_acceleration_limits: "yes", max_acceleration: 1}}', 'expected true or false'),
    ('joint_limits: {a: 3}', 'joint_limits.a: expected a mapping'),
    ('limits: {}', 'expected a mapping joint_limits'),
    ('joint_limits: [', 'not valid YAML'),
])
def test_a_malformed_limits_file_is_a_one_line_error_naming_the_key(tmp_path, text, message):
    path = tmp_path / 'limits.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_joint_accelerations(path)
    assert message in str(error.value) and '\n' not in str(error.value)


def test_a_scenario_with_a_bad_limits_file_names_the_scenario_key(tmp_path):
    bad = tmp_path / 'limits.yaml'
    bad.write_text('joint_limits: {waist: {has_acceleration_limits: true, max_acceleration: 0}}')
    with pytest.raises(ConfigError, match=r'^robot\.joint_limits: .*max_acceleration'):
        load_scenario(CASES / 'a255_exp3_rot60.yaml', [f'robot.joint_limits={bad}'])
    with pytest.raises(ConfigError, match='robot.saturate_acceleration: needs robot.joint_limits'):
        load_scenario(CASES / 'a255_exp3_rot60.yaml', ['robot.saturate_acceleration=true'])


# ---------------------------------------------------------------------------------------- the drive
@pytest.mark.parametrize('seed', range(12))
def test_the_closed_form_drive_step_matches_numerical_integration(seed):
    rng = np.random.default_rng(seed)
    v, u = rng.uniform(-1.0, 1.0, 2)
    h, tau, a_max = rng.uniform(0.005, 0.3), rng.uniform(0.01, 0.2), rng.choice([rng.uniform(0.5, 20.0), 1e9])
    expected = ode_step(v, u, h, tau, a_max)
    assert drive_step(v, u, h, tau, a_max) == pytest.approx(expected, abs=1e-7)


def test_the_ideal_drive_and_the_pure_ramp():
    assert drive_step(0.3, -0.2, 0.1, 0.0, math.inf) == (-0.2, pytest.approx(-0.02))
    # τ = 0, a = 2: from 0 to 0.5 in 0.25 s at 2 rad/s², then held: 0.0625 + 0.5 · 0.05
    assert drive_step(0.0, 0.5, 0.3, 0.0, 2.0) == pytest.approx((0.5, 0.0625 + 0.025))
    assert Drive().ideal and not Drive(0.05).ideal and not Drive(0.0, (math.inf, 2.0)).ideal


# -------------------------------------------------------------------------------------- the box
ARM = RobotModel([Joint('j', 'revolute', -1.0, 1.0, 2.0)], [np.eye(4), np.eye(4)])


@pytest.mark.parametrize('q, previous', [(0.9, 0.5), (0.0, 1.5), (0.95, 0.0), (-0.9, -0.8)])
def test_the_box_keeps_the_acceleration_and_leaves_room_to_brake_at_a_max(q, previous):
    """Every q̇ of the box changes by ≤ a_max Δt, and braking from it by a_max Δt per tick stops
    inside the range less the margin (the discrete sum of (J.1))."""
    dt, a_max = 0.1, 2.0
    change = acceleration_box([previous], [a_max], dt)
    lower, upper = joint_box(ARM, [q], dt, MARGIN, None, [a_max], change)
    for qdot in np.linspace(lower[0], upper[0], 7):
        assert abs(qdot - previous) <= a_max * dt + 1e-12 or lower[0] == upper[0]
        position, speed = q + qdot * dt, qdot
        while abs(speed) > 0.0:
            speed = math.copysign(max(abs(speed) - a_max * dt, 0.0), speed)
            position += speed * dt
        assert -1.0 + MARGIN - 1e-12 <= position <= 1.0 - MARGIN + 1e-12


def test_without_acceleration_limits_the_box_is_the_position_box():
    assert joint_box(ARM, [0.9], 0.1, MARGIN) == ([-2.0], [pytest.approx(0.8)])
    assert joint_box(ARM, [0.9], 0.1, MARGIN, None, [math.inf]) == joint_box(ARM, [0.9], 0.1, MARGIN)


def test_a_disjoint_acceleration_box_keeps_the_position_safe_bound():
    """Moving at 1.5 rad/s 0.05 rad before the limit less the margin: a_max Δt = 0.2 cannot brake in
    time; the joint gets the position box's bound (the drive then brakes at a_max)."""
    lower, upper = joint_box(ARM, [0.93], 0.1, MARGIN, None, [2.0])
    assert upper[0] < 1.3
    assert merge_change(lower, upper, [1.3], [1.7]) == (upper, upper)
    assert merge_change([0.0], [1.0], [-0.5], [-0.2]) == ([0.0], [0.0])


def test_a_driver_changes_ibvs_along_a_straight_line_as_far_as_the_box_allows():
    qdot = scale_change([0.1, 0.0], [1.1, -0.5], [-0.1, -0.2], [0.3, 0.2])
    assert qdot == pytest.approx([0.3, -0.1])        # s = 0.2: both joints' change scaled alike


# ------------------------------------------------------------------------- the executed A255 runs
@pytest.fixture(scope='module')
def executed():
    """SOCO with the nominal drive and the acceleration limits on the two A255 cases of the brief."""
    return {case: simulate(load_scenario(CASES / f'{case}.yaml', DRIVE), None)
            for case in ('a255_exp3_rot60', 'a255_border_rot90')}


@pytest.mark.parametrize('case', ('a255_exp3_rot60', 'a255_border_rot90'))
def test_with_lag_and_limits_the_a255_cases_converge_on_the_executed_motion(executed, case):
    m = executed[case].metrics
    assert m['status'] == 'converged'
    assert m['min_joint_margin'] >= MARGIN - 1e-5 and not m['joint_limits_violated']
    assert m['max_joint_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['max_executed_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['min_bounds_margin_px'] >= -0.01
    assert m['max_joint_speed_ratio'] <= 1.0


@pytest.mark.parametrize('lam', (0.95, 0.9))
def test_faster_the_border_case_still_keeps_its_bounds_on_the_executed_motion(lam):
    """At λ 0.95 and 0.9 the arm cannot brake in one tick: the exact-motion check of (3.22) looks as far
    ahead as the arm coasts (the lag, and half the braking time at a_max; SocoController._coasting).
    Checked one tick ahead only, the true points went 1.4 and 5.5 px past the bounds."""
    m = simulate(load_scenario(CASES / 'a255_border_rot90.yaml', DRIVE + (f'controller.lambda={lam}',)),
                 None).metrics
    assert m['status'] == 'converged' and m['min_bounds_margin_px'] >= -0.01
    assert m['min_joint_margin'] >= MARGIN - 1e-5
    assert m['max_joint_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['max_executed_acceleration_ratio'] <= 1.0 + 1e-9


TAU = 'controller.convergence_time_constant'
SHIPPED_RATES = ((f'{TAU}=0.1',), (f'{TAU}=1.0',)) + \
    tuple((f'{TAU}=0', f'controller.lambda={lam}') for lam in (0.95, 0.9, 0.8, 0.6))


@pytest.mark.parametrize('rate', SHIPPED_RATES, ids=lambda rate: rate[-1].split('.')[-1])
def test_as_shipped_the_border_case_brakes_inside_the_acceleration_box(rate):
    """config/crs_a255.yaml's settings and the nominal drives (tools.time_to_goal), faster and slower:
    where the visibility step must slow a command it blends it towards a braking command of the box, and
    it checks the motion through the lagging drive too (core.visibility). Before both, 25-32 ticks of
    each run left the box (up to 3.1x a_max dt) and the closest run kept the bounds by 0.006 px; now at
    most 3 (the last resort, no braking command's motion inside) and 1.1 px at least."""
    from socovs_ros.tools.time_to_goal import CONFIG, SHIPPED, drive_settings, file_settings
    scenario = load_scenario(CASES / 'a255_border_rot90.yaml',
                             file_settings(CONFIG / SHIPPED[0]) + drive_settings() + list(rate))
    result = simulate(scenario)
    a_max = acceleration_vector(scenario.controller.joint_accelerations, ARM_JOINTS)
    steps = np.abs(np.diff(result.joint_commands, axis=0, prepend=np.zeros((1, len(ARM_JOINTS)))))
    beyond = int(np.sum((steps / (scenario.dt * np.array(a_max))).max(axis=1) > 1.0 + 1e-9))
    m = result.metrics
    assert m['status'] == 'converged' and m['min_bounds_margin_px'] >= 0.5, m['min_bounds_margin_px']
    assert beyond <= 3 and m['max_joint_acceleration_ratio'] <= 2.0, \
        (beyond, m['max_joint_acceleration_ratio'])
    assert m['min_joint_margin'] >= 0.05 - 1e-3 and m['max_executed_acceleration_ratio'] <= 1.0 + 1e-9


@pytest.mark.parametrize('tau', (0.1, 0.2, 0.25))
def test_with_the_demos_settings_and_bounds_the_lagging_drive_keeps_them(tau):
    """config/mock_demo.yaml's controller (robust, 20 ms latency bound, drive_lag_s) and drives on the demo
    case with 20 px bounds, faster than it ships: the drive trails its commands by up to 0.3 rad/s after a
    stop. With the lagged path checked without saturation, with τ = drive_lag_s, or from 2 coarse samples,
    the true points went 6.9, 0.06 and 0.6 px past the bounds (τ 0.25, 0.25, 0.2 s)."""
    from socovs_ros.tools.time_to_goal import CONFIG, drive_settings, file_settings, scenario_law
    path = CASES / 'a255_exp3_rot60.yaml'
    scenario = load_scenario(path, file_settings(CONFIG / 'mock_demo.yaml') + drive_settings() +
                             scenario_law(path) + ['controller.method=soco',
                                                   f'controller.convergence_time_constant={tau}',
                                                   'controller.image_bounds=[20, 20, 620, 460]'])
    m = simulate(scenario).metrics
    assert m['status'] == 'converged' and m['min_bounds_margin_px'] >= 0.1, m['min_bounds_margin_px']


def test_the_simulator_executes_the_commands_through_the_drive_as_integrated_numerically(executed):
    """The executed joints at every tick of the border case equal the commands run through
    dv/dt = clip((u - v)/τ, ±a_max) by scipy (the first 40 ticks: the start and the shoulder's stop)."""
    result = executed['a255_border_rot90']
    scenario = load_scenario(CASES / 'a255_border_rot90.yaml', DRIVE)
    a_max = np.array(scenario.robot.drive.acceleration)
    q, v = scenario.robot.initial_joints.copy(), np.zeros(len(a_max))
    for k, u in enumerate(result.joint_commands[:40]):
        for j in range(len(q)):
            v[j], moved = ode_step(v[j], u[j], scenario.dt, 0.05, a_max[j])
            q[j] += moved
        assert q == pytest.approx(result.joint_positions[k + 1], abs=1e-7)


def test_without_the_limits_the_commands_exceed_them_and_the_metric_sees_it():
    """The border case's shoulder, rushed to its limit and stopped, asks ~2.4x the nominal a_max when
    the controller is not told the limits: the ratio the test above bounds can fail."""
    scenario = load_scenario(CASES / 'a255_border_rot90.yaml')
    result = simulate(scenario, None)
    a_max = acceleration_vector(load_joint_accelerations(LIMITS_FILE), scenario.robot.model.joint_names)
    assert result.metrics['max_joint_acceleration_ratio'] is None
    assert acceleration_ratio(result.joint_commands, scenario.dt, a_max) > 1.5


@pytest.mark.parametrize('method', ('ibvs', 'pbvs'))
def test_ibvs_and_pbvs_are_limited_the_same_way(method, tmp_path):
    """With 1 rad/s² on every joint their first command alone (from rest: the tool roll) asks more when
    unlimited; limited, every command and the executed motion keep it, and they still converge."""
    limits = tmp_path / 'limits.yaml'
    limits.write_text(yaml.safe_dump({'joint_limits': {name: {'has_acceleration_limits': True,
                                                              'max_acceleration': 1.0}
                                                       for name in ARM_JOINTS}}))
    drive = (f'robot.joint_limits={limits}',) + DRIVE[1:]
    scenario = load_scenario(CASES / 'a255_exp3_rot60.yaml', drive)
    m = simulate(scenario, method).metrics
    assert m['status'] == 'converged' and m['min_joint_margin'] > MARGIN
    assert m['max_joint_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['max_executed_acceleration_ratio'] <= 1.0 + 1e-9
    assert m['min_bounds_margin_px'] > 0.0
    unlimited = simulate(load_scenario(CASES / 'a255_exp3_rot60.yaml'), method)
    assert acceleration_ratio(unlimited.joint_commands, scenario.dt, [1.0] * len(ARM_JOINTS)) > 1.0


def test_the_a255_file_parses_as_plain_yaml_too():
    assert yaml.safe_load(LIMITS_FILE.read_text())['joint_limits']['waist']['max_acceleration'] == 2.0


# ------------------------------------------------------------------------------------ camera space
def camera_run(case, method, lin=0.02, ang=0.2):
    """A camera-space case with a twist-acceleration box; (result, per-tick |Δv|/(a Δt) per axis)."""
    scenario = load_scenario(CASES / f'{case}.yaml')
    config = scenario.controller.replace(linear_acceleration_limit=lin, angular_acceleration_limit=ang)
    result = simulate(dataclasses.replace(scenario, controller=config), method)
    twists = result.trajectory.twists
    steps = np.abs(np.diff(twists, axis=0, prepend=np.zeros((1, 6)))) / scenario.dt
    return result, steps / np.array([lin or math.inf] * 3 + [ang or math.inf] * 3)


@pytest.mark.parametrize('method', ('soco', 'ibvs'))
def test_camera_space_twists_change_by_at_most_the_acceleration_box(method):
    result, ratios = camera_run('exp3_rot60', method)
    assert result.status == 'converged' and result.metrics['min_bounds_margin_px'] >= -0.01
    assert ratios.max() <= 1.0 + 1e-9
    twists = simulate(load_scenario(CASES / 'exp3_rot60.yaml'), method).trajectory.twists
    assert np.abs(np.diff(twists[:, 3:], axis=0, prepend=np.zeros((1, 3)))).max() / 0.2 > 0.2


def test_camera_space_soco_keeps_the_bounds_and_only_a_stop_changes_faster():
    """Case 2 at the border: SOCO plans inside the acceleration box and keeps the bounds of (3.22); the
    one tick it finds no motion inside both (infeasible) it stops, the position-safe side (the drive
    brakes)."""
    result, ratios = camera_run('case2_rot90_border', 'soco')
    assert result.status == 'converged' and result.metrics['min_bounds_margin_px'] >= -0.01
    faster = np.flatnonzero(ratios.max(axis=1) > 1.0 + 1e-9)
    assert all(result.control_statuses[k] != 'ok' and not np.any(result.trajectory.twists[k]) for k in faster)
