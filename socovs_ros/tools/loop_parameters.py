"""The parameters of one run of the loop: the case's goal taught by showing, bounds, limits, law.

`loop_parameters` gives the -p overrides of every node; socovs-demo, the launch file, the tests and
bench/bench_ros.py all start the loop with them.
"""
from pathlib import Path
from typing import Optional

import numpy as np

from socovs_ros.core.settings import MISCALIBRATED_REPROJECTION_PX
from socovs_ros.tools.ros_processes import CONTROLLER, WATCHDOG

#: Controller parameters that command_watchdog reads too, with the same meaning for the commands it
#: checks (the rate, the camera-twist limits, the arm's model); the params files set them under /**.
SHARED_WITH_WATCHDOG = ('rate_hz', 'linear_velocity_limit', 'angular_velocity_limit', 'space',
                        'robot_description_file', 'base_link', 'tip_link')


def taught_goal(scenario) -> dict:
    """Teaching by showing (the paper's Case 7): the goal is what the tracker measures, with the believed
    intrinsics (CameraInfo), in the image the true camera takes at the desired pose.

    With a miscalibrated belief, the desired pose projected with the belief would not be what the camera
    sees there: features and pose of the goal would contradict each other.
    """
    from socovs_ros.core.errors import ConfigError
    from socovs_ros.core.pose import invert_transform, xyz_rpy_deg_from_transform
    from socovs_ros.vision.renderer import render_target
    from socovs_ros.vision.target import target_from_mapping
    from socovs_ros.vision.fiducial_tracker import make_tracker
    target = target_from_mapping(scenario.target_points, scenario.target)
    T_camera_target = invert_transform(scenario.desired_pose)
    image = render_target(scenario.camera, target, T_camera_target).image
    seen = make_tracker(target, scenario.controller_camera).process(image, 'mono8', pose_hint=T_camera_target)
    if seen.status != 'ok':
        raise ConfigError(f'{scenario.name}: the tracker does not see the target at the desired pose: '
                          f'{seen.status}: {seen.reason}')
    xyz, rpy_deg = xyz_rpy_deg_from_transform(invert_transform(seen.pose.T_camera_target))
    return {'desired_features': [float(v) for v in seen.points_px.reshape(-1)],
            'desired_pose': [float(v) for v in np.concatenate((xyz, rpy_deg))]}


#: The scenario's controller parameters that the loop takes (the rate, λ and the gain stay the params
#: file's: the ROS loop runs at the camera's rate).
SCENARIO_LAW = ('image_bounds', 'alpha', 'feature_weight', 'depth_mode', 'pbvs_rotation', 'axis_mask',
                'converged_feature_px', 'converged_position_m', 'converged_rotation_deg',
                'linear_velocity_limit', 'angular_velocity_limit')


def scenario_parameters(scenario) -> dict:
    """Controller parameters that the scenario fixes: the taught goal, bounds, limits, thresholds, law
    (the same names in the scenario and the node; an unset bound or limit keeps the params file's)."""
    values = {k: scenario.parameters[k] for k in SCENARIO_LAW if scenario.parameters[k] not in (None, [])}
    if scenario.controller_camera != scenario.camera:
        values['max_reprojection_px'] = MISCALIBRATED_REPROJECTION_PX   # core.settings says why
    return {**values, **arm_parameters(scenario), **taught_goal(scenario)}


def arm_parameters(scenario) -> dict:
    """Joint space (a scenario with a robot: section and controller.space joint): the controller plans
    the joint velocity of the scenario's arm and commands the mock's JointGroupVelocityController."""
    from socovs_ros.core.pose import xyz_rpy_deg_from_transform
    robot = scenario.robot
    if robot is None or scenario.controller.space != 'joint':
        return {}
    xyz, rpy_deg = xyz_rpy_deg_from_transform(robot.controller_hand_eye)   # the controller's belief
    return {'space': 'joint', 'robot_description_file': robot.model_path, 'base_link': robot.base_link,
            'tip_link': robot.tip_link, 'hand_eye': [float(v) for v in np.concatenate((xyz, rpy_deg))],
            'joint_limit_margin': scenario.parameters['joint_limit_margin']}


def loop_parameters(scenario_path: Path, scenario, method: str, extra: Optional[dict] = None,
                    scenario_controller: bool = True) -> dict:
    """-p overrides of every node for one run of the loop (the watchdog's: the controller's shared ones).

    With `scenario_controller` the scenario's bounds, limits, thresholds and law details override the
    parameters file (False: keep the file's, e.g. config/crs_a255.yaml).
    """
    from socovs_ros.core.pose import xyz_rpy_deg_from_transform
    controller = {'scenario': str(scenario_path), 'method': method,
                  **(scenario_parameters(scenario) if scenario_controller else {}), **(extra or {})}
    xyz, rpy_deg = xyz_rpy_deg_from_transform(scenario.initial_pose)
    hint = [float(v) for v in np.concatenate((xyz, rpy_deg))]
    return {'mock_camera_robot': {'scenario': str(scenario_path)},
            'feature_tracker': {'scenario': str(scenario_path), 'initial_pose_hint': hint},
            WATCHDOG: {k: controller[k] for k in SHARED_WITH_WATCHDOG if k in controller},
            CONTROLLER: controller}
