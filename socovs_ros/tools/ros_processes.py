"""The loop's nodes as processes on a private ROS_DOMAIN_ID (leased with a lock file).

    with NodeProcesses(config_dir() / 'mock_demo.yaml', loop_parameters(...)) as processes: ...

Each node is its console script (what `ros2 run socovs_ros <node>` runs) with `--ros-args
--params-file <file> -p <node>:<name>:=...`, in its own process group, logging to <log_dir>/<node>.log.
With a `keystore` (socovs-keystore), each runs with security enforced as enclave /socovs/<node>.
The lease keeps two socovs_ros users of this machine (socovs-demo, the tests, the benchmarks) off
each other's domain. Imports no ROS module: the launch file and the tests use it without rclpy.
"""
import fcntl
import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional

from socovs_ros.tools.security_policy import enclave_path

#: The four nodes of the loop, by console script (= node name): the watchdog starts before the controller.
NODES = ('mock_camera_robot', 'feature_tracker', 'command_watchdog', 'visual_servo_controller')
CONTROLLER = 'visual_servo_controller'
WATCHDOG = 'command_watchdog'
_domain_counter = itertools.count()
#: Lock files that keep two socovs_ros processes of this machine off the same ROS_DOMAIN_ID.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'socovs_ros_domains'
_leases: Dict[int, int] = {}       # domain id -> open, locked file descriptor


def private_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..101 that no other socovs_ros user on this machine holds.

    The id is leased with a lock file until `release_domain_id` (or the end of the process).
    """
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() * 7 + next(_domain_counter) * 13
    for k in range(101):
        domain = 1 + (start + k) % 101
        if domain in _leases:
            continue
        fd = os.open(DOMAIN_LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _leases[domain] = fd
        return domain
    raise RuntimeError('every ROS_DOMAIN_ID in 1..101 is leased by a socovs_ros process')


def release_domain_id(domain: int) -> None:
    fd = _leases.pop(domain, None)
    if fd is not None:
        os.close(fd)


def ros_environment(domain_id: int) -> Dict[str, str]:
    """The environment of a process on `domain_id`, discovery limited to this machine."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; the discovery range replaces it
    return env


def secure_environment(keystore: Path) -> Dict[str, str]:
    """The environment in which rcl uses the keystore's enclaves and refuses to run without one."""
    return {'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Enforce',
            'ROS_SECURITY_KEYSTORE': str(Path(keystore).resolve())}


def ros_arg(value) -> str:
    """A parameter value as `-p name:=value` text (YAML): floats keep a decimal point."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(ros_arg(v) for v in value) + ']'
    return str(value) if value != '' else "''"


def executable(name: str) -> str:
    """The console script next to this Python (the .venv), else on PATH."""
    candidate = Path(sys.executable).parent / name
    found = str(candidate) if candidate.exists() else shutil.which(name)
    if found is None:
        raise FileNotFoundError(f'{name}: console script not found (pip install -e . in the venv)')
    return found


class NodeProcesses:
    """The loop's nodes as processes on one private domain; a context manager that always stops them.

    `parameters[node]` are `-p` overrides for that node (on top of `params_file`). Each process runs in
    its own process group and logs to <log_dir>/<node>.log. With `keystore`, security is enforced and
    each node is enclave /socovs/<node> of it.
    """

    def __init__(self, params_file: Path, parameters: Dict[str, dict], domain_id: Optional[int] = None,
                 log_dir: Optional[Path] = None, nodes=NODES, keystore: Optional[Path] = None):
        self.params_file = Path(params_file)
        self.parameters = parameters
        self.owns_domain = domain_id is None
        self.domain_id = private_domain_id() if domain_id is None else domain_id
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix='socovs_ros_'))
        self.nodes = tuple(nodes)
        self.processes: Dict[str, subprocess.Popen] = {}
        self.keystore = keystore

    def command(self, node: str) -> List[str]:
        args = [executable(node), '--ros-args', '--params-file', str(self.params_file)]
        if self.keystore is not None:
            args += ['--enclave', enclave_path(node)]
        for name, value in self.parameters.get(node, {}).items():
            args += ['-p', f'{node}:{name}:={ros_arg(value)}']  # node-specific: wins over the file
        return args

    def start(self, node: Optional[str] = None) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in (node,) if node else self.nodes:
            log = open(self.log_dir / f'{name}.log', 'w')
            self.processes[name] = subprocess.Popen(self.command(name), env=self.environment(),
                                                    stdout=log, stderr=subprocess.STDOUT,
                                                    start_new_session=True)
            log.close()

    def environment(self) -> Dict[str, str]:
        secure = {} if self.keystore is None else secure_environment(self.keystore)
        return {**ros_environment(self.domain_id), **secure}

    def dead(self) -> Dict[str, int]:
        """Processes that exited: name -> return code."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def log_tail(self, node: str, lines: int = 5) -> str:
        path = self.log_dir / f'{node}.log'
        text = path.read_text(errors='replace').strip().splitlines() if path.exists() else []
        return ' | '.join(text[-lines:])

    def stop(self, node: Optional[str] = None, timeout: float = 5.0) -> None:
        """SIGINT each process group, then SIGKILL what is still alive after `timeout`.

        Stopping them all also gives back the domain id leased at construction.
        """
        names = [node] if node else list(self.processes)
        stop_processes([self.processes[name] for name in names], timeout)
        if node is None and self.owns_domain:
            release_domain_id(self.domain_id)

    def __enter__(self) -> 'NodeProcesses':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def stop_processes(processes: List[subprocess.Popen], timeout: float = 5.0) -> None:
    """SIGINT each process's group (started with start_new_session), SIGKILL what is alive after
    `timeout`; returns once all have exited."""
    for process in processes:
        _signal_group(process, signal.SIGINT)
    deadline = time.monotonic() + timeout
    for process in processes:
        try:
            process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal_group(process, signal.SIGKILL)
            process.wait()


def _signal_group(process: subprocess.Popen, sig) -> None:
    if process.poll() is None:
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass
