"""The main() of every node: init, spin until Ctrl-C or shutdown, clean up; bad configuration exits 2."""
import sys
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException

from socovs_ros.core.errors import ConfigError


def config_dirs():
    """Where config/ may be: the source tree (pip install -e), the ament share of a colcon install."""
    dirs = [Path(__file__).resolve().parents[2] / 'config']
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('socovs_ros')) / 'config')
    except (ImportError, LookupError, OSError, ValueError):  # no ament index, or not installed there
        pass
    return dirs + [Path(sys.prefix) / 'share' / 'socovs_ros' / 'config']


def config_dir() -> Path:
    looked = []
    for candidate in config_dirs():
        if candidate.is_dir():
            return candidate
        looked.append(str(candidate))
    raise ConfigError(f'config directory not found (looked in {", ".join(looked)})')


def resolve_config_file(name_or_path: str, subdir: str, what: str) -> Path:
    """An existing path, or a name (with or without .yaml) in config/<subdir>."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    folder = config_dir() / subdir
    candidate = folder / (name_or_path if name_or_path.endswith('.yaml') else name_or_path + '.yaml')
    if candidate.is_file():
        return candidate
    known = ', '.join(sorted(p.stem for p in folder.glob('*.yaml')))
    raise ConfigError(f'{what} {name_or_path!r}: no such file or name in {folder} ({known})')


def resolve_case(name_or_path: str) -> Path:
    """A scenario file: an existing path, or a case name such as case1_general in config/cases."""
    return resolve_config_file(name_or_path, 'cases', 'scenario')


def run(node_class, args=None) -> int:
    """Spin one node; a ConfigError while building it is printed as one line and exits 2."""
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        rclpy.spin(node)
    except ConfigError as error:
        print(f'{node_class.NAME}: error: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise  # a real error; otherwise a callback raced the shutdown by SIGINT / SIGTERM
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
