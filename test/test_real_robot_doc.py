"""docs/real_robot.md as a new user follows it: every command it gives names a console script of the
package, a launch file and arguments it declares, options its tool accepts, and files that exist."""
import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / 'docs' / 'real_robot.md').read_text()
COMMANDS = re.findall(r'`((?:socovs-|ros2 launch socovs_ros )[^`]+)`', DOC)


def console_scripts():
    setup = ast.parse((ROOT / 'setup.py').read_text())
    return {n.value.split('=')[0].strip() for n in ast.walk(setup)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and ' = socovs_ros.' in n.value}


def test_the_bring_up_is_numbered_and_names_each_step():
    steps = re.findall(r'^(\d+)\. \*\*([^*]+)\*\*', DOC, flags=re.M)
    assert [int(n) for n, _ in steps][:9] == list(range(1, 10))
    for words in ('Print the target', 'Calibrate the camera', 'ros2_control', 'Hand-eye', 'servo chain',
                  'Replaying a bag'):
        assert any(words in title for _, title in steps), words
    assert '`target_file`' in DOC and 'use_sim_time:=true' in DOC and '--clock' in DOC


def test_every_tool_command_uses_options_the_tool_has():
    scripts = console_scripts()
    tools = [c for c in COMMANDS if c.startswith('socovs-')]
    assert len(tools) >= 5
    for command in tools:
        words = command.split()
        assert words[0] in scripts, command
        subcommand = [w for w in words[1:2] if not w.startswith('-') and '/' not in w and '.' not in w]
        usage = subprocess.run([sys.executable, '-m', _module(words[0]), *subcommand, '--help'],
                               capture_output=True, text=True, timeout=60, cwd=ROOT).stdout
        for option in (w.split('=')[0] for w in words if w.startswith('--')):
            assert option in usage, f'{option} of `{command}`'


def _module(script: str) -> str:
    setup = (ROOT / 'setup.py').read_text()
    return re.search(rf"'{script} = ([\w.]+):main'", setup).group(1)


def test_every_launch_command_uses_declared_arguments():
    launches = [c for c in COMMANDS if c.startswith('ros2 launch') and c.split()[3].endswith('.launch.py')]
    assert launches
    for command in launches:
        name = command.split()[3]
        source = (ROOT / 'launch' / name).read_text()
        for argument in re.findall(r'(\w+):=', command):
            assert f"('{argument}'," in source, f'{argument} of `{command}`'


def test_every_config_path_exists():
    paths = set(re.findall(r'(config/[\w/.]+\.(?:yaml|urdf))', DOC))
    assert len(paths) >= 5
    for path in paths:
        assert (ROOT / path).is_file(), path
