"""The tracker's options as the schema declares them (core.schema.TRACKER): the feature_tracker node's
parameters and socovs-track's flags are built from these Specs, so each option is named, ranged and
described once.

`OPTION_SPECS` are the TRACKER Specs of the `TrackerOptions` fields (same names and defaults; block_size
None is 0 there). `tracker_options` turns values of those names into validated options.
"""
import math
from dataclasses import fields, replace
from typing import Any, Dict

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.schema import TRACKER, Spec
from socovs_ros.vision.target import DotTarget
from socovs_ros.vision.tracker import TrackerOptions, check_options

OPTION_NAMES = tuple(f.name for f in fields(TrackerOptions))
OPTION_SPECS = tuple(s for s in TRACKER if s.name in OPTION_NAMES)


def check_range(spec: Spec, value: Any) -> None:
    """ConfigError (one line) unless the value is of the Spec's type, within its range and choices."""
    kind = type(spec.default)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    fits = {bool: isinstance(value, bool), int: number and float(value).is_integer(), float: number,
            str: isinstance(value, str)}.get(kind, True)
    if not fits:
        expected = {bool: 'true or false', int: 'an integer', float: 'a number', str: 'a string'}[kind]
        raise ConfigError(f'{spec.name}: expected {expected}, got {value!r}')
    if spec.range is not None and not (math.isfinite(value) and spec.range[0] <= value <= spec.range[1]):
        raise ConfigError(f'{spec.name}: {value!r} is out of range [{spec.range[0]:g}, {spec.range[1]:g}]')
    if spec.choices and value not in spec.choices:
        raise ConfigError(f'{spec.name}: expected one of {", ".join(spec.choices)}, got {value!r}')


def tracker_options(values: Dict[str, Any], target: DotTarget) -> TrackerOptions:
    """Validated TrackerOptions from `values` (name -> value of OPTION_SPECS; missing: the default; other
    keys are ignored), checked against the Specs' ranges and the target; ConfigError (one line)."""
    changes = {}
    for spec in OPTION_SPECS:
        if spec.name in values:
            value = values[spec.name]
            check_range(spec, value)
            changes[spec.name] = int(value) if isinstance(spec.default, int) and \
                not isinstance(spec.default, bool) else value
    if changes.get('block_size') == 0:
        changes['block_size'] = None
    return check_options(replace(TrackerOptions(), **changes), target)
