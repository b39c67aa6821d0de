"""Static checks: the two-layer layout, flake8, package.xml and setup.py metadata."""
import ast
import pathlib
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'socovs_ros'


def imported_modules(path: pathlib.Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split('.')[0]


@pytest.mark.parametrize('layer, forbidden', [('core', {'rclpy', 'cv2'}), ('vision', {'rclpy'})])
def test_pure_layers_do_not_import_ros(layer, forbidden):
    offenders = {str(p.relative_to(ROOT)): sorted(set(imported_modules(p)) & forbidden)
                 for p in (PACKAGE / layer).glob('*.py')}
    assert {k: v for k, v in offenders.items() if v} == {}


SOURCES = [p for folder in ('socovs_ros', 'bench', 'launch') for p in sorted((ROOT / folder).rglob('*.py'))]
#: A module longer than this says why at its top, in a docstring line starting 'Size:'.
MODULE_LINES = 400


def test_no_function_over_60_lines():
    long = [f'{p.relative_to(ROOT)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)'
            for p in SOURCES for node in ast.walk(ast.parse(p.read_text()))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno >= 60]
    assert long == []


def test_a_long_module_says_why_at_its_top():
    unexplained = [str(p.relative_to(ROOT)) for p in SOURCES
                   if len(p.read_text().splitlines()) > MODULE_LINES
                   and 'Size:' not in (ast.get_docstring(ast.parse(p.read_text())) or '')]
    assert unexplained == []


def test_flake8_clean():
    result = subprocess.run([sys.executable, '-m', 'flake8', 'socovs_ros', 'test', 'bench', 'launch'],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_package_xml_format3_with_rosdep_keys():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.attrib['format'] == '3'
    assert root.findtext('name') == 'socovs_ros'
    depends = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'geometry_msgs', 'std_srvs', 'diagnostic_msgs',
            'python3-numpy', 'python3-scipy', 'python3-opencv'} <= depends
    assert root.find('export/build_type').text == 'ament_python'


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    text = (ROOT / 'setup.cfg').read_text()
    assert re.search(r'script_dir\s*=\s*\$base/lib/socovs_ros', text)
    assert re.search(r'install_scripts\s*=\s*\$base/lib/socovs_ros', text)
    assert (ROOT / 'resource' / 'socovs_ros').exists()


def test_every_console_script_points_at_a_main():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    scripts = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
               and re.fullmatch(r'[\w-]+ = socovs_ros(\.\w+)+:main', n.value)]
    assert len(scripts) >= 7
    for entry in scripts:
        module = entry.split('=')[1].strip().split(':')[0]
        source = ROOT / (module.replace('.', '/') + '.py')
        assert source.exists(), entry
        assert 'def main(' in source.read_text(), entry
