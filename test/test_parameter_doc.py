"""docs/parameters.md is what the schema generates (one place for every parameter), and the shipped
parameters files pass it."""
from pathlib import Path

import pytest
import yaml

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.schema import TABLES, check_known, check_parameters
from socovs_ros.tools import parameter_doc

ROOT = Path(__file__).resolve().parents[1]


def test_the_parameter_reference_is_current():
    assert parameter_doc.DOC.read_text() == parameter_doc.markdown(), \
        'docs/parameters.md is stale: run python -m socovs_ros.tools.parameter_doc'


def test_every_key_is_declared_once_with_a_description_and_a_finite_range():
    for node, specs in TABLES.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), node
        for s in specs:
            assert len(s.description) > 10, (node, s.name)
            if s.range is not None:
                assert s.range[0] < s.range[1] < float('inf'), (node, s.name)


def test_every_shipped_parameters_file_passes_the_schema():
    # the files `make demo`, the launch files and docs/real_robot.md start the nodes with: every key
    # declared by the node it reaches, every value of its type and inside its range
    for path in (ROOT / 'config' / 'mock_demo.yaml', ROOT / 'config' / 'crs_a255.yaml'):
        for section, body in yaml.safe_load(path.read_text()).items():
            values = body['ros__parameters']
            if section == '/**':    # shared: each node checks the keys it declares
                for node, specs in TABLES.items():
                    names = {s.name for s in specs}
                    check_parameters(node, {k: v for k, v in values.items() if k in names})
                check_known(values, ())
            else:
                check_parameters(section.strip('/').split('/')[-1], values)


@pytest.mark.parametrize('values, message', [
    ({'rate_hz': 0.0}, r'rate_hz: must lie in \[0.1, 1000\]'),
    ({'rate_hz': 'fast'}, 'rate_hz: expected a number'),
    ({'method': 'magic'}, 'method: expected one of soco, ibvs, pbvs'),
    ({'axis_mask': [1, 1, 1, 1, 1, 1]}, 'axis_mask: expected a list of booleans'),
    ({'image_bounds': [0, 0, 'x', 1]}, 'image_bounds: expected a list of numbers'),
    ({'lamda': 0.9}, "unknown parameter 'lamda'; did you mean 'lambda'")])
def test_a_value_outside_the_schema_is_refused_with_its_reason(values, message):
    with pytest.raises(ConfigError, match=message):
        check_parameters('visual_servo_controller', values)
    assert check_parameters('visual_servo_controller', {'rate_hz': 30, 'lambda': 0.9}) == \
        {'rate_hz': 30.0, 'lambda': 0.9}
