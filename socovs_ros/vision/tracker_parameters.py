"""The tracker's options as the schema declares them (core.schema.TRACKER): the feature_tracker node's
parameters and socovs-track's flags are built from these Specs, so each option is named, ranged and
described once.

`OPTION_SPECS` are the TRACKER Specs of the `TrackerOptions` fields (same names and defaults; block_size
None is 0 there). `tracker_options` turns values of those names into validated options.
"""
from dataclasses import fields, replace
from typing import Any, Dict

from socovs_ros.core.schema import TRACKER, check_value
from socovs_ros.vision.target import DotTarget
from socovs_ros.vision.tracker import TrackerOptions, check_options

OPTION_NAMES = tuple(f.name for f in fields(TrackerOptions))
OPTION_SPECS = tuple(s for s in TRACKER if s.name in OPTION_NAMES)


def tracker_options(values: Dict[str, Any], target: DotTarget) -> TrackerOptions:
    """Validated TrackerOptions from `values` (name -> value of OPTION_SPECS; missing: the default; other
    keys are ignored), checked against the Specs' ranges and the target; ConfigError (one line)."""
    changes = {spec.name: check_value(spec, values[spec.name])
               for spec in OPTION_SPECS if spec.name in values}
    if changes.get('block_size') == 0:
        changes['block_size'] = None
    return check_options(replace(TrackerOptions(), **changes), target)
