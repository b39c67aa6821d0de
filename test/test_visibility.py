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
    return float(np.max(np.concatenate((uv[:, 0] - u_max, u_min - uv[:, 0], uv[:, 1] - v_max, v_min - uv[:, 1]))))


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
        T = scenario.initial_pose @ se3_exp(np.concatenate((rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.02, 3))))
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


SIM_CASES = [
    ('a255_border_rot90', ['controller.lambda=0.8', 'velocity_limits.linear=0.05', 'velocity_limits.angular=0.5']),
    ('a255_border_rot90', ['controller.lambda=0.6']),
    ('case4_rot180_border', ['controller.lambda=0.5']),
    ('case5_ibvs_local_minimum', ['controller.lambda=0.875', 'image_bounds.min=[5,5]', 'image_bounds.max=[507,507]']),
    ('case5_ibvs_local_minimum', ['controller.lambda=0.6', 'image_bounds.min=[5,5]', 'image_bounds.max=[507,507]']),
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
    rows = [grid.run(case, lam, limits) for case in grid.CASES for limits in grid.LIMITS for lam in grid.LAMBDAS]
    below = [r for r in rows if r['bounded'] and r['margin'] < grid.TOLERANCE_PX]
    assert not below, below


