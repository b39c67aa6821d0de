"""Visibility along the whole motion (issue #15 part 1, docs/visibility.md).

Against an independent reference: SOCO's commands on random tasks are executed exactly (core.pose's
se3 exponential in camera space, the arm's forward kinematics of q + q̇ t in joint space) at 60 samples
over the time each acts, and the true image points must stay inside the bounds (3.22) within 0.01 px.
Then the cases of issue #15 in the simulator: its min_bounds_margin_px ≥ -0.01 px. Without the exact check
of core.visibility these fail (measured on main: 1.2 to 160 px past the bounds).
"""

import numpy as np
import pytest

from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import integrate_twist, points_in_frame, se3_exp
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ServoGoal, ServoMeasurement
from socovs_ros.tools.sim_cli import simulate

CASES = 'config/cases'
#: how far past a bound a true point may be (issue #15: -0.01 px)
TOLERANCE_PX = 0.01
SAMPLES = 60


def _past_bounds(uv: np.ndarray, bounds) -> float:
    """How far the farthest point is past the bounds (px, ≤ 0 inside)."""
    u_min, v_min, u_max, v_max = bounds
    u, v = uv[:, 0], uv[:, 1]
    return float(np.max(np.concatenate((u - u_max, u_min - u, v - v_max, v_min - v))))


def _view(scenario, T_target_camera):
    """(pixels, depths) of the target seen from a pose (the believed camera is the true one here)."""
    local = points_in_frame(T_target_camera, scenario.target_points)
    return scenario.camera.project(local), local[:, 2]


def _controller(scenario, lam: float, limits, space: str = 'camera'):
    from dataclasses import replace
    config = replace(scenario.controller, error_reduction_rate=lam, linear_velocity_limit=limits[0],
                     angular_velocity_limit=limits[1], space=space)
    robot = scenario.robot.model if space == 'joint' else None
    controller = make_controller(config, scenario.camera, robot)
    uv, depths = _view(scenario, scenario.desired_pose)
    controller.set_goal(ServoGoal(uv, depths, scenario.desired_pose))
    return controller


def _random_start(scenario, rng, bounds):
    """A camera pose near the scenario's start (points near the bounds), moved a little, with every point
    inside the bounds."""
    while True:
        moved = np.concatenate((rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.02, 3)))
        T = scenario.initial_pose @ se3_exp(moved)
        uv, depths = _view(scenario, T)
        if np.all(depths > 0.05) and _past_bounds(uv, bounds) < -0.5:
            return T


LIMITS = [(None, None), (0.05, 0.5), (0.5, 1.0)]


def test_camera_space_exact_motion_stays_inside_on_random_tasks():
    """Every limit set (on main the curvature passes the bounds by 17 px without limits)."""
    scenario = load_scenario(f'{CASES}/case4_rot180_border.yaml')
    bounds = scenario.image_bounds
    rng = np.random.default_rng(15)
    worst = -np.inf
    for task in range(24):
        lam, limits = float(rng.choice([0.8, 0.5, 0.3, 0.1])), LIMITS[task % 3]
        controller = _controller(scenario, lam, limits)
        T = _random_start(scenario, rng, bounds)
        for _ in range(10):
            uv, depths = _view(scenario, T)
            out = controller.compute(ServoMeasurement(uv, depths, T))
            assert out.status == 'ok', out.reason
            for t in np.linspace(0.0, scenario.dt, SAMPLES + 1)[1:]:
                worst = max(worst, _past_bounds(_view(scenario, integrate_twist(T, out.twist, t))[0], bounds))
            T = integrate_twist(T, out.twist, scenario.dt)
    assert worst <= TOLERANCE_PX


@pytest.mark.parametrize('limits', LIMITS)
def test_joint_space_exact_motion_stays_inside_on_random_tasks(limits):
    scenario = load_scenario(f'{CASES}/a255_border_rot90.yaml')
    bounds, arm = scenario.image_bounds, scenario.robot
    rng = np.random.default_rng(16)
    worst = -np.inf
    for task in range(10):
        lam = float(rng.choice([0.95, 0.8, 0.6, 0.4, 0.2]))
        controller = _controller(scenario, lam, limits, 'joint')
        while True:
            q = arm.initial_joints + rng.normal(0.0, 0.03, arm.model.n) * [1, 1, 1, 1, 10]
            uv, depths = _view(scenario, arm.camera_pose(q))
            if _past_bounds(uv, bounds) < -0.5:
                break
        for _ in range(6):
            T = arm.camera_pose(q)
            uv, depths = _view(scenario, T)
            out = controller.compute(ServoMeasurement(uv, depths, T, q))
            assert out.status == 'ok', out.reason
            for t in np.linspace(0.0, scenario.dt, SAMPLES + 1)[1:]:
                uv_t = _view(scenario, arm.camera_pose(q + out.joint_velocities * t))[0]
                worst = max(worst, _past_bounds(uv_t, bounds))
            q = q + out.joint_velocities * scenario.dt
    assert worst <= TOLERANCE_PX


def test_robust_soco_with_latency_keeps_the_exact_motion_inside():
    """Robust SOCO with a latency of 1.5 Δt: the pending commands, then this one, executed exactly."""
    from dataclasses import replace
    from socovs_ros.core.uncertainty import Uncertainty
    scenario = load_scenario(f'{CASES}/case4_rot180_border.yaml')
    bounds, dt = scenario.image_bounds, scenario.dt
    config = replace(scenario.controller, error_reduction_rate=0.6,
                     uncertainty=Uncertainty(latency_s=1.5 * dt))
    controller = make_controller(config, scenario.camera)
    uv, depths = _view(scenario, scenario.desired_pose)
    controller.set_goal(ServoGoal(uv, depths, scenario.desired_pose))
    T, issued, worst = scenario.initial_pose, [], -np.inf
    for k in range(40):
        uv, depths = _view(scenario, T)
        out = controller.compute(ServoMeasurement(uv, depths, T))
        assert out.status == 'ok', out.reason
        issued.append(out.twist)
        for j, seconds in ((k - 2, 0.5 * dt), (k - 1, 0.5 * dt)):   # command j acts 1.5 Δt after t_j
            twist = issued[j] if j >= 0 else np.zeros(6)
            for _ in range(SAMPLES // 2):
                T = integrate_twist(T, twist, seconds / (SAMPLES // 2))
                worst = max(worst, _past_bounds(_view(scenario, T)[0], bounds))
    assert worst <= TOLERANCE_PX


SLOW_ARM = ['controller.linear_velocity_limit=0.05', 'controller.angular_velocity_limit=0.5']
BOUNDS_5PX = ['controller.image_bounds=[5,5,507,507]']
SIM_CASES = [
    ('a255_border_rot90', ['controller.lambda=0.8'] + SLOW_ARM),
    ('a255_border_rot90', ['controller.lambda=0.6']),
    ('case4_rot180_border', ['controller.lambda=0.5']),
    ('case5_ibvs_local_minimum', ['controller.lambda=0.875'] + BOUNDS_5PX),
    ('case5_ibvs_local_minimum', ['controller.lambda=0.6'] + BOUNDS_5PX),
]


@pytest.mark.parametrize('case, sets', SIM_CASES)
def test_issue_cases_keep_the_continuous_margin(case, sets):
    metrics = simulate(load_scenario(f'{CASES}/{case}.yaml', sets)).metrics
    assert metrics['status'] == 'converged', metrics['reason']
    assert metrics['min_bounds_margin_px'] >= -TOLERANCE_PX


@pytest.mark.slow
def test_grid_of_issue_15_has_no_run_below_the_tolerance():
    """Every case × λ × limit set (issue #15 part 2; test/visibility_grid.py prints the table)."""
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location('grid', Path(__file__).with_name('visibility_grid.py'))
    grid = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(grid)
    rows = [grid.run(case, lam, limits)
            for case in grid.CASES for limits in grid.LIMITS for lam in grid.LAMBDAS]
    below = [r for r in rows if r['bounded'] and r['margin'] < grid.TOLERANCE_PX]
    assert not below, below


def test_the_remainder_bound_of_the_gate_holds_on_exact_motions():
    """core.visibility.remainder_bound (the cheap gate's second-order bound) against the se3 exponential,
    while the points stay in its region: never exceeded (measured: at most 28% of it)."""
    from socovs_ros.core.camera import PinholeCamera
    from socovs_ros.core.interaction import pixel_interaction_matrix
    from socovs_ros.core.visibility import camera_points, remainder_bound
    camera = PinholeCamera(640, 480, 800.0, 700.0, 300.0, 250.0)
    region = (330.0 / 800.0, 260.0 / 700.0)
    rng = np.random.default_rng(7)
    checked, H = 0, 0.1
    for _ in range(400):
        depths = rng.uniform(0.2, 2.0, 3)
        uv = np.column_stack((rng.uniform(0.0, 630.0, 3), rng.uniform(0.0, 480.0, 3)))
        points, twist = camera_points(camera, uv, depths), rng.normal(size=6) * rng.uniform(0.01, 3.0)
        bound = remainder_bound(camera, list(1.0 / depths), region, list(twist), H)
        if bound is None:
            continue
        linear = pixel_interaction_matrix(camera, uv, depths) @ twist
        for t in np.linspace(0.0, H, 21)[1:]:
            local = points_in_frame(se3_exp(twist * t), points)
            xy = local[:, :2] / local[:, 2:3]
            if np.any(np.abs(xy) > region):
                break
            remainder = np.abs(camera.project(local).reshape(-1) - uv.reshape(-1) - linear * t)
            assert np.all(remainder <= np.array(bound) * (t / H) ** 2 * (1.0 + 1e-9))
            checked += 1
    assert checked > 2000


def test_keep_inside_scales_a_command_down_when_re_solving_does_not_help():
    """A program that ignores the tightening: after ROUNDS re-solves the command is scaled down along its
    direction, and its exact motion (checked independently) is inside; it ends even then."""
    from socovs_ros.core.camera import PinholeCamera
    from socovs_ros.core.visibility import ROUNDS, Window, camera_points, keep_inside, twist_motions
    camera = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
    uv, depths = np.array([[480.0, 256.0]]), np.array([1.0])
    s_lo, s_hi = np.array([10.0, 10.0]), np.array([500.0, 500.0])
    window = Window(camera, camera_points(camera, uv, depths), s_lo, s_hi, 0.1,
                    lambda twist, times: twist_motions(twist, times), features=uv)
    command = np.array([-0.3, 0.0, 0.0, 0.0, -0.2, 0.0])      # carries the point out through u = 500
    solves, tightenings = [], []

    def solve():
        solves.append(1)
        return command, 1
    twist, _, kappa, _ = keep_inside(window, (command, 1), solve, lambda hi, lo: tightenings.append(hi))
    assert len(solves) == ROUNDS and tightenings[-1] is None
    assert 0.0 <= kappa < 1.0 and np.allclose(twist, kappa * command)
    points = camera_points(camera, uv, depths)
    for t in np.linspace(0.0, 0.1, 101)[1:]:
        seen = camera.project(points_in_frame(se3_exp(twist * t), points))
        assert _past_bounds(seen, (10.0, 10.0, 500.0, 500.0)) <= TOLERANCE_PX


def test_keep_inside_blends_towards_a_braking_command_inside_the_acceleration_box():
    """The same command, the arm already moving out at v_prev (the acceleration box |v - v_prev| ≤ 0.05 per
    axis excludes zero): the step moves it towards the braking floor v_prev - 0.05 instead of towards
    zero, so the command stays inside the box (convex), and its exact motion is inside; with a floor
    whose own motion leaves the bounds it falls back to scaling towards zero."""
    from socovs_ros.core.camera import PinholeCamera
    from socovs_ros.core.visibility import Window, camera_points, keep_inside, twist_motions
    camera = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
    uv, depths = np.array([[480.0, 256.0]]), np.array([1.0])
    window = Window(camera, camera_points(camera, uv, depths), np.array([10.0, 10.0]),
                    np.array([500.0, 500.0]), 0.2, lambda twist, times: twist_motions(twist, times),
                    features=uv)
    previous = np.array([-0.1, 0.0, 0.0, 0.0, 0.0, 0.0])      # moving the point towards u = 500
    lower, upper = previous - 0.05, previous + 0.05
    floor = np.clip(0.0, lower, upper)                         # [-0.05, 0, ...]: the hardest braking
    command = np.array([-0.15, 0.0, 0.0, 0.0, -0.05, 0.0])      # in the box, it carries the point out
    assert window.excess(command).max() > 0.0
    twist, _, kappa, base = keep_inside(window, (command, 1), lambda: (command, 1), lambda hi, lo: None,
                                        floors=[floor])
    assert base is floor and 0.0 <= kappa < 1.0 and np.allclose(twist, floor + kappa * (command - floor))
    assert np.allclose(twist, np.clip(twist, lower, upper))
    points = camera_points(camera, uv, depths)
    for t in np.linspace(0.0, 0.2, 201)[1:]:
        seen = camera.project(points_in_frame(se3_exp(twist * t), points))
        assert _past_bounds(seen, (10.0, 10.0, 500.0, 500.0)) <= TOLERANCE_PX
    outward = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0])         # its own motion passes u = 500
    twist, _, kappa, base = keep_inside(window, (command, 1), lambda: (command, 1), lambda hi, lo: None,
                                        floors=[outward])
    assert base is None and np.allclose(twist, kappa * command)


def test_the_lagged_joint_path_is_the_integrated_motion_of_a_saturating_drive():
    """core.visibility.joint_motions with lag = (v0, Drive) against scipy's integration of q̈ =
    clip((u - q̇)/τ, ±a_max), q̇(0) = v0, through the A255's forward kinematics (the drive saturates
    early on: |u - v0| > a_max τ on most joints)."""
    from scipy.integrate import solve_ivp

    from socovs_ros.core.drive import Drive
    from socovs_ros.core.visibility import joint_motions
    arm = load_scenario(f'{CASES}/a255_border_rot90.yaml').robot
    robot, q = arm.model, arm.initial_joints
    rng = np.random.default_rng(5)
    v0, u, tau = rng.normal(0.0, 0.3, robot.n), rng.normal(0.0, 0.3, robot.n), 0.05
    a_max = np.array([2.0, 2.0, 2.0, 4.0, 8.0])
    times = np.linspace(0.0, 0.2, 9)[1:]
    motions = joint_motions(robot, q, None, (v0, Drive(tau, tuple(a_max))))(u, times)
    n = robot.n
    sol = solve_ivp(lambda t, y: np.concatenate((y[n:], np.clip((u - y[n:]) / tau, -a_max, a_max))),
                    (0.0, 0.2), np.concatenate((q, v0)), t_eval=times, rtol=1e-10, atol=1e-12, max_step=1e-3)
    T0 = robot.forward(q)
    for k in range(len(times)):
        assert np.allclose(motions[k], np.linalg.inv(T0) @ robot.forward(sol.y[:n, k]), atol=1e-7)


def test_the_lag_gate_bounds_the_image_motion_of_the_lagged_joint_path():
    """The lagged path's cheap check: the tool twist's change along a drive's q̇(t) from v0 towards u
    (first-order, and saturating at a_max) within lag_drift (integrated), and the exact image motion of
    that path (joint_motions with the lag) within remainder_bound of the linear prediction from the start
    twist J v0, while the points stay in the region: never exceeded."""
    from socovs_ros.core.drive import Drive
    from socovs_ros.core.interaction import pixel_interaction_matrix
    from socovs_ros.core.visibility import camera_points, image_track, joint_motions, joint_reach, lag_drift
    from socovs_ros.core.visibility import remainder_bound
    scenario = load_scenario(f'{CASES}/a255_border_rot90.yaml')
    arm, camera = scenario.robot, scenario.camera
    robot, reach = arm.model, joint_reach(arm.model)
    region = (320.0 / camera.fx, 240.0 / camera.fy)
    rng = np.random.default_rng(11)
    checked, H = 0, 0.15
    for k in range(300):
        drive = Drive(0.05, (2.0, 2.0, 2.0, 4.0, 8.0) if k % 2 else ())      # saturating, or first-order
        q = arm.initial_joints + rng.normal(0.0, 0.3, robot.n)
        v0, u = (rng.normal(0.0, 0.3, robot.n) * rng.uniform(0.05, 1.0) for _ in range(2))
        linear, angular = lag_drift(reach, v0, u, drive)
        J0 = robot.camera_jacobian(q)[1]
        for t in (0.01, 0.05, 0.15):
            velocity, moved = drive.step(v0.tolist(), u.tolist(), t)
            change = robot.camera_jacobian(q + np.array(moved))[1] @ np.array(velocity) - J0 @ v0
            assert np.linalg.norm(change[:3]) <= linear * t * (1.0 + 1e-9)
            assert np.linalg.norm(change[3:]) <= angular * t * (1.0 + 1e-9)
        depths = rng.uniform(0.2, 1.0, 4)
        uv = np.column_stack((rng.uniform(100.0, 540.0, 4), rng.uniform(80.0, 400.0, 4)))
        bound = remainder_bound(camera, list(1.0 / depths), region, list(J0 @ v0), H, (linear, angular))
        if bound is None:
            continue
        prediction = pixel_interaction_matrix(camera, uv, depths) @ (J0 @ v0)
        times = np.linspace(0.0, H, 16)[1:]
        track = image_track(camera, camera_points(camera, uv, depths),
                            joint_motions(robot, q, None, (v0, drive))(u, times))
        for t, seen in zip(times, track):
            xy = (seen.reshape(-1, 2) - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
            if np.any(np.abs(xy) > region):
                break
            remainder = np.abs(seen - uv.reshape(-1) - prediction * t)
            assert np.all(remainder <= np.array(bound) * (t / H) ** 2 * (1.0 + 1e-9))
            checked += 1
    assert checked > 1000


def test_the_controller_follows_its_lagging_drive_from_the_commands_sent():
    """drive_velocity (the lagged path's v0): the first-order drive of τ = drive_lag_s (no acceleration
    limit) after the commands sent, against scipy's integration of dv/dt = (u - v)/τ; zero after no
    command (the arm at rest), None without a lag."""
    from scipy.integrate import solve_ivp
    scenario = load_scenario(f'{CASES}/a255_border_rot90.yaml')
    config = scenario.controller.replace(method='soco', space='joint', drive_lag_s=0.05,
                                         joint_accelerations=())
    controller = make_controller(config, scenario.camera, scenario.robot.model)
    rng = np.random.default_rng(2)
    v = np.zeros(5)
    for _ in range(6):
        u = rng.normal(0.0, 0.2, 5)
        controller.set_previous_command(u)
        v = solve_ivp(lambda t, y: (u - y) / 0.05, (0.0, config.dt), v, rtol=1e-11, atol=1e-12).y[:, -1]
        assert np.allclose(controller.drive_velocity, v, atol=1e-8)
    controller.set_previous_command(None)                   # a stop: the drive slows towards zero
    v = solve_ivp(lambda t, y: -y / 0.05, (0.0, config.dt), v, rtol=1e-11, atol=1e-12).y[:, -1]
    assert np.allclose(controller.drive_velocity, v, atol=1e-8)
    still = make_controller(config.replace(drive_lag_s=0.0), scenario.camera, scenario.robot.model)
    still.set_previous_command(np.ones(5))
    assert still.drive_velocity is None


def test_the_twist_drift_bounds_the_change_of_the_arms_camera_twist():
    """core.visibility.twist_drift (the joint-space gate's ‖v̇‖, ‖ω̇‖ under a constant q̇) against the
    twist J(q + q̇ t) q̇ of the A255's kinematics: never exceeded (measured: at most 87% of it)."""
    from socovs_ros.core.visibility import joint_reach, twist_drift
    arm = load_scenario(f'{CASES}/a255_border_rot90.yaml').robot
    robot, reach = arm.model, joint_reach(arm.model)
    rng = np.random.default_rng(3)
    for _ in range(500):
        q = arm.initial_joints + rng.normal(0.0, 0.5, robot.n)
        qdot = rng.normal(0.0, 1.0, robot.n) * rng.uniform(0.01, 2.0)
        linear, angular = twist_drift(reach, qdot.tolist())
        start = robot.camera_jacobian(q)[1] @ qdot
        for t in (0.01, 0.05, 0.1):
            change = robot.camera_jacobian(q + qdot * t)[1] @ qdot - start
            assert np.linalg.norm(change[:3]) <= linear * t * (1.0 + 1e-9)
            assert np.linalg.norm(change[3:]) <= angular * t * (1.0 + 1e-9)
