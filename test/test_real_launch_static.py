"""launch/socovs_real.launch.py and the ros2_control files, checked without launch_ros nor ros2_control.

The launch file is run against stand-ins of launch and launch_ros that record what it asks for, so the
parameters each node would get (files merged per node, the hand-eye file, the namespace) are checked
as values, not only as text.
"""
import importlib.util
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.core.robot import RobotModel
from socovs_ros.tools.calibrate_cli import hand_eye_yaml
from socovs_ros.vision.hand_eye import HandEyeResult
from test_launch_static import console_scripts

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'socovs_real.launch.py'
URDF = ROOT / 'config' / 'robots' / 'crs_a255.urdf'
CONTROLLERS = ROOT / 'config' / 'ros2_control' / 'crs_a255_controllers.yaml'
LIMITS = ROOT / 'config' / 'ros2_control' / 'crs_a255_joint_limits.yaml'
CHAIN = ['waist', 'shoulder', 'elbow', 'wrist_pitch', 'tool_roll']


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Configuration(_Recorded):
    def perform(self, context):
        return context[self.args[0]]


@pytest.fixture(scope='module')
def launch_module():
    """The launch file imported with recording stand-ins for launch and launch_ros."""
    fakes = {'launch': types.ModuleType('launch'), 'launch.actions': types.ModuleType('launch.actions'),
             'launch.substitutions': types.ModuleType('launch.substitutions'),
             'launch_ros': types.ModuleType('launch_ros'),
             'launch_ros.actions': types.ModuleType('launch_ros.actions')}
    fakes['launch'].LaunchDescription = _Recorded
    fakes['launch.actions'].DeclareLaunchArgument = _Recorded
    fakes['launch.actions'].OpaqueFunction = _Recorded
    fakes['launch.substitutions'].LaunchConfiguration = _Configuration
    fakes['launch_ros.actions'].Node = _Recorded
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    spec = importlib.util.spec_from_file_location('socovs_real_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    yield module
    for name, old in saved.items():
        if old is None:
            sys.modules.pop(name)
        else:
            sys.modules[name] = old


def launched(module, **arguments):
    """{executable: Node kwargs} of the launch with the defaults and these arguments."""
    description = module.generate_launch_description()
    declared = [a for a in description.args[0] if 'default_value' in a.kwargs]
    context = {a.args[0]: a.kwargs['default_value'] for a in declared}
    context.update(arguments)
    opaque = [a for a in description.args[0] if 'function' in a.kwargs][0]
    return {n.kwargs['executable']: n.kwargs for n in opaque.kwargs['function'](context)}


def test_the_launch_declares_the_bring_up_arguments(launch_module):
    actions = launch_module.generate_launch_description().args[0]
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions if 'default_value' in a.kwargs}
    for name in ('namespace', 'use_sim_time', 'image_topic', 'camera_info_topic', 'params_file',
                 'hand_eye_file', 'target_file', 'start_enabled'):
        assert name in declared
    assert declared['start_enabled'] == 'false' and declared['use_sim_time'] == 'false'
    assert (ROOT / 'config' / 'targets' / f'{declared["target_file"]}.yaml').is_file()


def test_the_chain_of_nodes_with_the_watchdog_between_controller_and_arm(launch_module):
    nodes = launched(launch_module)
    ours = {name for name, kw in nodes.items() if kw['package'] == 'socovs_ros'}
    assert ours == {'feature_tracker', 'visual_servo_controller', 'command_watchdog'}
    assert ours <= console_scripts()
    assert {'robot_state_publisher', 'ros2_control_node', 'spawner'} <= set(nodes)
    # the controller's joint velocities go to the watchdog's input, not to the arm's controller
    controller, watchdog = nodes['visual_servo_controller'], nodes['command_watchdog']
    assert f"{controller['parameters'][0]['joint_controller']}/commands" == \
        watchdog['parameters'][0]['joint_input'] == 'visual_servo_controller/commands'
    assert watchdog['parameters'][0]['space'] == 'joint'
    assert watchdog['parameters'][0]['joint_controller'] == 'forward_velocity_controller'   # the arm
    assert ('camera/image_raw', '/camera/image_raw') in nodes['feature_tracker']['remappings']
    assert nodes['spawner']['arguments'][:2] == ['joint_state_broadcaster', 'forward_velocity_controller']


def test_parameters_merge_the_files_per_node_in_any_namespace(launch_module, tmp_path):
    X = transform_from_xyz_rpy_deg([0.001, -0.002, 0.051], [0.5, -0.3, 90.0])
    result = HandEyeResult(X, np.eye(4), 'tsai', np.zeros(3), np.zeros(3), np.ones(3, bool))
    hand_eye = tmp_path / 'hand_eye.yaml'
    hand_eye.write_text(hand_eye_yaml(result, 'test', 'tool0'))
    for ns in ('', '/robot1'):
        nodes = launched(launch_module, namespace=ns, hand_eye_file=str(hand_eye), use_sim_time='true',
                         target_file='my_target', image_topic='/cam/image')
        params = nodes['visual_servo_controller']['parameters'][0]
        assert params['hand_eye'] == pytest.approx([0.001, -0.002, 0.051, 0.5, -0.3, 90.0], abs=1e-4)
        assert params['space'] == 'joint' and params['rate_hz'] == 30.0 and params['start_enabled'] is False
        assert params['target_file'] == 'my_target' and params['use_sim_time'] is True
        tracker = nodes['feature_tracker']['parameters'][0]
        assert tracker['max_image_age'] == 0.2 and tracker['use_sim_time'] is True
        assert ('camera/image_raw', '/cam/image') in nodes['feature_tracker']['remappings']
        assert all(kw['namespace'] == ns for kw in nodes.values())


def test_the_hardware_plugin_replaces_the_fake_hardware(launch_module):
    urdf = launched(launch_module, hardware_plugin='crs_driver/A255System')['robot_state_publisher']
    description = urdf['parameters'][0]['robot_description']
    assert '<plugin>crs_driver/A255System</plugin>' in description
    assert launch_module.MOCK_PLUGIN not in description
    assert URDF.read_text().count(launch_module.MOCK_PLUGIN) == 1
    assert 'ros2_control_node' not in launched(launch_module, ros2_control='false')
    arm_only = launched(launch_module, servo='false')        # socovs-calibrate online drives the arm
    assert set(arm_only) == {'robot_state_publisher', 'ros2_control_node', 'spawner'}
    assert launched(launch_module, debug_image='true')['feature_tracker']['parameters'][0]['debug_image']


def test_the_urdf_ros2_control_section_matches_the_chain():
    root = ET.parse(URDF).getroot()
    model = RobotModel.from_urdf(str(URDF), 'base_link', 'tool0')     # still parses, the same chain
    assert list(model.joint_names) == CHAIN
    section = root.find('ros2_control')
    assert section.get('type') == 'system'
    joints = section.findall('joint')
    assert [j.get('name') for j in joints] == CHAIN
    limits = {j.get('name'): j.find('limit') for j in root.findall('joint')}
    for joint in joints:
        limit = limits[joint.get('name')]
        command = joint.findall('command_interface')
        assert [c.get('name') for c in command] == ['velocity']
        bounds = {p.get('name'): float(p.text) for p in command[0].findall('param')}
        assert bounds == {'min': -float(limit.get('velocity')), 'max': float(limit.get('velocity'))}
        assert [s.get('name') for s in joint.findall('state_interface')] == ['position', 'velocity']
        initial = float(joint.find('state_interface/param').text)
        assert float(limit.get('lower')) < initial < float(limit.get('upper'))


def test_controllers_and_joint_limits_follow_the_urdf():
    controllers = yaml.safe_load(CONTROLLERS.read_text())
    manager = controllers['/**/controller_manager']['ros__parameters']
    assert manager['forward_velocity_controller']['type'] == \
        'velocity_controllers/JointGroupVelocityController'
    assert manager['joint_state_broadcaster']['type'] == 'joint_state_broadcaster/JointStateBroadcaster'
    assert controllers['/**/forward_velocity_controller']['ros__parameters']['joints'] == CHAIN
    assert controllers['/**/joint_state_broadcaster']['ros__parameters']['joints'] == CHAIN
    limits = yaml.safe_load(LIMITS.read_text())['joint_limits']
    urdf = {j.get('name'): j.find('limit') for j in ET.parse(URDF).getroot().findall('joint')}
    assert list(limits) == CHAIN
    for name, entry in limits.items():
        assert entry['min_position'] == float(urdf[name].get('lower'))
        assert entry['max_position'] == float(urdf[name].get('upper'))
        assert entry['max_velocity'] == float(urdf[name].get('velocity'))
        assert entry['max_effort'] == float(urdf[name].get('effort'))
