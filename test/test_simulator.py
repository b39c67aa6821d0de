"""Closed-loop simulator mechanics and trajectory metrics (the paper's claims are in test_paper_claims)."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.metrics import METRIC_KEYS, trajectory_metrics
from socovs_ros.core.pose import points_in_frame, transform
from socovs_ros.core.scenario import load_scenario
from socovs_ros.core.simulator import run_scenario, undistort_pixels
from socovs_ros.core.trajectory import Trajectory
from socovs_ros.vision.pose_estimation import estimate_pose

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'


@pytest.fixture(scope='module')
def case1():
    return load_scenario(CASES / 'case1_general.yaml')


def true_pixels(scenario, T_target_camera):
    in_camera = points_in_frame(T_target_camera, scenario.target_points)
    return scenario.camera.project(in_camera)


def test_ibvs_run_records_a_consistent_trajectory(case1):
    result = run_scenario(case1, 'ibvs', pose_estimator=estimate_pose)
    t = result.trajectory
    assert result.status == 'converged' and result.steps == len(t.times) - 1
    np.testing.assert_allclose(t.camera_poses[0], case1.initial_pose)
    np.testing.assert_allclose(t.desired_features_px, true_pixels(case1, case1.desired_pose))
    for k in (0, len(t.times) // 2, -1):
        np.testing.assert_allclose(t.features_px[k], true_pixels(case1, t.camera_poses[k]), atol=1e-9)
    np.testing.assert_allclose(np.diff(t.times), case1.dt)
    assert np.all(t.twists[-1] == 0.0) and np.linalg.norm(t.twists[0]) > 0
    m = result.metrics
    assert set(METRIC_KEYS) <= set(m)
    assert m['final_feature_error_px'] <= case1.convergence.feature_px
    assert m['final_position_error_m'] <= case1.convergence.position_m
    assert m['alpha'] is None and m['solve_time_us_median'] > 0
    assert len(result.control_statuses) == result.steps and set(result.control_statuses) == {'ok'}


def test_max_steps_stops_after_that_many_ticks(case1):
    result = run_scenario(replace(case1, max_steps=3), 'pbvs', pose_estimator=estimate_pose)
    assert (result.status, result.steps, len(result.trajectory.times)) == ('max_steps', 3, 4)


def test_failed_pose_estimate_stops_the_run(case1):
    calls = []

    def failing(points_px, target_points, camera, previous):
        calls.append(previous)
        return estimate_pose(points_px, target_points, camera, previous) if len(calls) <= 3 else None

    result = run_scenario(case1, 'soco', pose_estimator=failing)
    assert result.status == 'pose_failed' and 'pose estimation' in result.reason
    assert result.steps == 2  # the goal, then ticks 0 and 1; tick 2 fails
    assert calls[0] is None and calls[1] is not None  # the goal's estimate seeds the first tick


def test_controller_sees_noisy_features_through_the_believed_camera():
    scenario = load_scenario(CASES / 'case7_noisy_miscalibrated.yaml', ['max_steps=20'])
    seen = []

    def recording(points_px, target_points, camera, previous):
        seen.append((np.array(points_px), camera))
        return estimate_pose(points_px, target_points, camera, previous)

    result = run_scenario(scenario, 'ibvs', pose_estimator=recording)
    assert all(camera == scenario.controller_camera for _, camera in seen)
    np.testing.assert_allclose(seen[0][0], result.trajectory.desired_features_px)  # s* is noise-free
    deviations = np.concatenate([points - true for (points, _), true in
                                 zip(seen[1:], result.trajectory.features_px)])
    assert np.abs(deviations).max() <= scenario.noise_px
    assert np.abs(deviations).max() > 0.9 * scenario.noise_px  # uniform in [-2, 2] px really is used


def test_same_seed_same_run_other_seed_other_run():
    scenario = load_scenario(CASES / 'case8_noisy_translation.yaml', ['max_steps=30'])
    a, b = (run_scenario(scenario, 'ibvs', pose_estimator=estimate_pose) for _ in range(2))
    c = run_scenario(replace(scenario, seed=1), 'ibvs', pose_estimator=estimate_pose)
    np.testing.assert_array_equal(a.trajectory.camera_poses, b.trajectory.camera_poses)
    assert not np.allclose(a.trajectory.camera_poses[-1], c.trajectory.camera_poses[-1])


def test_a_lying_pose_estimate_never_moves_the_camera(case1):
    # the simulator runs the robot's loop: its plausibility gates catch what would drive PBVS through
    # the target (before the session, this run ended behind_camera)
    def lying(points_px, target_points, camera, previous):
        """After the goal, the camera is reported 20 m farther back than it is: PBVS would lunge."""
        estimate = estimate_pose(points_px, target_points, camera, previous)
        if previous is not None:
            estimate.T_camera_target = estimate.T_camera_target.copy()
            estimate.T_camera_target[2, 3] += 20.0
        return estimate

    result = run_scenario(case1, 'pbvs', pose_estimator=lying)
    assert result.status == 'lost' and 'target_pose disagrees with the features' in result.reason
    assert np.allclose(result.trajectory.camera_poses, case1.initial_pose)   # not a millimetre moved


def test_points_leaving_the_true_image_is_features_lost():
    scenario = load_scenario(CASES / 'case2_rot90_border.yaml')
    result = run_scenario(scenario, 'pbvs', pose_estimator=estimate_pose)
    assert result.status == 'features_lost'
    assert result.metrics['min_image_margin_px'] < 0.0


def test_undistort_inverts_the_plumb_bob_model():
    camera = PinholeCamera(640, 480, 600.0, 610.0, 320.0, 240.0, (-0.25, 0.08, 0.001, -0.0005, 0.0))
    xy = np.array([[0.0, 0.0], [0.3, -0.2], [-0.4, 0.3]])
    distorted = camera.normalized_to_pixel(camera.distort_normalized(xy))
    np.testing.assert_allclose(undistort_pixels(camera, distorted), camera.normalized_to_pixel(xy), atol=1e-6)


def line_trajectory(bounds=None) -> Trajectory:
    """Camera moving 1 m straight towards the target, then 0.5 m back out and in again."""
    z = np.concatenate((np.linspace(-3.0, -2.0, 11), np.linspace(-2.0, -2.5, 6)[1:],
                        np.linspace(-2.5, -2.0, 6)[1:]))
    poses = np.array([transform(np.eye(3), [0.0, 0.0, zk]) for zk in z])
    points = np.array([[0.1, 0.1, 0.0], [-0.1, 0.1, 0.0], [-0.1, -0.1, 0.0], [0.1, -0.1, 0.0]])
    camera = PinholeCamera(200, 200, 100.0, 100.0, 100.0, 100.0)
    features = np.array([camera.project(points_in_frame(T, points)) for T in poses])
    twists = np.zeros((len(z), 6))
    twists[:, 2], twists[3, 5] = 1.0, -2.0
    return Trajectory(np.arange(len(z)) * 0.1, poses, features, twists, features[10], poses[10], points,
                      (200, 200), bounds)


def test_metrics_of_a_known_trajectory():
    m = trajectory_metrics(line_trajectory())
    assert m['camera_path_m'] == pytest.approx(2.0)
    assert m['camera_straight_m'] == pytest.approx(1.0)
    assert m['final_position_error_m'] == pytest.approx(0.0, abs=1e-12)
    assert m['final_rotation_error_deg'] == pytest.approx(0.0, abs=1e-9)
    assert m['final_feature_error_px'] == pytest.approx(0.0, abs=1e-9)
    assert m['max_retreat_m'] == pytest.approx(0.0)  # it never got farther than its 3 m start
    corner = 100.0 * 0.1 * np.sqrt(2.0)   # a point's distance from the image centre (px) times Z (m)
    assert m['feature_straight_px_mean'] == pytest.approx(corner * (1 / 2.0 - 1 / 3.0))
    out_and_back = 2 * (1 / 2.0 - 1 / 2.5)
    assert m['feature_path_px_mean'] == pytest.approx(corner * ((1 / 2.0 - 1 / 3.0) + out_and_back))
    assert m['min_image_margin_px'] == pytest.approx(100.0 - 100.0 * 0.1 / 2.0)
    assert m['visibility_violated'] is None
    assert m['max_linear_speed'] == pytest.approx(1.0) and m['max_angular_speed'] == pytest.approx(2.0)


def test_retreat_and_visibility_metrics():
    t = line_trajectory(bounds=(96.0, 96.0, 104.0, 104.0))
    assert trajectory_metrics(t)['visibility_violated'] is True
    t.image_bounds = (10.0, 10.0, 190.0, 190.0)
    assert trajectory_metrics(t)['visibility_violated'] is False
    t.desired_pose = transform(np.eye(3), [0.0, 0.0, -3.0])  # now moving in first is the detour
    t.camera_poses = t.camera_poses.copy()
    t.camera_poses[5, 2, 3] = -3.4
    assert trajectory_metrics(t)['max_retreat_m'] == pytest.approx(0.4)
