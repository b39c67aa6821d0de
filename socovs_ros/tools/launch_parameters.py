"""What a node gets from ROS 2 parameter files, as one flat mapping for a launch file.

A section named by the node's bare name (`visual_servo_controller:`, as in config/crs_a255.yaml) is
read by ROS as the node in the root namespace only. A launch file that gives launch_ros one merged dict
per node (written under `/**`) applies the files whatever the namespace: each file in order, later
files winning, its `/**` section, then the node's own (`name`, `/name`, `/**/name`, `/<ns>/name` or
`/<ns>: {name: ...}`). A section without a `ros__parameters` mapping is a ConfigError.
"""
from typing import Sequence

from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError


def _section(data: dict, key: str, path) -> dict:
    value = data.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict) or not isinstance(value.get('ros__parameters', {}), dict):
        raise ConfigError(f'{path}: {key}: expected a mapping with ros__parameters')
    return value.get('ros__parameters', {})


def node_parameters(files: Sequence, node: str, namespace: str = '') -> dict:
    """The merged parameters of node `node` in `namespace` ('' or '/ns') from the files, in order."""
    namespace = namespace.strip('/')
    merged = {}
    for path in files:
        data = read_yaml_mapping(path, 'ROS 2 parameters file (node: {ros__parameters: ...})')
        merged.update(_section(data, '/**', path))
        names = ['/**/' + node, node, '/' + node] + ([f'/{namespace}/{node}'] if namespace else [])
        for key in names:
            merged.update(_section(data, key, path))
        nested = data.get('/' + namespace) if namespace else None
        if isinstance(nested, dict):
            merged.update(_section(nested, node, path))
    return merged
