"""The main() of every node: init, spin until Ctrl-C, SIGTERM, an exception or shutdown, stop the arm,
clean up; bad configuration exits 2.

A node that commands the arm has `stop_motion()` (publish one zero command); `run` calls it on every
exit path, before the context shuts down: after SIGINT / SIGTERM (our handlers, not rclpy's, which
would shut the context down first), after an exception in a callback, and from
`StoppingContext.shutdown()` when anything in the process shuts the node's context down.
"""
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, List, Optional

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from socovs_ros.core.errors import ConfigError

#: The spin loop returns to Python this often, so that a SIGINT / SIGTERM is seen within it (s).
SIGNAL_POLL_S = 0.1
#: How long the zero command on exit may wait for the reliable subscribers' acknowledgements (s).
ACK_TIMEOUT_S = 0.5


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


class StoppingContext(Context):
    """An rclpy Context that calls its `before_shutdown` callbacks (once) before it shuts down.

    rclpy's own `Context.on_shutdown` callbacks run after rcl_shutdown, when a publisher can no longer
    publish ("publisher's context is invalid"): too late to send the arm a zero command.
    """

    def __init__(self):
        super().__init__()
        self._before: List[Callable[[], None]] = []

    def before_shutdown(self, callback: Callable[[], None]) -> None:
        self._before.append(callback)

    def run_before_shutdown(self) -> None:
        callbacks, self._before = self._before, []
        for callback in callbacks:
            callback()

    def shutdown(self) -> None:
        self.run_before_shutdown()
        super().shutdown()

    def try_shutdown(self) -> None:
        if self.ok():
            self.run_before_shutdown()
        super().try_shutdown()


class StopSignals:
    """SIGINT and SIGTERM set `received` (the spin loop ends within SIGNAL_POLL_S) instead of rclpy's
    handlers, which would shut the context down before a zero command could be sent."""

    def __init__(self):
        self.received: Optional[int] = None
        self._previous = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum, frame) -> None:
        self.received = signum

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def stop_motion(node, timeout_s: float = ACK_TIMEOUT_S) -> None:
    """The node's zero command (a node commanding the arm has `stop_motion()`), acknowledged by the
    reliable subscribers within `timeout_s` (so that it is not lost when the process ends at once)."""
    if node is None or not hasattr(node, 'stop_motion') or not node.context.ok():
        return
    node.stop_motion()
    deadline = time.monotonic() + timeout_s
    for publisher in node.publishers:
        publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))


def run(node_class, args=None) -> int:
    """Spin one node until SIGINT, SIGTERM, an exception or a shutdown of its context; a node that
    commands the arm sends a zero command on each of these exits. Exit code 0, 2 for a ConfigError
    while building the node (one line), 1 for an exception in a callback (one line)."""
    context = StoppingContext()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    signals = StopSignals()
    try:
        return serve(node_class, context, lambda: signals.received is not None)
    finally:
        signals.restore()
        context.try_shutdown()


def serve(node_class, context: StoppingContext, stop_requested=lambda: False) -> int:
    """Build the node in `context` and spin it until `stop_requested()`, an exception or the end of the
    context; the node's zero command before it is destroyed (runs in any thread: the tests')."""
    node = executor = None
    try:
        node = node_class(context=context)
        context.before_shutdown(lambda: stop_motion(node))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while context.ok() and not stop_requested():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except ConfigError as error:
        print(f'{node_class.NAME}: error: {error}', file=sys.stderr)
        return 2
    except ExternalShutdownException:
        pass
    except Exception as error:      # a bug in a callback; one racing a shutdown is not one
        if context.ok():
            where = traceback.extract_tb(error.__traceback__)[-1]
            print(f'{node_class.NAME}: error: {type(error).__name__}: {error} (at {where.filename}:'
                  f'{where.lineno})', file=sys.stderr)
            return 1
    finally:
        context.run_before_shutdown()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
    return 0
