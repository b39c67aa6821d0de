"""Goal arbitration of the servo session: which s*, Z* and P* the arm drives towards.

The goal is the captured one (`capture`, the node's ~/capture_goal), else the settings' desired_pose /
desired_features, else the scenario's desired pose. A goal is used only when it is plausible with the
current camera (core.plausibility.goal_problem); a new desired_* replaces a captured goal.
"""
from typing import Optional, Tuple

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.plausibility import goal_problem
from socovs_ros.core.pose import invert_transform, points_in_frame, transform_points
from socovs_ros.core.servo import ServoGoal


class GoalArbiter:
    """Holds the captured goal and the scenario's pose; `candidate(settings)` is the goal they give."""

    def __init__(self, target_points: np.ndarray, scenario_pose: Optional[np.ndarray]):
        self.target_points = target_points
        self.scenario_pose = scenario_pose
        self.captured: Optional[ServoGoal] = None

    def candidate(self, settings) -> Tuple[Optional[ServoGoal], str]:
        """(goal, the source it comes from); (None, source) when there is none."""
        if self.captured is not None:
            return self.captured, 'capture_goal'
        pose = settings.desired_pose
        source = 'desired_pose' if pose is not None else 'scenario'
        pose = self.scenario_pose if pose is None else pose
        if pose is None:
            return None, source
        in_camera = points_in_frame(pose, self.target_points)
        features = settings.desired_features
        if features is None:
            return ServoGoal(None, in_camera[:, 2], pose), source      # projected once a camera is known
        return ServoGoal(features, in_camera[:, 2], pose), 'desired_features'

    def resolve(self, settings, camera: PinholeCamera) -> Tuple[Optional[ServoGoal], str]:
        """(goal with its features, '') or (None, why it is implausible) with this camera; (None, '')
        when there is no goal yet."""
        goal, source = self.candidate(settings)
        if goal is None:
            return None, ''
        if goal.features_px is None:
            in_camera = points_in_frame(goal.camera_pose, self.target_points)
            goal = ServoGoal(camera.project(in_camera, distort=False), goal.depths_m, goal.camera_pose)
        problem = goal_problem(goal.features_px, goal.depths_m, camera, settings.config.image_bounds,
                               settings.plausibility, source)
        return (None, problem) if problem else (goal, '')

    def capture(self, features_px: np.ndarray, T_camera_target: np.ndarray) -> None:
        """The measured features and pose of one image become the goal."""
        depths = transform_points(T_camera_target, self.target_points)[:, 2]
        self.captured = ServoGoal(features_px.copy(), depths, invert_transform(T_camera_target))

    def resolve_new(self, old, new, camera: PinholeCamera) -> str:
        """Why the goal that settings `new` would give (after `old`) is implausible ('' if it is not)."""
        captured = self.captured
        if self.replaced(old, new):
            self.captured = None
        try:
            return self.resolve(new, camera)[1]
        finally:
            self.captured = captured

    def desired_changed(self, old, new) -> None:
        """A new desired_pose / desired_features replaces a captured goal."""
        if self.replaced(old, new):
            self.captured = None

    @staticmethod
    def replaced(old, new) -> bool:
        """Settings `new` change desired_pose or desired_features of `old`."""
        return old is not None and not (_same_array(old.desired_pose, new.desired_pose)
                                        and _same_array(old.desired_features, new.desired_features))


def same_goal(a: Optional[ServoGoal], b: Optional[ServoGoal]) -> bool:
    if a is None or b is None:
        return a is b
    return all(_same_array(x, y) for x, y in ((a.features_px, b.features_px), (a.depths_m, b.depths_m),
                                              (a.camera_pose, b.camera_pose)))


def _same_array(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
