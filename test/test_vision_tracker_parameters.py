"""The tracker's options as schema Specs (core.schema.TRACKER): the dataclass's defaults, ranges that
refuse bad values in one line, and a value that changes what the tracker finds."""
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.core.schema import TRACKER
from socovs_ros.vision.pose_estimation import POSE_METHODS
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import load_target
from socovs_ros.vision.tracker import DotTracker, TrackerOptions
from socovs_ros.vision.tracker_parameters import OPTION_SPECS, tracker_options

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIREFLY = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
CRS = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])


def test_every_option_is_a_spec_with_the_dataclass_default_and_type():
    defaults = TrackerOptions()
    names = [f.name for f in fields(TrackerOptions)]
    assert sorted(s.name for s in OPTION_SPECS) == sorted(names)
    assert len({s.name for s in TRACKER}) == len(TRACKER)
    for spec in OPTION_SPECS:
        default = getattr(defaults, spec.name)
        default = 0 if default is None else default          # block_size: 0 is None (automatic)
        assert default == spec.default and type(default) is type(spec.default), spec.name
        assert not spec.read_only, spec.name
        if spec.range is not None:
            assert spec.range[0] <= spec.default <= spec.range[1], spec.name
    assert dict((s.name, s) for s in OPTION_SPECS)['pose_method'].choices == POSE_METHODS
    assert tracker_options({s.name: s.default for s in OPTION_SPECS}, CRS) == defaults


@pytest.mark.parametrize('values, message', [
    ({'min_area_px': -1.0}, r'min_area_px: must lie in \[0, 1e\+07\], got -1.0'),
    ({'max_axis_ratio': 0.5}, r'max_axis_ratio: must lie in \[1, .*\], got 0.5'),
    ({'edge_px': 2.5}, 'edge_px: expected an integer'),
    ({'block_size': 10}, 'block_size: expected an odd integer'),
    ({'pose_method': 'dlt'}, 'pose_method: expected one of auto'),
    ({'correct_perspective_bias': 1}, 'correct_perspective_bias: expected true or false'),
    ({'min_contrast': float('nan')}, 'min_contrast: expected a number, got nan'),
])
def test_a_bad_value_is_refused_with_its_reason(values, message):
    with pytest.raises(ConfigError, match=message):
        tracker_options(values, CRS)


def test_a_min_area_above_the_small_dots_rejects_them_as_small():
    rendered = render_target(FIREFLY, CRS, T, RenderOptions(noise_sigma=3.0, seed=3))
    assert DotTracker(CRS, FIREFLY).process(rendered.image).status == 'ok'
    # the dots cover about 600, 880, 1200 and 1570 px² at 0.2 m: 1000 leaves the two larger ones
    areas = np.pi * (CRS.dot_diameters * FIREFLY.fx / 0.2 / 2) ** 2
    assert areas[1] < 1000.0 < areas[2]
    options = tracker_options({'min_area_px': 1000.0}, CRS)
    result = DotTracker(CRS, FIREFLY, min_area_px=options.min_area_px).process(rendered.image)
    assert result.status == 'lost' and 'found 2 dot-like blobs' in result.reason
    small = [(u, v) for u, v, tag in result.rejected if tag == 'small']
    for centre in rendered.centres_px[:2]:
        assert min(np.hypot(u - centre[0], v - centre[1]) for u, v in small) < 1.5


def test_options_set_on_a_tracker_take_effect_and_are_validated_against_the_target():
    rendered = render_target(FIREFLY, CRS, T, RenderOptions(noise_sigma=3.0, seed=4))
    tracker = DotTracker(CRS, FIREFLY)
    tracker.set_options(tracker_options({'min_area_px': 1000.0}, CRS))
    assert tracker.process(rendered.image).status == 'lost'
    tracker.set_options(tracker_options({}, CRS))
    assert tracker.process(rendered.image).status == 'ok'
    cube = type(CRS)(CRS.points + np.array([[0, 0, 0.0], [0, 0, 0.01], [0, 0, 0], [0, 0, 0]]),
                     CRS.dot_diameters, CRS.polarity)
    with pytest.raises(ConfigError, match='ippe needs a coplanar target'):
        tracker_options({'pose_method': 'ippe'}, cube)
