"""What a node gets from ROS 2 parameter files, as one flat mapping for a launch file.

A section named by the node's bare name (`visual_servo_controller:`, as in config/crs_a255.yaml) is
read by ROS as the node in the root namespace only. A launch file that gives launch_ros one merged dict
per node (written under `/**`) applies the files whatever the namespace: each file in order, later
files winning, its `/**` section, then the node's own (`name`, `/name`, `/**/name`, `/<ns>/name` or
`/<ns>: {name: ...}`). A section without a `ros__parameters` mapping is a ConfigError.
A launch argument that sets a node parameter is declared from core.schema (`schema_argument`).
"""
from typing import Sequence

from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.schema import TABLES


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


def parameter_description(node: str, name: str) -> str:
    """The description of node `node`'s parameter `name` in core.schema (for a launch argument)."""
    return _spec(node, name).description


def schema_argument(node: str, name: str, default=None) -> tuple:
    """(name, default as launch text, description) of a launch argument that sets node `node`'s
    parameter `name`: the description, and the default unless the launch file has its own, from the
    node's table in core.schema."""
    spec = _spec(node, name)
    value = spec.default if default is None else default
    return name, str(value).lower() if isinstance(value, bool) else str(value), spec.description


def _spec(node: str, name: str):
    return next(spec for spec in TABLES[node] if spec.name == name)
