"""launch/socovs_mock.launch.py run with stand-ins for launch/launch_ros (not in the PyPI wheels): the
parameter files it hands each node, used the way launch uses them, give the node the case's values."""
import importlib.util
import subprocess
import sys
import types
from pathlib import Path

import yaml

from socovs_ros.tools.loop_parameters import SHARED_WITH_WATCHDOG


ROOT = Path(__file__).resolve().parents[1]


def fake_launch_modules(monkeypatch):
    def record(kind):
        return lambda *args, **kwargs: (kind, args, kwargs)

    modules = {name: types.ModuleType(name) for name in
               ('launch', 'launch.actions', 'launch.substitutions', 'launch_ros', 'launch_ros.actions')}
    modules['launch'].LaunchDescription = lambda actions: actions
    modules['launch.actions'].DeclareLaunchArgument = record('argument')
    modules['launch.actions'].OpaqueFunction = record('opaque')
    modules['launch.actions'].SetEnvironmentVariable = record('environment')
    modules['launch_ros.actions'].Node = record('node')

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    modules['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)


def launched_nodes(monkeypatch, **arguments):
    fake_launch_modules(monkeypatch)
    launch_file = ROOT / 'launch' / 'socovs_mock.launch.py'
    spec = importlib.util.spec_from_file_location('socovs_mock_launch', launch_file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    actions = module.generate_launch_description()
    defaults = {a[1][0]: a[2]['default_value'] for a in actions if a[0] == 'argument'}
    opaque = next(a for a in actions if a[0] == 'opaque')
    return {kwargs['name']: kwargs for _, _, kwargs in opaque[2]['function']({**defaults, **arguments})}


def test_launch_hands_every_node_the_demo_file_then_its_case_section(monkeypatch):
    nodes = launched_nodes(monkeypatch, case='exp3_rot60', method='ibvs')
    assert set(nodes) == {'mock_camera_robot', 'feature_tracker', 'command_watchdog',
                          'visual_servo_controller'}
    for name, node in nodes.items():
        demo_file, case_file = node['parameters']
        assert Path(demo_file) == ROOT / 'config' / 'mock_demo.yaml'
        section = yaml.safe_load(Path(case_file).read_text())[name]['ros__parameters']
        if name != 'command_watchdog':
            assert section['scenario'].endswith('exp3_rot60.yaml')
    sections = yaml.safe_load(Path(nodes['visual_servo_controller']['parameters'][1]).read_text())
    controller = sections['visual_servo_controller']['ros__parameters']
    assert controller['method'] == 'ibvs'
    assert controller['start_enabled'] is True
    # the watchdog checks the commands against the rate and limits the controller plans with: the same
    # values, whichever file (and section, /** first) they come from
    for key in SHARED_WITH_WATCHDOG:
        assert effective(nodes, 'command_watchdog', key) == effective(nodes, 'visual_servo_controller', key)
    assert effective(nodes, 'command_watchdog', 'linear_velocity_limit') == 1.5


def effective(nodes, name, key):
    """A parameter's value as a node gets it from its parameter files (later files, own sections win)."""
    value = None
    for path in nodes[name]['parameters']:
        sections = yaml.safe_load(Path(path).read_text())
        for section in ('/**', name):
            value = sections.get(section, {}).get('ros__parameters', {}).get(key, value)
    return value


def test_the_case_file_wins_over_the_demo_file_in_a_running_node(monkeypatch, ros_domain, recorder):
    params = launched_nodes(monkeypatch, case='case3_rot180', method='pbvs',
                            start_enabled='false')['visual_servo_controller']['parameters']
    command = [str(Path(sys.executable).parent / 'visual_servo_controller'), '--ros-args']
    for path in params:     # what launch_ros passes for parameters=[file, file]
        command += ['--params-file', path]
    # the environment of ros_domain (ros_processes.ros_environment), set by the fixture
    node = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert recorder.spin_until(lambda: recorder.state() is not None, 30.0)
        values = recorder.statuses[-1][2]
        assert recorder.state() == 'disabled' and values['method'] == 'pbvs'   # mock_demo.yaml says soco
    finally:
        node.terminate()
        node.wait(10)
