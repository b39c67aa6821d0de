"""Run metrics computed from a Trajectory (and, with an arm, its joints) alone, so that simulated and
ROS-recorded runs compare alike."""
from typing import Optional

import numpy as np

from socovs_ros.core.pose import theta_u
from socovs_ros.core.robot import joint_margins
from socovs_ros.core.trajectory import Trajectory

METRIC_KEYS = ('final_feature_error_px', 'final_position_error_m', 'final_rotation_error_deg',
               'camera_path_m', 'camera_straight_m', 'feature_path_px_mean', 'feature_straight_px_mean',
               'max_retreat_m', 'min_image_margin_px', 'visibility_violated', 'max_linear_speed',
               'max_angular_speed')
#: an executed twist violates the error cone (3.17) when its ratio exceeds λ by more than this (the
#: solver's own tolerance on SOCO's planned twist is about 1e-7)
CONE_SLACK = 1e-5


def feature_errors_px(trajectory: Trajectory) -> np.ndarray:
    """(N, n) distance of every point to its desired position at every sample."""
    return np.linalg.norm(trajectory.features_px - trajectory.desired_features_px[None], axis=2)


def pose_errors(T_target_camera: np.ndarray, desired_pose: np.ndarray):
    """(position error in m, rotation error in degrees) of one camera pose."""
    position = float(np.linalg.norm(T_target_camera[:3, 3] - desired_pose[:3, 3]))
    rotation = float(np.degrees(np.linalg.norm(theta_u(desired_pose[:3, :3].T @ T_target_camera[:3, :3]))))
    return position, rotation


def image_margins_px(features_px: np.ndarray, image_size) -> np.ndarray:
    """Signed distance of each point to the nearest border of a width x height image (negative = outside)."""
    width, height = image_size
    u, v = features_px[..., 0], features_px[..., 1]
    return np.minimum(np.minimum(u, width - u), np.minimum(v, height - v))


def past_bounds_px(features_px: np.ndarray, bounds) -> float:
    """How far the farthest point lies beyond the box bounds = (u_min, v_min, u_max, v_max), px
    (negative: every point inside, by that much)."""
    u_min, v_min, u_max, v_max = bounds
    low, high = np.array([u_min, v_min]), np.array([u_max, v_max])
    return float(max((low - features_px).max(), (features_px - high).max()))


def path_length(points: np.ndarray) -> np.ndarray:
    """Length of polylines along axis 0: points (N, ..., d) -> (...)."""
    return np.linalg.norm(np.diff(points, axis=0), axis=-1).sum(axis=0)


def trajectory_metrics(trajectory: Trajectory) -> dict:
    """The METRIC_KEYS of one run (plain floats and bools, JSON-ready)."""
    t = trajectory
    positions = t.camera_poses[:, :3, 3]
    final_position, final_rotation = pose_errors(t.camera_poses[-1], t.desired_pose)
    centroid = t.target_points.mean(axis=0)
    distance = np.linalg.norm(positions - centroid, axis=1)
    reference = max(distance[0], float(np.linalg.norm(t.desired_pose[:3, 3] - centroid)))
    violated = None if t.image_bounds is None else past_bounds_px(t.features_px, t.image_bounds) > 0.0
    return {
        'final_feature_error_px': float(feature_errors_px(t)[-1].max()),
        'final_position_error_m': final_position,
        'final_rotation_error_deg': final_rotation,
        'camera_path_m': float(path_length(positions)),
        'camera_straight_m': float(np.linalg.norm(positions[0] - t.desired_pose[:3, 3])),
        'feature_path_px_mean': float(path_length(t.features_px).mean()),
        'feature_straight_px_mean': float(np.linalg.norm(t.features_px[0] - t.desired_features_px,
                                                         axis=1).mean()),
        'max_retreat_m': float(max(0.0, distance.max() - reference)),
        'min_image_margin_px': float(image_margins_px(t.features_px, t.image_size).min()),
        'visibility_violated': violated,
        'max_linear_speed': float(np.linalg.norm(t.twists[:, :3], axis=1).max()),
        'max_angular_speed': float(np.linalg.norm(t.twists[:, 3:], axis=1).max()),
    }


def acceleration_ratio(commands, dt: float, a_max) -> float:
    """max over ticks and joints of |q̇ₖ - q̇ₖ₋₁| / (Δt a_max) of a command sequence from rest (q̇₋₁ = 0)."""
    commands = np.array(commands, dtype=float).reshape(-1, np.size(a_max))
    if not commands.size:
        return 0.0
    steps = np.abs(np.diff(commands, axis=0, prepend=np.zeros((1, commands.shape[1]))))
    return float(np.max(steps / (dt * np.asarray(a_max, dtype=float))))


def joint_metrics(robot, positions: np.ndarray, velocities: np.ndarray, mismatches, cone_excess,
                  motion: Optional[dict] = None) -> dict:
    """The joint and executed-motion metrics of a run with a robot (core.simulator's module docstring);
    `motion` (the simulator's): the sampled executed joints, the commands, their Δt, the acceleration limits
    and the executed |Δq̇|/h of every sample."""
    margins = joint_margins(robot, positions)
    cone = np.array(cone_excess)
    metrics = {'min_joint_margin': float(margins.min()),
               'joint_limits_violated': bool(margins.min() < 0.0),
               'max_joint_speed_ratio': float(np.max(np.abs(velocities) / robot.velocity)),
               'max_twist_mismatch': float(max(mismatches, default=0.0)),
               'error_cone_violations': int(np.sum(cone > CONE_SLACK)) if cone.size else None,
               'max_error_cone_excess': float(cone.max()) if cone.size else None}
    if motion is not None:
        sampled = float(joint_margins(robot, np.array(motion['sampled'] or positions)).min())
        metrics.update(min_joint_margin=min(metrics['min_joint_margin'], sampled), joint_limits_violated=bool(
            min(metrics['min_joint_margin'], sampled) < 0.0))
        a_max = np.array(motion['acceleration'])
        limited = bool(np.isfinite(a_max).any())
        metrics['max_joint_acceleration_ratio'] = acceleration_ratio(
            motion['commands'], motion['dt'], a_max) if limited else None
        changes = np.array(motion['changes']).reshape(-1, a_max.size)
        metrics['max_executed_acceleration_ratio'] = float(np.max(changes / a_max, initial=0.0)) \
            if limited else None
    return metrics
