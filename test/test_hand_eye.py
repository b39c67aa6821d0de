"""Hand-eye calibration (vision.hand_eye, core.hand_eye_stations) against the simulated rig's true mount."""
import numpy as np
import pytest

from socovs_ros.tools.hand_eye_sim import hand_eye_error, rig
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.hand_eye_stations import in_view
from socovs_ros.vision.hand_eye import (HAND_EYE_METHODS, ROBOT_WORLD_METHODS, OutlierRule, Station,
                                        calibrate_hand_eye, solve_ax_xb, solve_ax_yb)

TOL_MM, TOL_DEG = 1.0, 0.2


@pytest.fixture(scope='module')
def setup():
    r = rig()
    return r, r.plan(count=15, image_margin_px=80.0)


def test_planned_stations_are_inside_the_limits_and_see_the_target(setup):
    r, stations = setup
    assert len(stations) == 15
    assert len({tuple(np.round(q, 6)) for q in stations}) == 15
    for q in stations:
        assert np.all(q >= r.chain.lower + 0.05 - 1e-12) and np.all(q <= r.chain.upper - 0.05 + 1e-12)
        # planned with the nominal mount, still in view (by 20 px) through the true one
        assert in_view(r.camera, r.true_view(q), r.target.points, 20.0)


def test_every_method_and_the_robot_world_formulation_agree_without_noise(setup):
    r, qs = setup
    stations = [Station(r.chain.forward(q), r.true_view(q)) for q in qs]
    for method in HAND_EYE_METHODS:
        mm, deg = hand_eye_error(solve_ax_xb(stations, method), r.X_true)
        assert mm < 1e-3 and deg < 1e-4, method
    for method in ROBOT_WORLD_METHODS:          # AX = YB: X and the target in the base, independently
        X, T_base_target = solve_ax_yb(stations, method)
        mm, deg = hand_eye_error(X, r.X_true)
        assert mm < 1e-3 and deg < 1e-4, method
        assert np.allclose(T_base_target, r.T_base_target, atol=1e-6)


@pytest.mark.parametrize('seed', range(10))
def test_recovers_the_mount_within_1_mm_and_0_2_deg_at_0_3_px_noise(setup, seed):
    r, qs = setup
    rng = np.random.default_rng(seed)
    stations = [r.noisy_station(q, rng, 0.3) for q in qs]
    result = calibrate_hand_eye(stations, K=r.camera.matrix, target_points=r.target.points)
    mm, deg = hand_eye_error(result.T_tool_camera, r.X_true)
    assert mm < TOL_MM and deg < TOL_DEG
    assert result.rejected == []
    assert np.all(result.reprojection_px < 1.5)      # 0.3 px noise: about 0.3 px RMS per station
    # the linear methods alone (the poses only) are noise-limited far beyond that: the refinement matters
    linear = calibrate_hand_eye(stations)
    assert hand_eye_error(linear.T_tool_camera, r.X_true)[0] > mm


def test_recovers_the_mount_from_rendered_images_through_the_tracker(setup):
    r, qs = setup
    stations = [s for s in (r.rendered_station(q, i) for i, q in enumerate(qs)) if s is not None]
    assert len(stations) >= 12
    result = calibrate_hand_eye(stations, K=r.camera.matrix, target_points=r.target.points)
    mm, deg = hand_eye_error(result.T_tool_camera, r.X_true)
    assert mm < TOL_MM and deg < TOL_DEG
    # the independent AX = YB solution (Shah) on the same stations is as close to the truth
    shah_mm, shah_deg = hand_eye_error(solve_ax_yb(stations, 'shah')[0], r.X_true)
    assert shah_mm < 2.0 and shah_deg < 0.5


def test_outlier_stations_are_rejected(setup):
    r, qs = setup
    rng = np.random.default_rng(7)
    stations = [r.noisy_station(q, rng, 0.3) for q in qs]
    bad = (3, 11)
    for i, degrees in zip(bad, (3.0, 0.5)):   # joint_states of another pose: the shoulder reported off
        q = qs[i].copy()
        q[1] += np.radians(degrees)
        stations[i] = Station(r.chain.forward(q), stations[i].T_camera_target, stations[i].points_px)
    result = calibrate_hand_eye(stations, K=r.camera.matrix, target_points=r.target.points)
    assert result.rejected == list(bad)
    mm, deg = hand_eye_error(result.T_tool_camera, r.X_true)
    assert mm < TOL_MM and deg < TOL_DEG
    kept = calibrate_hand_eye(stations, rule=OutlierRule(k=1e6, floor_mm=1e6, floor_deg=1e6, floor_px=1e6),
                              K=r.camera.matrix, target_points=r.target.points)
    assert kept.rejected == [] and hand_eye_error(kept.T_tool_camera, r.X_true)[0] > 3 * TOL_MM


def test_bad_input_is_one_line_error(setup):
    r, qs = setup
    stations = [Station(r.chain.forward(q), r.true_view(q)) for q in qs]
    with pytest.raises(ConfigError, match='at least 3'):
        calibrate_hand_eye(stations[:2])
    with pytest.raises(ConfigError, match='hand-eye method'):
        solve_ax_xb(stations, 'nonsense')
    with pytest.raises(ConfigError, match='k must be positive'):
        calibrate_hand_eye(stations, rule=OutlierRule(k=0.0))
    with pytest.raises(ConfigError, match='joint limit'):
        r.plan(joint_margin_rad=5.0)
