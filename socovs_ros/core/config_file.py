"""Reading the project's YAML files (scenarios, targets, camera_info) with one-line errors."""
import re

import yaml

from socovs_ros.core.errors import ConfigError


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as 1e-3 (PyYAML's YAML 1.1 reads them as strings)."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


def parse_yaml(text: str):
    """YAML text to Python, YAML 1.2 floats included."""
    return yaml.load(text, Loader=_Loader)


def read_yaml_mapping(path, what: str) -> dict:
    """The top-level mapping of a YAML file; ConfigError naming the file otherwise.

    `what` names the file's kind and contents in the errors, e.g. 'target file (points, ...)'.
    """
    try:
        with open(path, encoding='utf-8') as stream:
            text = stream.read()
    except OSError as error:
        raise ConfigError(f'{path}: cannot read {what.split(" (")[0]} ({error.strerror})') from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ConfigError(f'{path}: not valid YAML{where}') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level: a {what}')
    return data
