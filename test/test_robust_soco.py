"""Robust SOCO (core.robust_soco, core.uncertainty): every bound against random errors inside the model.

The references are independent of the robust program: the true interaction matrix of
core.interaction at sampled true intrinsics and depths, the exact rigid-body motion of core.pose with
the TRUE camera, and nominal SOCO's own program (core.soco, fixed λ) for the fastest feasible λ.
"""
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.interaction import pixel_interaction_matrix
from socovs_ros.core.methods import make_controller
from socovs_ros.core.pose import (integrate_twist, points_in_frame, pose_error,
                                  pose_jacobian, pose_vector, transform_from_xyz_rpy_deg)
from socovs_ros.core.robust_soco import RobustSocoController, stretch_to_robust_cone
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.servo import ControllerConfig, ServoGoal, ServoMeasurement
from socovs_ros.core.soco import SocoController
from socovs_ros.core.uncertainty import Uncertainty, delay_pieces, interaction_bounds

CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
SQUARE = np.array([[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]])
BOUNDS = (10.0, 10.0, 500.0, 500.0)
MODEL = Uncertainty(focal_rel=0.1, principal_px=20.0, depth_rel=0.2, noise_px=1.0)
DT = 0.1


def draw_truth(rng, believed: PinholeCamera, u: Uncertainty):
    """A true camera with |f - f_true| <= focal_rel f_true and |c - c_true| <= principal_px."""
    f_true = np.array([believed.fx, believed.fy]) / (1.0 + rng.uniform(-u.focal_rel, u.focal_rel, 2))
    c_true = np.array([believed.cx, believed.cy]) + rng.uniform(-u.principal_px, u.principal_px, 2)
    return believed.with_intrinsics(fx=f_true[0], fy=f_true[1], cx=c_true[0], cy=c_true[1])


def pose(xyz, rpy):
    return transform_from_xyz_rpy_deg(xyz, rpy)


def seen_at(T, camera=CAMERA) -> ServoMeasurement:
    """Exact features, depths and pose of the square seen from T."""
    in_camera = points_in_frame(T, SQUARE)
    return ServoMeasurement(camera.project(in_camera), in_camera[:, 2], T)


def goal_at(T) -> ServoGoal:
    m = seen_at(T)
    return ServoGoal(m.features_px, m.depths_m, T)


def test_the_uncertainty_fields_are_validated_by_name():
    for field, value in (('focal_rel', -0.1), ('focal_rel', 1.0), ('depth_rel', 1.5),
                         ('noise_px', float('nan')), ('latency_s', 'x'), ('principal_px', True)):
        with pytest.raises(ConfigError, match=f'uncertainty.{field}'):
            ControllerConfig(uncertainty=Uncertainty(**{field: value})).validate()
    with pytest.raises(ConfigError, match='uncertainty: robust SOCO needs the measured depths'):
        ControllerConfig(depth_mode='desired', uncertainty=MODEL).validate()
    assert Uncertainty().is_nominal and not MODEL.is_nominal and Uncertainty(latency_s=0.1).model_free


def test_the_scenario_sets_the_uncertainty_and_names_a_bad_key(tmp_path):
    # the controller node's uncertainty_* parameters, by the same names and ranges in a scenario
    case = 'config/cases/case2_rot90_border.yaml'
    scenario = load_scenario(case, ['controller.uncertainty_focal_rel=0.1',
                                    'controller.uncertainty_noise_px=1'])
    assert scenario.controller.uncertainty == Uncertainty(focal_rel=0.1, noise_px=1.0)
    assert load_scenario(case).controller.uncertainty is None
    with pytest.raises(ConfigError, match="controller.uncertainty_focal: unknown key; did you mean "
                                          "'uncertainty_focal_rel'"):
        load_scenario(case, ['controller.uncertainty_focal=0.1'])
    with pytest.raises(ConfigError, match=r'controller.uncertainty_depth_rel: must lie in \[0, 0.5\]'):
        load_scenario(case, ['controller.uncertainty_depth_rel=1.0'])
    with pytest.raises(ConfigError, match=r'controller.uncertainty_noise_px: must lie in \[0, 20\]'):
        load_scenario(case, ['controller.uncertainty_noise_px=-1'])
    arm = load_scenario('config/cases/a255_exp3_rot60.yaml',
                        ['controller.uncertainty_noise_px=1', 'controller.uncertainty_joint_rad=0.001'])
    assert arm.controller.space == 'joint' and arm.controller.uncertainty.joint_rad == 0.001
    with pytest.raises(ConfigError, match='controller.uncertainty.joint_rad: bounds the joint-space'):
        load_scenario('config/cases/a255_exp3_rot60.yaml', ['controller.space=camera',
                                                            'controller.uncertainty_joint_rad=0.001'])


def test_the_interval_hull_contains_every_true_interaction_matrix():
    rng = np.random.default_rng(1)
    uv = np.array([[12.0, 30.0], [490.0, 250.0], [256.0, 256.0], [100.0, 498.0]])
    z = np.array([1.0, 1.2, 0.9, 1.5])
    centre, radius = interaction_bounds(CAMERA, uv, z, Uncertainty())
    assert np.allclose(centre, pixel_interaction_matrix(CAMERA, uv, z), rtol=1e-12, atol=1e-9)
    assert not radius.any()
    centre, radius = interaction_bounds(CAMERA, uv, z, MODEL)
    outside, draws = 0, 5000
    for _ in range(draws):
        true = draw_truth(rng, CAMERA, MODEL)
        true_uv = uv + rng.uniform(-MODEL.noise_px, MODEL.noise_px, uv.shape)   # uv is what was measured
        true_z = z * (1.0 + rng.uniform(-MODEL.depth_rel, MODEL.depth_rel, z.shape))
        L = pixel_interaction_matrix(true, true_uv, true_z)
        outside += int(np.any(np.abs(L - centre) > radius + 1e-9))
    print(f'true L outside the hull: {outside} of {draws}')
    assert outside == 0


def test_delay_pieces_cover_the_window_with_the_commands_that_act_there():
    dt = 0.1
    assert list(delay_pieces(7, 0.0, dt, 0.0, dt)) == [(7, pytest.approx(dt))]
    for latency in (0.0, 0.03, 0.1, 0.25):
        # the plant's window, the controller's (the commands still pending), one inside both
        for start, stop in ((0.0, dt), (0.0, latency), (0.02, latency + 0.07)):
            if stop <= start:
                continue
            pieces = list(delay_pieces(10, latency, dt, start, stop))
            assert sum(s for _, s in pieces) == pytest.approx(max(0.0, stop - start), abs=1e-12)
            for t in np.linspace(start, stop, 7)[:-1]:   # the command acting at t (brute force)
                j = 10 + int(np.floor((t - latency) / dt + 1e-12))
                assert j in [k for k, _ in pieces]


def draw_belief(rng, true: PinholeCamera, u: Uncertainty):
    """A believed camera in the model around the true one: f = f_true (1 ± focal_rel), c = c_true ± c_px."""
    f = np.array([true.fx, true.fy]) * (1.0 + rng.uniform(-u.focal_rel, u.focal_rel, 2))
    c = np.array([true.cx, true.cy]) + rng.uniform(-u.principal_px, u.principal_px, 2)
    return true.with_intrinsics(fx=f[0], fy=f[1], cx=c[0], cy=c[1])


def given_depths(rng, T, u: Uncertainty):
    """The depths a controller is given: Z with Z_true in Z (1 ± depth_rel)."""
    return points_in_frame(T, SQUARE)[:, 2] / (1.0 + rng.uniform(-u.depth_rel, u.depth_rel, len(SQUARE)))


def border_tick(rng, model, start, goal_pose, config):
    """One tick from `start`, errors drawn in `model`, the true camera CAMERA: the TRUE points after it."""
    controller = make_controller(config, draw_belief(rng, CAMERA, model))
    goal_uv = seen_at(goal_pose).features_px
    controller.set_goal(ServoGoal(goal_uv, given_depths(rng, goal_pose, model), goal_pose))
    true_uv = seen_at(start).features_px
    measured = true_uv + rng.uniform(-model.noise_px, model.noise_px, true_uv.shape)
    out = controller.compute(ServoMeasurement(measured, given_depths(rng, start, model), start))
    assert out.status == 'ok', out.reason
    return seen_at(integrate_twist(start, out.twist, DT)).features_px


#: (start, goal): 90° and 179° at the border (cases 2 and 4), a tilted 50° 1.5 px inside the bounds
BORDER_STARTS = {'90°': (([-0.001, 0.001, -1.025], [0, 0, 90.0]), ([0.001, 0.001, -1.025], [0, 0, 0])),
                 '179°': (([-0.001, -0.001, -1.042], [0, 0, 179.0]), ([0.001, 0.001, -1.042], [0, 0, 0])),
                 'tilted 50°': (([-0.011, 0.119, -1.45], [3.0, -3.0, 50.0]), ([0.0, 0.0, -1.45], [0, 0, 0]))}


@pytest.mark.parametrize('name', list(BORDER_STARTS))
def test_robust_visibility_holds_for_every_drawn_error_and_nominal_does_not(name):
    """(3.22) robust: the TRUE points after the command stay in the bounds, for errors drawn in the model."""
    rng = np.random.default_rng(7)
    start, goal_pose = (pose(*p) for p in BORDER_STARTS[name])
    counts = {}
    for kind, u in (('robust', MODEL), ('nominal', None)):
        config = ControllerConfig(dt=DT, image_bounds=BOUNDS, uncertainty=u, error_reduction_rate=0.9)
        broken = 0
        for _ in range(150):
            after = border_tick(rng, MODEL, start, goal_pose, config)
            broken += int(np.any(after < BOUNDS[:2]) or np.any(after > BOUNDS[2:]))
        counts[kind] = broken
    print(f'{name}: true points out of the bounds after one tick, of 150 draws: {counts}')
    assert counts['robust'] == 0 and counts['nominal'] > 0   # the test can tell a violation


def test_robust_error_reduction_cone_holds_for_every_true_interaction_matrix():
    """(3.17) robust: ‖E + J_true d‖ ≤ λ‖E‖ for every L_true in the model (the linear model of the tick)."""
    rng = np.random.default_rng(3)
    goal_pose = pose([0.0, 0.0, -1.5], [0, 0, 0])
    start = pose([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])
    counts = {}
    for name, u in (('robust', MODEL), ('nominal', None)):
        config = ControllerConfig(dt=DT, uncertainty=u, error_reduction_rate=0.9)
        controller = make_controller(config, CAMERA)
        controller.set_goal(goal_at(goal_pose))
        m = seen_at(start)
        s, z = m.features_px, m.depths_m
        out = controller.compute(m)
        assert out.status == 'ok' and not out.reduced_rate and out.achieved_rate == 0.9
        e_c = pose_error(pose_vector(start), pose_vector(goal_pose))
        e_s = (s - controller._goal_s.reshape(-1, 2)).reshape(-1)
        w = controller.feature_weight
        E = np.concatenate((e_c, w * e_s))
        G = pose_jacobian(pose_vector(start))
        broken = 0
        for _ in range(2000):
            true = draw_truth(rng, CAMERA, MODEL)
            L = pixel_interaction_matrix(true, s + rng.uniform(-1, 1, s.shape),
                                         z * (1 + rng.uniform(-0.2, 0.2, 4)))
            nxt = E + np.concatenate((G @ out.twist, w * (L @ out.twist))) * DT
            broken += int(np.linalg.norm(nxt) > 0.9 * np.linalg.norm(E) * (1 + 1e-6))
        counts[name] = broken
    print(f'(3.17) broken for the true L, of 2000 draws: {counts}')
    assert counts['robust'] == 0 and counts['nominal'] > 0


def test_an_infeasible_rate_gives_the_fastest_feasible_decrease_and_says_so():
    goal_pose = pose([0.0, 0.0, -1.5], [0, 0, 0])
    start = pose([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])
    config = ControllerConfig(dt=DT, error_reduction_rate=0.5, linear_velocity_limit=0.01,
                              angular_velocity_limit=0.02)
    goal, m = goal_at(goal_pose), seen_at(start)
    controller = make_controller(config, CAMERA)
    controller.set_goal(goal)
    out = controller.compute(m)
    assert out.status == 'ok' and out.reduced_rate and 0.5 < out.achieved_rate < 1.0
    assert 'reduced rate' in out.reason
    assert np.abs(out.twist[:3]).max() <= 0.01 + 1e-12 and np.abs(out.twist[3:]).max() <= 0.02 + 1e-12
    # nominal SOCO's own program (fixed λ) is feasible just above the achieved rate, not just below it
    for rate, status in ((out.achieved_rate + 2e-3, 'ok'), (out.achieved_rate - 2e-3, 'infeasible')):
        nominal = SocoController(config.replace(error_reduction_rate=rate), CAMERA)
        nominal.set_goal(goal)
        assert nominal.compute(m).status == status, rate


def test_the_fastest_feasible_decrease_keeps_the_visibility_box():
    """At the border with a λ the bounds cannot allow, the reduced-rate tick still keeps every point in."""
    goal_pose = pose([0.0, 0.0, -1.025], [0, 0, 0])
    start = pose([0.0, 0.0, -1.025], [0, 0, 90.0])
    goal = goal_at(goal_pose)
    for u in (None, MODEL):
        config = ControllerConfig(dt=DT, error_reduction_rate=0.5, image_bounds=BOUNDS, uncertainty=u,
                                  linear_velocity_limit=0.05, angular_velocity_limit=0.2)
        controller = make_controller(config, CAMERA)
        controller.set_goal(goal)
        T, reduced = start, 0
        for _ in range(30):
            out = controller.compute(seen_at(T))
            assert out.status == 'ok' and out.achieved_rate < 1.0
            reduced += out.reduced_rate
            T = integrate_twist(T, out.twist, DT)
            after = CAMERA.project(points_in_frame(T, SQUARE))
            assert np.all(after >= np.array(BOUNDS[:2]) - 0.05)
            assert np.all(after <= np.array(BOUNDS[2:]) + 0.05)
        assert reduced == 30


def test_latency_is_set_per_tick_and_predicts_the_pending_commands():
    controller = make_controller(ControllerConfig(dt=DT, uncertainty=Uncertainty(latency_s=0.15)), CAMERA)
    assert isinstance(controller, RobustSocoController)
    goal_pose = pose([0.0, 0.0, -1.5], [0, 0, 0])
    controller.set_goal(goal_at(goal_pose))
    m = seen_at(pose([0.1, 0.0, -1.7], [0, 0, 20.0]))
    twists = [controller.compute(m).twist for _ in range(3)]
    # 0.15 s: the last command for 0.1 s and the one before for 0.05 s
    assert np.allclose(controller.pending_displacement(), 0.1 * twists[2] + 0.05 * twists[1])
    controller.set_latency(0.0)
    assert not controller.pending_displacement().any()
    for bad in (-0.1, float('nan'), 'x', 100.0):
        with pytest.raises(ConfigError, match='latency_s'):
            controller.set_latency(bad)


def test_nominal_soco_through_make_controller_is_unchanged_when_feasible():
    goal_pose = pose([0.0, 0.0, -1.5], [0, 0, 0])
    start = pose([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])
    goal, m = goal_at(goal_pose), seen_at(start)
    outs = []
    for controller in (make_controller(ControllerConfig(), CAMERA),
                       SocoController(ControllerConfig(), CAMERA)):
        controller.set_goal(goal)
        outs.append(controller.compute(m))
    assert np.array_equal(outs[0].twist, outs[1].twist) and outs[0].achieved_rate == 0.99


def test_a_recorded_stop_counts_as_a_zero_command_in_the_pending_motion():
    controller = RobustSocoController(ControllerConfig(), CAMERA)
    controller.set_latency(0.15)
    controller._history = [np.ones(6)] * 3          # three twists returned at Δt = 0.1 s
    moving = controller.pending_displacement()
    controller.record_stop()                        # the supervisor commanded zero instead of a fourth
    stopped = controller.pending_displacement()
    assert np.all(np.abs(stopped) < np.abs(moving))


def smallest_stretch_by_search(E, a, b, bound, top=100.0):
    """The smallest κ in [1, top] with ‖E + κ a‖ + κ b ≤ bound by a grid and bisection (None: none)."""
    grid = np.linspace(1.0, top, 20001)
    ok = np.linalg.norm(E[None, :] + grid[:, None] * a[None, :], axis=1) + grid * b <= bound
    if not ok.any():
        return None
    k = int(np.argmax(ok))
    if k == 0:
        return 1.0
    lo, hi = grid[k - 1], grid[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if np.linalg.norm(E + mid * a) + mid * b <= bound else (mid, hi)
    return hi


def test_the_stretch_to_the_robust_cone_is_the_smallest_one_a_search_finds():
    """stretch_to_robust_cone against a grid search: found where the search finds one, the same κ, and
    the robust (3.17) holds for it in floating point; None where no κ in [1, 100] meets it."""
    rng = np.random.default_rng(11)
    found = none = 0
    for _ in range(400):
        E = rng.normal(size=14)
        lam = rng.uniform(0.5, 0.99)
        # a step that decreases the nominal error by about (1 - λ), perturbed; a worst error b of it
        a = -(1.0 - lam) * E * rng.uniform(0.2, 1.5) + rng.normal(scale=0.3 * (1.0 - lam), size=14)
        b = rng.uniform(0.0, 0.6) * np.linalg.norm(a)
        bound = lam * np.linalg.norm(E)
        kappa, reference = stretch_to_robust_cone(E, a, b, bound), smallest_stretch_by_search(E, a, b, bound)
        if reference is None or reference > 99.0:
            assert kappa is None or kappa > 99.0
            none += 1
            continue
        assert kappa is not None and kappa == pytest.approx(reference, rel=1e-6)
        assert np.linalg.norm(E + kappa * a) + kappa * b <= bound
        found += 1
    assert found > 100 and none > 20      # both outcomes are exercised


def test_the_robust_tick_takes_the_nominal_direction_further_where_that_meets_every_robust_row():
    """Away from the bounds and the limits, robust SOCO's twist is nominal SOCO's, stretched (κ > 1): the
    same direction, so the same path (docs/robustness.md, the price of each bound)."""
    goal = goal_at(pose([0.0, 0.0, -1.5], [0, 0, 0]))
    for start in (pose([0.0, 0.0, -1.5], [0, 0, 179.0]), pose([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])):
        m = seen_at(start)
        twists = []
        for u in (MODEL, None):
            controller = make_controller(ControllerConfig(dt=DT, uncertainty=u), CAMERA)
            controller.set_goal(goal)
            out = controller.compute(m)
            assert out.status == 'ok' and out.achieved_rate == 0.99
            twists.append(np.asarray(out.twist))
        kappa = np.linalg.norm(twists[0]) / np.linalg.norm(twists[1])
        assert kappa > 1.0
        assert np.allclose(twists[0], kappa * twists[1], atol=1e-9 * np.linalg.norm(twists[0]))
