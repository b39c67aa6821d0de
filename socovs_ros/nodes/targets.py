"""The target model and goal the nodes read from their `scenario` / `target_file` parameters."""
from typing import Optional, Tuple

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.scenario import Scenario, load_scenario
from socovs_ros.nodes.runtime import resolve_case, resolve_config_file
from socovs_ros.vision.target import DotTarget, load_target, target_from_mapping


def scenario_parameter(name_or_path: str) -> Optional[Scenario]:
    """The scenario of a `scenario` parameter (a path or a case name); None for ''."""
    return load_scenario(resolve_case(name_or_path)) if name_or_path else None


def dot_target(scenario: str, target_file: str) -> Tuple[DotTarget, Optional[Scenario]]:
    """The target of `target_file` (a path or a name in config/targets), else the scenario's."""
    loaded = scenario_parameter(scenario)
    if target_file:
        return load_target(resolve_config_file(target_file, 'targets', 'target_file')), loaded
    if loaded is None:
        raise ConfigError('target: set the scenario parameter (a file or a case name) or target_file')
    return target_from_mapping(loaded.target_points, loaded.target, where=f'{scenario}: target'), loaded


def load_target_points(scenario: str, target_file: str) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """(target points (n, 3), the scenario's desired pose T_target_camera* or None)."""
    target, loaded = dot_target(scenario, target_file)
    return target.points, None if loaded is None else loaded.desired_pose
