"""`colcon build` and `colcon test` work on the package, it installs where `ros2 run` looks and only
the library (not bench/ nor test/); its LICENSE is the one package.xml names."""
import os
import pathlib
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
COLCON = shutil.which('colcon', path=str(pathlib.Path(sys.executable).parent)) or shutil.which('colcon')
NODES = ('feature_tracker', 'visual_servo_controller', 'mock_camera_robot', 'command_watchdog')


def colcon(args, workspace):
    command = [COLCON, '--log-base', str(workspace / 'log')] + args + [
        '--base-paths', str(ROOT), '--build-base', str(workspace / 'build'),
        '--install-base', str(workspace / 'install')]
    return subprocess.run(command, cwd=workspace, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONDONTWRITEBYTECODE='1'))


@pytest.mark.slow
@pytest.mark.skipif(COLCON is None, reason='colcon-common-extensions is installed by requirements.txt')
def test_colcon_build_and_test(tmp_path):
    build = colcon(['build'], tmp_path)
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = tmp_path / 'install' / 'socovs_ros'
    for node in NODES:
        assert (prefix / 'lib' / 'socovs_ros' / node).exists(), node
    share = prefix / 'share' / 'socovs_ros'
    assert (share / 'package.xml').exists()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'socovs_ros').exists()
    assert list((share / 'config').glob('*.yaml')), 'config files are installed'
    assert list((share / 'launch').glob('*.launch.py')), 'launch files are installed'
    site = next(prefix.glob('lib/python3*/site-packages'))
    installed = {p.name for p in site.iterdir() if p.is_dir() and (p / '__init__.py').exists()}
    assert installed == {'socovs_ros'}, installed        # not bench/ as a top-level package
    # colcon test runs the package's pytest suite; the quick static part keeps this check short
    tested = colcon(['test', '--pytest-args', 'test/test_static_layout.py', 'test/test_pose_algebra.py'],
                    tmp_path)
    assert tested.returncode == 0, tested.stdout + tested.stderr
    result = subprocess.run([COLCON, '--log-base', str(tmp_path / 'log'), 'test-result', '--test-result-base',
                             str(tmp_path / 'build')], capture_output=True, text=True)
    assert result.returncode == 0 and ' 0 failures' in result.stdout, result.stdout


def test_license_file_is_the_apache_2_0_text_that_package_xml_names():
    assert ElementTree.parse(ROOT / 'package.xml').getroot().findtext('license') == 'Apache-2.0'
    text = (ROOT / 'LICENSE').read_text()
    assert text.split()[:5] == ['Apache', 'License', 'Version', '2.0,', 'January']
    assert 'END OF TERMS AND CONDITIONS' in text and 'http://www.apache.org/licenses/LICENSE-2.0' in text
