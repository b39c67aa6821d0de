"""Robust SOCO in joint space (issue #15 part 3): the bounds of what the arm adds, and the guarantee on the
motion that happens.

References not written here: the TRUE camera twist by central differences of the true arm's forward
kinematics (not the Jacobian code), the true image points of the arm's exact motion q + q̇ t through the
true hand-eye at 10 samples per tick, and the simulator's true latency (core.simulator).
"""
import numpy as np
import pytest
from scipy.linalg import logm

from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import points_in_frame, se3_exp
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ServoGoal, ServoMeasurement
from socovs_ros.core.uncertainty import (Uncertainty, delay_pieces, jacobian_radius, pending_range,
                                         twist_map_radius)
from socovs_ros.core.visibility import joint_reach
from socovs_ros.tools.sim_cli import simulate

CASE = 'config/cases/a255_border_rot90.yaml'
#: how far past a bound a true point may be (issue #15: -0.01 px)
TOLERANCE_PX = 0.01


def _twist(T_from: np.ndarray, T_to: np.ndarray) -> np.ndarray:
    """[v; ω] of the rigid motion T_from⁻¹ T_to (matrix logarithm)."""
    xi = logm(np.linalg.solve(T_from, T_to)).real
    return np.array([xi[0, 3], xi[1, 3], xi[2, 3], xi[2, 1], xi[0, 2], xi[1, 0]])


def _error(rng, degrees: float, metres: float) -> np.ndarray:
    """A hand-eye error of at most `degrees` and `metres`, about and along random axes."""
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    angle, distance = np.radians(degrees) * rng.uniform(), metres * rng.uniform()
    return se3_exp(np.concatenate((distance * direction / np.linalg.norm(direction),
                                   angle * axis / np.linalg.norm(axis))))


def test_the_twist_map_radius_contains_the_true_camera_twist_of_the_arm():
    """‖(V_true - J q̇)_v‖ ≤ Σ K[0] |q̇| and the same for ω: V_true by central differences of the true arm
    (hand-eye error E, measured joints off by up to joint_rad), 200 random states and commands (measured:
    the largest gap 0.66 of the bound, the median 0.13)."""
    scenario, rng = load_scenario(CASE), np.random.default_rng(3)
    believed = scenario.robot.model
    u = Uncertainty(hand_eye_deg=2.0, hand_eye_m=0.01, joint_rad=0.01)
    B = jacobian_radius(joint_reach(believed), u)
    worst = 0.0
    for _ in range(200):
        true_arm = believed.with_tool(_error(rng, u.hand_eye_deg, u.hand_eye_m))
        q = scenario.robot.initial_joints + rng.uniform(-0.5, 0.5, believed.n)
        q_true = q + rng.uniform(-u.joint_rad, u.joint_rad, believed.n)
        qdot, h = rng.normal(size=believed.n), 1e-5
        V = (_twist(true_arm.forward(q_true), true_arm.forward(q_true + h * qdot))
             - _twist(true_arm.forward(q_true), true_arm.forward(q_true - h * qdot))) / (2 * h)
        J = believed.camera_jacobian(q, pose=False)[1]
        K = twist_map_radius(J, B, u)
        gap = V - J @ qdot
        bound = K @ np.abs(qdot)
        worst = max(worst, np.linalg.norm(gap[:3]) / bound[0], np.linalg.norm(gap[3:]) / bound[1])
    assert worst <= 1.0 + 1e-6, worst
    assert worst > 0.05, f'the bound is loose beyond use: at most {worst:.3f} of it is reached'


def test_pending_range_covers_every_latency_up_to_the_bound():
    """D(ℓ) by the plant's own delay model (delay_pieces) on a fine grid of ℓ in [0, bound]: every one lies
    in D + the rows' hull, the rows are attained, and D is D(bound)."""
    rng, dt = np.random.default_rng(5), 0.1
    history = [rng.normal(size=3) for _ in range(6)]
    k = len(history)

    def pending(latency):
        return sum((history[j] * s for j, s in delay_pieces(k, latency, dt, 0.0, latency) if 0 <= j < k),
                   np.zeros(3))
    for bound in (0.0, 0.04, 0.1, 0.27):
        D, rows = pending_range(history, bound, dt, 3)
        assert np.allclose(D, pending(bound))
        latencies = np.union1d(np.linspace(0.0, bound, 101), np.arange(0.0, bound, dt))   # with the corners
        grid = np.array([pending(ell) - D for ell in latencies])
        lo, hi = np.minimum(rows.min(axis=0), 0.0), np.maximum(rows.max(axis=0), 0.0)
        assert np.all(grid >= lo - 1e-12) and np.all(grid <= hi + 1e-12)
        assert np.allclose(grid.min(axis=0), lo) and np.allclose(grid.max(axis=0), hi)


def _view(scenario, T_target_camera):
    local = points_in_frame(T_target_camera, scenario.target_points)
    return scenario.camera.project(local), local[:, 2]


def _past(uv, bounds) -> float:
    u_min, v_min, u_max, v_max = bounds
    u, v = uv[:, 0], uv[:, 1]
    return float(np.max(np.concatenate((u - u_max, u_min - u, v - v_max, v_min - v))))


def _run_with_hand_eye_error(E: np.ndarray, lam: float, ticks: int, uncertainty):
    """(how far the true points went past the bounds over the executed motion, the last feature error px,
    ticks servoed): SOCO in joint space on the believed arm, the TRUE arm (tool · E) executing q̇ exactly;
    the goal taught by showing (the true view at the joints where the believed camera is at the goal)."""
    scenario = load_scenario(CASE)
    setup, believed = scenario.robot, scenario.robot.model
    true_arm = believed.with_tool(E)
    to_target = np.linalg.inv(setup.T_base_target)
    q_goal = setup.initial_joints.copy()
    for _ in range(50):     # the believed arm's joints at the desired pose
        J = believed.camera_jacobian(q_goal, pose=False)[1]
        q_goal = q_goal + np.linalg.lstsq(J, _twist(to_target @ believed.forward(q_goal),
                                                    scenario.desired_pose), rcond=None)[0]
    goal = to_target @ true_arm.forward(q_goal)
    config = scenario.controller.replace(error_reduction_rate=lam, uncertainty=uncertainty)
    controller = make_controller(config, scenario.camera, believed)
    uv_goal, depths = _view(scenario, goal)
    controller.set_goal(ServoGoal(uv_goal, depths, goal))
    q, past, error = setup.initial_joints.copy(), -np.inf, np.inf
    for k in range(ticks):
        T = to_target @ true_arm.forward(q)
        uv, depths = _view(scenario, T)
        error = float(np.abs(uv - uv_goal).max())
        out = controller.compute(ServoMeasurement(uv, depths, T, q))
        if out.status != 'ok':            # the supervisor stops the arm
            return past, error, k
        for t in np.linspace(0.0, scenario.dt, 11)[1:]:
            moved = to_target @ true_arm.forward(q + out.joint_velocities * t)
            past = max(past, _past(_view(scenario, moved)[0], scenario.image_bounds))
        q = q + out.joint_velocities * scenario.dt
    return past, error, ticks


def test_robust_joint_space_keeps_the_true_points_inside_under_a_hand_eye_error_where_nominal_does_not():
    """A 3° / 1 cm hand-eye error on the border case: nominal joint-space SOCO drives a true point past the
    bounds (measured: 3.3 px in 60 ticks); robust SOCO with the bounds of that error keeps every true
    point inside, at every sample of every tick it commands (it stops after 38 ticks: no decrease is
    feasible inside the worst-case bounds, and the supervisor holds the arm)."""
    E = se3_exp(np.array([0.01, 0.0, 0.0, 0.0, np.radians(3.0), 0.0]))
    nominal = _run_with_hand_eye_error(E, 0.99, 60, None)
    robust = _run_with_hand_eye_error(E, 0.99, 60, Uncertainty(hand_eye_deg=3.0, hand_eye_m=0.01))
    assert nominal[0] > 1.0, nominal
    assert robust[0] <= TOLERANCE_PX and robust[2] >= 20, robust


def test_robust_joint_space_converges_inside_the_bounds_with_a_small_hand_eye_error():
    """1° / 5 mm at λ 0.95: nominal SOCO passes the bounds (measured 0.61 px); robust SOCO stays inside
    (0.23 px) and reaches the goal within 0.5 px in 300 ticks."""
    E = se3_exp(np.array([0.005, 0.0, 0.0, 0.0, np.radians(1.0), 0.0]))
    nominal = _run_with_hand_eye_error(E, 0.95, 300, None)
    bounds = Uncertainty(hand_eye_deg=1.0, hand_eye_m=0.005)
    past, error, ticks = _run_with_hand_eye_error(E, 0.95, 300, bounds)
    assert nominal[0] > 0.1, nominal
    assert past <= TOLERANCE_PX and ticks == 300 and error < 0.5, (past, error, ticks)


@pytest.mark.parametrize('true_latency', [0.0, 0.05])
def test_the_latency_is_an_upper_bound_in_camera_space(true_latency):
    """The controller assumes 0.1 s; the loop has less (issue #15: 0.02-0.11 px past the bounds when the
    assumed latency was a value): the continuous margin holds, and the run converges."""
    result = simulate(load_scenario('config/cases/case4_rot180_border.yaml', [
        'controller.uncertainty_latency_s=0.1', f'latency_s={true_latency}', 'controller.lambda=0.8']))
    assert result.status == 'converged', result.reason
    assert result.metrics['min_bounds_margin_px'] >= -TOLERANCE_PX


def test_robust_joint_space_covers_a_true_latency_up_to_its_bound():
    """The arm with a true latency of 0.04 s (the simulator's, core.simulator): nominal joint-space SOCO
    passes a joint range or the bounds; robust SOCO told 0.05 s keeps the joints in range and the true
    points inside, on the executed motion."""
    overrides = ['latency_s=0.04', 'controller.lambda=0.95']
    nominal = simulate(load_scenario(CASE, overrides)).metrics
    robust = simulate(load_scenario(CASE, overrides + ['controller.uncertainty_latency_s=0.05'])).metrics
    assert nominal['joint_limits_violated'] or nominal['min_bounds_margin_px'] < -TOLERANCE_PX, nominal
    assert not robust['joint_limits_violated'] and robust['min_bounds_margin_px'] >= -TOLERANCE_PX, robust
    assert robust['status'] == 'converged', robust['reason']
