"""Scenario files: the shipped cases load, overrides apply, malformed files give one line naming the field."""
import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, points_in_frame
from socovs_ros.core.scenario import load_scenario

CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'
CASE_NAMES = ('case1_general', 'case2_rot90_border', 'case3_rot180', 'case4_rot180_border',
              'case5_ibvs_local_minimum', 'case6_noncoplanar', 'case7_noisy_miscalibrated',
              'case8_noisy_translation', 'exp1_translation', 'exp2_pitch', 'exp3_rot60')

VALID = {
    'name': 'unit',
    'camera': {'width': 512, 'height': 512, 'fx': 1000.0, 'fy': 1000.0, 'cx': 256.0, 'cy': 256.0},
    'target_points': [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]],
    'desired_pose': {'xyz': [0.0, 0.0, -1.5], 'rpy_deg': [0.0, 0.0, 0.0]},
    'initial_pose': {'xyz': [0.1, 0.0, -2.0], 'rpy_deg': [0.0, 0.0, 30.0]},
    'controller': {'method': 'soco', 'rate_hz': 10.0, 'lambda': 0.99, 'alpha': -1.0, 'gain': 0.125},
}


def write(tmp_path, data) -> Path:
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def modified(change) -> dict:
    data = copy.deepcopy(VALID)
    change(data)
    return data


@pytest.mark.parametrize('name', CASE_NAMES)
def test_every_shipped_case_loads_with_the_paper_settings(name):
    s = load_scenario(CASES / f'{name}.yaml')
    assert s.name == name
    assert s.controller.method == 'soco' and s.controller.alpha is None
    if name.startswith('exp'):
        assert (s.camera.width, s.camera.height, s.camera.fx, s.camera.fy) == (640, 480, 1395.92, 1397.88)
        assert s.controller.error_reduction_rate == 0.975 and s.controller.gain == 0.075
        assert np.allclose(np.abs(s.target_points[:, :2]), 0.015)
        assert len(s.target['dot_diameters']) == 4
    else:
        assert (s.camera.width, s.camera.fx, s.camera.cx, s.camera.cy) == (512, 1000.0, 256.0, 256.0)
        assert s.dt == 0.1 and s.controller.error_reduction_rate == 0.99
        assert s.target['dot_diameter'] > 0
    assert s.controller.dt == s.dt
    has_bounds = name in ('case2_rot90_border', 'case4_rot180_border')
    assert (s.image_bounds == (10.0, 10.0, 500.0, 500.0)) if has_bounds else s.image_bounds is None
    assert s.controller.image_bounds == s.image_bounds


def test_case7_believes_the_papers_miscalibrated_intrinsics_and_noise():
    s = load_scenario(CASES / 'case7_noisy_miscalibrated.yaml')
    belief = s.controller_camera
    assert (belief.fx, belief.fy, belief.cx, belief.cy) == (850.0, 1150.0, 230.0, 276.0)
    assert (s.camera.fx, s.camera.cx) == (1000.0, 256.0)
    assert s.noise_px == 2.0


def test_experimental_initial_pose_is_expressed_in_the_desired_camera_frame():
    s = load_scenario(CASES / 'exp3_rot60.yaml')
    relative = invert_transform(s.desired_pose) @ s.initial_pose
    np.testing.assert_allclose(relative[:3, 3], [0.010, 0.010, -0.060], atol=1e-12)
    angle = np.degrees(np.arctan2(relative[1, 0], relative[0, 0]))
    assert angle == pytest.approx(60.0)
    # the camera looks down at the target: its optical axis points along -z of the target frame
    assert s.desired_pose[2, 2] < -0.99
    assert np.all(points_in_frame(s.initial_pose, s.target_points)[:, 2] > 0.2)


def test_overrides_use_yaml_scalars_and_reach_the_controller(tmp_path):
    path = write(tmp_path, VALID)
    s = load_scenario(path, ['controller.lambda=0.95', 'controller.alpha=10', 'noise_px=1e-1',
                             'controller.linear_velocity_limit=0.5',
                             'controller.axis_mask=[true,true,true,false,false,true]',
                             'controller.image_bounds=[10, 10, 500, 500]'])
    assert s.controller.error_reduction_rate == 0.95 and s.controller.alpha == 10.0
    assert s.noise_px == pytest.approx(0.1)
    assert s.controller.linear_velocity_limit == 0.5 and s.controller.angular_velocity_limit is None
    assert s.controller.axis_mask == (True, True, True, False, False, True)
    assert s.controller.image_bounds == (10.0, 10.0, 500.0, 500.0)


def test_defaults_and_initial_pose_in_desired(tmp_path):
    data = modified(lambda d: (d.pop('initial_pose'), d.pop('name'), d.update(
        initial_pose_in_desired={'xyz': [0.0, 0.0, -0.5], 'rpy_deg': [0.0, 0.0, 0.0]})))
    s = load_scenario(write(tmp_path, data))
    assert s.name == 'scenario'  # the file stem
    np.testing.assert_allclose(s.initial_pose[:3, 3], [0.0, 0.0, -2.0])
    assert (s.max_steps, s.noise_px, s.seed, s.controller_camera) == (3000, 0.0, 0, s.camera)


MALFORMED = [
    ('missing camera', lambda d: d.pop('camera'), 'camera: missing'),
    ('missing camera key', lambda d: d['camera'].pop('fy'), 'camera.fy: missing'),
    ('mistyped camera', lambda d: d['camera'].update(fx='big'), 'camera.fx'),
    ('missing desired pose', lambda d: d.pop('desired_pose'), 'desired_pose: missing'),
    ('no initial pose', lambda d: d.pop('initial_pose'), 'initial_pose'),
    ('two initial poses', lambda d: d.update(initial_pose_in_desired=d['initial_pose']), 'initial_pose'),
    ('short xyz', lambda d: d['initial_pose'].update(xyz=[0.0, 0.0]), 'initial_pose.xyz'),
    ('missing rpy', lambda d: d['desired_pose'].pop('rpy_deg'), 'desired_pose.rpy_deg: missing'),
    ('lambda above 1', lambda d: d['controller'].update({'lambda': 1.2}), 'controller.lambda'),
    ('lambda zero', lambda d: d['controller'].update({'lambda': 0.0}), 'controller.lambda'),
    ('lambda text', lambda d: d['controller'].update({'lambda': 'fast'}), 'controller.lambda'),
    ('negative alpha', lambda d: d['controller'].update(alpha=-2.0), 'controller.alpha'),
    ('unknown method', lambda d: d['controller'].update(method='magic'), 'controller.method'),
    ('bad axis mask', lambda d: d['controller'].update(axis_mask=[1, 1, 1]), 'controller.axis_mask'),
    ('bad depth mode', lambda d: d['controller'].update(depth_mode='deep'), 'controller.depth_mode'),
    ('two points', lambda d: d.update(target_points=d['target_points'][:2]), 'target_points'),
    ('collinear points', lambda d: d.update(target_points=[[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]),
     'collinear'),
    ('bad point', lambda d: d['target_points'].__setitem__(1, [0.1, 'a', 0.0]), 'target_points[1]'),
    ('target behind the camera', lambda d: d['initial_pose'].update(xyz=[0.0, 0.0, 1.5]),
     'behind the camera'),
    ('target outside the image', lambda d: d['initial_pose'].update(xyz=[2.0, 0.0, -1.5]), 'outside'),
    ('unknown top-level key', lambda d: d.update(colour='red'), 'colour'),
    ('unknown controller key', lambda d: d['controller'].update(lamda=0.9), "did you mean 'lambda'"),
    ('a node-only parameter', lambda d: d['controller'].update(feature_timeout=0.3),
     'controller.feature_timeout: a node parameter that a scenario does not set'),
    ('old bounds format', lambda d: d.update(image_bounds={'min': [10, 10], 'max': [500, 500]}),
     'unknown key image_bounds'),
    ('unknown camera key', lambda d: d['camera'].update(skew=0.0), 'skew'),
    ('negative rate', lambda d: d['controller'].update(rate_hz=-10.0), 'controller.rate_hz'),
    ('fractional max_steps', lambda d: d.update(max_steps=10.5), 'max_steps'),
    ('negative noise', lambda d: d.update(noise_px=-1.0), 'noise_px'),
    ('inverted bounds', lambda d: d['controller'].update(image_bounds=[500, 10, 10, 500]),
     'controller.image_bounds'),
    ('bounds outside the image', lambda d: d['controller'].update(image_bounds=[10, 10, 600, 500]),
     'controller.image_bounds'),
    ('zero velocity limit', lambda d: d['controller'].update(linear_velocity_limit=0.0),
     'controller.linear_velocity_limit'),
    ('bad convergence', lambda d: d['controller'].update(converged_feature_px=0),
     'controller.converged_feature_px'),
    ('dot sizes per point', lambda d: d.update(target={'dot_diameters': [0.01, 0.02]}),
     'target.dot_diameters'),
    ('bad polarity', lambda d: d.update(target={'polarity': 'grey'}), 'target.polarity'),
    ('bad belief', lambda d: d.update(controller_camera={'fx': -5.0}), 'controller_camera'),
]


@pytest.mark.parametrize('label, change, field', MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_gives_one_line_naming_the_field(tmp_path, label, change, field):
    with pytest.raises(ConfigError) as info:
        load_scenario(write(tmp_path, modified(change)))
    message = str(info.value)
    assert field in message
    assert '\n' not in message


@pytest.mark.parametrize('text, field', [('camera: [1, 2\n', 'not valid YAML'), ('- 1\n- 2\n', 'mapping')])
def test_unparsable_file_gives_one_line(tmp_path, text, field):
    path = tmp_path / 'broken.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=field):
        load_scenario(path)


@pytest.mark.parametrize('override, field', [('controller.lambda', 'key=value'),
                                             ('controller.lambda.sub=1',
                                              'controller.lambda is not a mapping'),
                                             ('controller.lambda=1.5', 'controller.lambda')])
def test_bad_override_names_it(tmp_path, override, field):
    with pytest.raises(ConfigError, match=field):
        load_scenario(write(tmp_path, VALID), [override])


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match='cannot read'):
        load_scenario(tmp_path / 'nope.yaml')
