"""Pose algebra (eqs. 2.6-2.9), exact twist integration, camera model and interaction matrix."""
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError, SingularOrientationError
from socovs_ros.core.interaction import pixel_interaction_matrix, servo_interaction_matrix
from socovs_ros.core import pose

RNG = np.random.default_rng(7)


def random_pose_vector():
    return np.concatenate((RNG.uniform(-1, 1, 3), RNG.uniform(-np.pi, np.pi, 1),
                           RNG.uniform(-1.2, 1.2, 1), RNG.uniform(-np.pi, np.pi, 1)))


def test_rotation_matches_eq_2_6_and_round_trips():
    for _ in range(50):
        P = random_pose_vector()
        phi, theta, psi = P[3:]
        cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        cp, sp = np.cos(psi), np.sin(psi)
        expected = np.array([
            [cf * ct, cf * st * sp - sf * cp, cf * st * cp + sf * sp],
            [sf * ct, sf * st * sp + cf * cp, sf * st * cp - cf * sp],
            [-st, ct * sp, ct * cp]])
        np.testing.assert_allclose(pose.rotation_from_ypr(phi, theta, psi), expected, atol=1e-12)
        np.testing.assert_allclose(pose.pose_vector(pose.transform_from_pose_vector(P)), P, atol=1e-9)


def test_pose_jacobian_predicts_the_pose_rate_of_an_exact_motion():
    for _ in range(20):
        P = random_pose_vector()
        twist = RNG.normal(size=6)
        h = 1e-6
        T = pose.transform_from_pose_vector(P)
        P_next = pose.pose_vector(pose.integrate_twist(T, twist, h))
        rate = pose.pose_error(P_next, P) / h
        np.testing.assert_allclose(rate, pose.pose_jacobian(P) @ twist, rtol=1e-4, atol=1e-4)


def test_transition_matrix_determinant_and_singularity_error():
    T = pose.transition_matrix(0.3, 0.4)
    assert np.linalg.det(T) == pytest.approx(-np.cos(0.4))
    with pytest.raises(SingularOrientationError, match='another reference frame'):
        pose.pose_jacobian([0, 0, 0, 0.1, np.pi / 2, 0.2])


def test_wrap_angle_range():
    wrapped = pose.wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.1 - 2 * np.pi]))
    np.testing.assert_allclose(wrapped, [np.pi, np.pi, np.pi, 0.1], atol=1e-12)


def test_integrate_twist_is_exact_for_a_screw_motion():
    T0 = np.eye(4)
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])
    T1 = pose.integrate_twist(T0, twist, 1.0)
    np.testing.assert_allclose(T1[:3, :3], pose.rotation_z(np.pi / 2), atol=1e-12)
    # ten small steps equal one large one
    Ts = T0
    screw = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    for _ in range(10):
        Ts = pose.integrate_twist(Ts, screw, 0.1)
    np.testing.assert_allclose(Ts, pose.integrate_twist(T0, screw, 1.0), atol=1e-12)


def test_twist_adjoint_maps_point_velocities():
    T_a_b = pose.transform_from_pose_vector(random_pose_vector())
    twist_b = RNG.normal(size=6)
    twist_a = pose.twist_adjoint(T_a_b) @ twist_b
    h = 1e-6
    # the same motion seen in frame a: T_a_b exp(ξ_b h) T_a_b^-1 = exp(ξ_a h)
    lhs = T_a_b @ pose.se3_exp(twist_b * h) @ pose.invert_transform(T_a_b)
    np.testing.assert_allclose(lhs, pose.se3_exp(twist_a * h), atol=1e-9)


def test_theta_u_magnitude_and_near_pi():
    for angle in (0.0, 0.3, 2.0, np.pi - 1e-8):
        axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
        R = pose.se3_exp(np.concatenate((np.zeros(3), axis * angle)))[:3, :3]
        tu = pose.theta_u(R)
        assert np.linalg.norm(tu) == pytest.approx(angle, abs=1e-6)
        np.testing.assert_allclose(pose.se3_exp(np.concatenate((np.zeros(3), tu)))[:3, :3], R, atol=1e-6)


def test_camera_projection_and_bad_intrinsics():
    cam = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
    np.testing.assert_allclose(cam.project([[0.1, -0.2, 2.0]]), [[306.0, 156.0]])
    np.testing.assert_allclose(cam.pixel_to_normalized(cam.normalized_to_pixel([[0.3, 0.4]])), [[0.3, 0.4]])
    with pytest.raises(ConfigError, match='fx'):
        PinholeCamera(512, 512, 0.0, 1000.0, 256.0, 256.0)


def test_interaction_matrix_predicts_feature_motion():
    cam = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
    points = np.array([[0.015, 0.015, 0.3], [0.015, -0.015, 0.31],
                       [-0.015, -0.015, 0.29], [-0.015, 0.015, 0.3]])
    twist = RNG.normal(size=6) * 0.1
    h = 1e-6
    T = pose.se3_exp(twist * h)
    moved = pose.transform_points(pose.invert_transform(T), points)
    rate = (cam.project(moved) - cam.project(points)).reshape(-1) / h
    L = pixel_interaction_matrix(cam, cam.project(points), points[:, 2])
    np.testing.assert_allclose(rate, L @ twist, rtol=1e-4, atol=1e-3)
    mean = servo_interaction_matrix(cam, cam.project(points), points[:, 2], cam.project(points),
                                    points[:, 2], 'mean')
    np.testing.assert_allclose(mean, L)


def test_closed_form_inverse_transition_matrix():
    for _ in range(20):
        phi, theta = RNG.uniform(-np.pi, np.pi), RNG.uniform(-1.5, 1.5)
        product = pose.inverse_transition_matrix(phi, theta) @ pose.transition_matrix(phi, theta)
        np.testing.assert_allclose(product, np.eye(3), atol=1e-9)


def test_points_in_frame_inverts_the_frame_pose():
    rng = np.random.default_rng(3)
    T = pose.transform_from_xyz_rpy_deg([0.3, -0.2, -1.5], [10.0, -20.0, 150.0])
    points = rng.uniform(-0.5, 0.5, (5, 3))
    in_frame = pose.points_in_frame(T, points)
    np.testing.assert_allclose(pose.transform_points(T, in_frame), points, atol=1e-12)
    # a camera 1.5 m in front of the target plane, looking at it: depth 1.5 m at the origin
    looking = pose.transform_from_xyz_rpy_deg([0.0, 0.0, -1.5], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(pose.points_in_frame(looking, [[0.0, 0.0, 0.0]]), [[0.0, 0.0, 1.5]])
