"""Dot targets: the shipped ones load, malformed ones fail with one line naming the field."""
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.core.errors import ConfigError
from socovs_ros.vision.target import DotTarget, load_target, target_from_mapping

CONFIG = Path(__file__).resolve().parents[1] / 'config'
SQUARE = [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]


def test_shipped_paper_target_matches_section_6():
    target = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
    np.testing.assert_allclose(target.points * 1000, [[15, 15, 0], [15, -15, 0], [-15, -15, 0], [-15, 15, 0]])
    assert target.distinct_sizes and target.planar and target.polarity == 'dark_on_light'
    across_px = np.outer([1395.92 / 0.25, 1395.92 / 0.15], target.dot_diameters)
    assert across_px.min() >= 20 and across_px.max() <= 61    # 20-60 px across at 0.15-0.25 m


def test_shipped_simulation_target():
    target = load_target(CONFIG / 'targets' / 'sim_square.yaml')
    np.testing.assert_allclose(target.points, SQUARE)
    assert target.distinct_sizes


def test_mapping_defaults_to_distinct_dots_and_accepts_one_diameter():
    default = target_from_mapping(SQUARE, None)
    assert default.distinct_sizes and np.all(np.diff(default.dot_diameters) > 0)
    assert default.dot_diameters.max() == pytest.approx(0.3 * 0.5)
    same = target_from_mapping(SQUARE, {'dot_diameter': 0.1, 'polarity': 'light_on_dark'})
    np.testing.assert_allclose(same.dot_diameters, 0.1)
    assert not same.distinct_sizes and same.polarity == 'light_on_dark'


def test_non_coplanar_dots_face_z():
    target = DotTarget([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0.05]], [0.02, 0.023, 0.026, 0.03])
    assert not target.planar
    np.testing.assert_allclose(target.normals, np.tile([0, 0, 1.0], (4, 1)))


@pytest.mark.parametrize('mapping, field', [
    ({'dot_diameters': [0.1, 0.1]}, 'dot_diameters'),
    ({'dot_diameters': [0.1, -0.1, 0.1, 0.1]}, 'dot_diameters'),
    ({'dot_diameter': 0.6}, 'overlap'),
    ({'dot_diameter': [0.1, 0.1]}, 'dot_diameter'),
    ({'dot_diameter': 0.1, 'dot_diameters': [0.1] * 4}, 'dot_diameter'),
    ({'polarity': 'white'}, 'polarity'),
    ({'size': 3}, 'size'),
    ({'dot_diameter': 'big'}, 'dot_diameter: expected one number'),
    ('round', 'expected a mapping'),
])
def test_bad_mappings_name_the_field(mapping, field):
    with pytest.raises(ConfigError, match=field) as error:
        target_from_mapping(SQUARE, mapping)
    assert '\n' not in str(error.value)


def test_too_few_or_bad_points():
    with pytest.raises(ConfigError, match='points'):
        target_from_mapping(SQUARE[:3], None)
    with pytest.raises(ConfigError, match='points'):
        target_from_mapping([[0, 0], [1, 0], [0, 1], [1, 1]], None)


@pytest.mark.parametrize('text, field', [
    ('points: [[0, 0, 0]]\ndot_diameter: 0.01\n', 'points'),
    ('dot_diameter: 0.01\n', 'points: missing'),
    ('points: [[0,0,0],[1,0,0],[0,1,0],[1,1,0]]\ndot_diameters: [0.1, 0.1]\n', 'dot_diameters'),
    ('points: [[0,0,0],[1,0,0],[0,1,0],[1,1,0]]\npolarity: grey\n', 'polarity'),
    ('points: [[0,0,0]\n', 'not valid YAML'),
    ('- 1\n- 2\n', 'expected a mapping'),
])
def test_malformed_target_files(tmp_path, text, field):
    path = tmp_path / 'target.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=field) as error:
        load_target(path)
    assert '\n' not in str(error.value) and 'target.yaml' in str(error.value)
    with pytest.raises(ConfigError, match='cannot read'):
        load_target(tmp_path / 'missing.yaml')
