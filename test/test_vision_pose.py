"""Pose estimation from image points: every method, IPPE's two-fold ambiguity, unusable input."""
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, theta_u, transform_from_xyz_rpy_deg, transform_points
from socovs_ros.vision.pose_estimation import estimate_pose, refine_pose

CAMERA = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
SQUARE = np.array([[0.015, 0.015, 0], [0.015, -0.015, 0], [-0.015, -0.015, 0], [-0.015, 0.015, 0]])
SOLID = np.array([[0, 0, 0], [0.03, 0, 0], [0, 0.03, 0], [0.03, 0.03, 0.01], [0.015, -0.01, 0.015],
                  [-0.01, 0.02, 0.02]]) - 0.01
POSE = transform_from_xyz_rpy_deg([0.004, -0.003, 0.21], [25, -15, 60])


def image_of(points, T=POSE):
    return CAMERA.project(transform_points(T, points), distort=False)


def rotation_deg(T_a, T_b) -> float:
    return float(np.degrees(np.linalg.norm(theta_u((invert_transform(T_a) @ T_b)[:3, :3]))))


@pytest.mark.parametrize('method, points', [('auto', SQUARE), ('ippe', SQUARE), ('homography', SQUARE),
                                            ('sqpnp', SQUARE), ('iterative', SQUARE), ('auto', SOLID),
                                            ('sqpnp', SOLID), ('iterative', SOLID)])
def test_exact_points_give_the_exact_pose(method, points):
    estimate = estimate_pose(image_of(points), points, CAMERA, method=method)
    np.testing.assert_allclose(estimate.T_camera_target, POSE, atol=1e-6)
    np.testing.assert_allclose(estimate.depths_m, transform_points(POSE, points)[:, 2], atol=1e-6)
    assert estimate.reprojection_error_px < 1e-4


def test_homography_is_the_unrefined_papers_method():
    noisy = image_of(SQUARE) + np.random.default_rng(0).normal(0, 0.3, (4, 2))
    homography = estimate_pose(noisy, SQUARE, CAMERA, method='homography')
    ippe = estimate_pose(noisy, SQUARE, CAMERA, method='ippe')
    assert homography.reprojection_error_px >= ippe.reprojection_error_px
    assert np.linalg.norm(homography.T_camera_target[:3, 3] - POSE[:3, 3]) < 0.01 * 0.21


def test_ippe_ambiguity_is_resolved_by_continuity():
    """Fronto-parallel and far: both IPPE solutions fit the noisy points; the previous pose decides."""
    far = transform_from_xyz_rpy_deg([0.0, 0.0, 1.2], [2.0, -1.5, 30])
    rng = np.random.default_rng(3)
    flips = 0
    for _ in range(20):
        noisy = image_of(SQUARE, far) + rng.normal(0, 0.2, (4, 2))
        free = estimate_pose(noisy, SQUARE, CAMERA)
        continuous = estimate_pose(noisy, SQUARE, CAMERA, previous=far)
        flips += rotation_deg(free.T_camera_target, far) > 2.0
        assert rotation_deg(continuous.T_camera_target, far) < rotation_deg(free.T_camera_target, far) + 1e-9
    assert flips > 0      # without the previous pose, the mirrored solution wins sometimes


def test_refine_pose_follows_small_motion():
    moved = POSE @ transform_from_xyz_rpy_deg([0.001, 0.0, 0.002], [1.0, 0.5, -1.0])
    refined = refine_pose(image_of(SQUARE, moved), SQUARE, CAMERA, POSE)
    np.testing.assert_allclose(refined.T_camera_target, moved, atol=1e-7)


def test_unusable_points_give_none_and_bad_methods_an_error():
    points = image_of(SQUARE)
    assert estimate_pose(points[:3], SQUARE[:3], CAMERA) is None
    assert estimate_pose(np.r_[points[:3], [[np.nan, 1.0]]], SQUARE, CAMERA) is None
    assert refine_pose(points[:2], SQUARE[:2], CAMERA, POSE) is None
    with pytest.raises(ConfigError, match='pose method'):
        estimate_pose(points, SQUARE, CAMERA, method='epnp')
    with pytest.raises(ConfigError, match='coplanar'):
        estimate_pose(image_of(SOLID), SOLID, CAMERA, method='homography')
