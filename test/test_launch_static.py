"""launch/socovs_mock.launch.py, checked without launch_ros: it parses, names only real executables,
arguments and files, and builds its parameters with functions that exist."""
import ast
import importlib
import pathlib
import re

import yaml

from socovs_ros.core.servo import METHODS
from socovs_ros.core.schema import check_parameters

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'socovs_mock.launch.py'
TREE = ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))


def console_scripts():
    setup = ast.parse((ROOT / 'setup.py').read_text())
    entries = [n.value for n in ast.walk(setup) if isinstance(n, ast.Constant) and isinstance(n.value, str)
               and re.fullmatch(r'[\w-]+ = socovs_ros(\.\w+)+:main', n.value)]
    return {e.split('=')[0].strip() for e in entries}


def calls(name):
    return [n for n in ast.walk(TREE) if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == name]


def keyword(call, name):
    value = next(k.value for k in call.keywords if k.arg == name)
    assert isinstance(value, ast.Constant), f'{name} must be a literal in {ast.unparse(call)}'
    return value.value


def test_launch_file_defines_the_entry_point():
    functions = {n.name for n in TREE.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions


def test_every_node_is_a_console_script_of_this_package_named_like_in_the_params_file():
    scripts = console_scripts()
    node_sections = set(yaml.safe_load((ROOT / 'config' / 'mock_demo.yaml').read_text())) - {'/**'}
    nodes = calls('Node')
    assert len(nodes) == 4
    for node in nodes:
        assert keyword(node, 'package') == 'socovs_ros'
        assert keyword(node, 'executable') in scripts
        assert keyword(node, 'name') in node_sections


def test_launch_arguments_default_to_existing_cases_and_methods():
    defaults = {c.args[0].value: keyword(c, 'default_value') for c in calls('DeclareLaunchArgument')}
    assert (ROOT / 'config' / 'cases' / f'{defaults["case"]}.yaml').is_file()
    assert defaults['method'] in METHODS
    assert defaults['start_enabled'] in ('true', 'false')
    used = {c.args[0].value for c in calls('LaunchConfiguration')}
    assert used == set(defaults)
    # the arguments that set controller parameters pass its schema (names, types, choices)
    check_parameters('visual_servo_controller', {'method': defaults['method'],
                                                 'start_enabled': defaults['start_enabled'] == 'true'})


def test_named_files_and_imported_functions_exist():
    strings = [n.value for n in ast.walk(TREE) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
    for constant in strings:
        if re.fullmatch(r'[\w/]+\.yaml', constant):
            assert (ROOT / 'config' / constant).is_file(), constant
    for node in ast.walk(TREE):
        if isinstance(node, ast.ImportFrom) and node.module.startswith('socovs_ros'):
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), f'{node.module}.{alias.name}'
