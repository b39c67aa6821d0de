"""The ROS test harness, and the `ros` marker.

Every test in a file test_ros_*.py or test_nodes_*.py, and every test using one of the fixtures below,
is marked `ros`: it starts rclpy or the nodes as processes (slow, and timing-sensitive under load).
`pytest -m "not ros"` runs the fast tests alone, `pytest -m ros` only these (markers: pytest.ini).

Fixtures:
- `ros_contexts`: `ros_contexts()` gives an rclpy Context on a newly leased domain (the in-process node
  tests: test_nodes_*.py); shut down and released after the test.
- `ros_domain`: a ROS_DOMAIN_ID leased for the test (ros_processes.private_domain_id: the lock files
  socovs-demo and the benchmarks use too), with this process's environment set for it; released after.
- `recorder`: a LoopRecorder (in-process rclpy node recording the loop's topics, calling its services)
  on `ros_domain`.
- `loop`: `loop(case, method, extra, ...)` starts the four nodes (controller -> command_watchdog -> mock) as
  processes with a recorder on a private domain (`Loop`); every loop started is stopped after the test.
"""
import pytest
import rclpy

from socovs_ros.core.metrics import trajectory_metrics
from socovs_ros.core.scenario import load_scenario
from socovs_ros.nodes.runtime import config_dir, resolve_case
from socovs_ros.tools.loop_parameters import loop_parameters
from socovs_ros.tools.loop_recorder import LoopRecorder, build_trajectory, run_loop
from socovs_ros.tools.ros_processes import (NodeProcesses, private_domain_id, release_domain_id,
                                            ros_environment)

ROS_FILES = ('test_ros_', 'test_nodes_')
ROS_FIXTURES = {'ros_domain', 'ros_contexts', 'recorder', 'loop'}
#: τ = 1 s instead of the parameters file's: each run of the loop takes about 10 s
#: Twice the demo's speed (τ = 2 s): twice its velocity limits too, so that SOCO's λ stays feasible.
FAST = {'convergence_time_constant': 1.0, 'linear_velocity_limit': 3.0, 'angular_velocity_limit': 4.0}
SERVO_TIMEOUT_S = 30.0


@pytest.hookimpl(tryfirst=True)   # before -m deselects
def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.name.startswith(ROS_FILES) or ROS_FIXTURES.intersection(item.fixturenames):
            item.add_marker(pytest.mark.ros)


@pytest.fixture
def ros_domain(monkeypatch):
    domain = private_domain_id()
    for key, value in ros_environment(domain).items():
        monkeypatch.setenv(key, value)
    yield domain
    release_domain_id(domain)


@pytest.fixture
def ros_contexts(monkeypatch):
    """make() -> an rclpy Context initialised on a newly leased ROS_DOMAIN_ID (several in one test give
    separate graphs: two controllers side by side); each is shut down and its domain released after."""
    made = []

    def make():
        domain = private_domain_id()
        for key, value in ros_environment(domain).items():
            monkeypatch.setenv(key, value)
        context = rclpy.Context()
        made.append((context, domain))
        rclpy.init(context=context, domain_id=domain)
        return context
    yield make
    for context, domain in made:
        rclpy.try_shutdown(context=context)
        release_domain_id(domain)


@pytest.fixture
def recorder(ros_domain):
    made = LoopRecorder(ros_domain)
    yield made
    made.close()


class Loop:
    """The four nodes on a private domain; `fast`: τ = 1 s (FAST) instead of the parameters file's."""

    def __init__(self, case, method, extra=None, params_file='mock_demo.yaml', mock=None, tracker=None,
                 log_dir=None, fast=True):
        self.path = resolve_case(case)
        self.scenario = load_scenario(self.path)
        speed = FAST if fast else {}
        parameters = loop_parameters(self.path, self.scenario, method, {**speed, **(extra or {})},
                                     scenario_controller=params_file == 'mock_demo.yaml')
        parameters['mock_camera_robot'].update(mock or {})
        parameters['feature_tracker'].update(tracker or {})
        self.processes = NodeProcesses(config_dir() / params_file, parameters, log_dir=log_dir)
        self.recorder = LoopRecorder(self.processes.domain_id)
        self.processes.start()

    def wait_for_data(self):
        rec = self.recorder
        ok = rec.spin_until(rec.ready, 30.0)
        assert ok, {n: self.processes.log_tail(n) for n in self.processes.nodes}

    def servo(self, timeout=SERVO_TIMEOUT_S):
        status, reason, _ = run_loop(self.recorder, self.processes, timeout)
        return status, reason

    def trajectory(self):
        """The true camera poses from enabling on, as a Trajectory."""
        return build_trajectory(self.recorder, self.scenario, self.recorder.enabled_at)

    def metrics(self):
        return trajectory_metrics(self.trajectory())

    def close(self):
        self.processes.stop()
        self.recorder.close()


@pytest.fixture
def loop(tmp_path):
    made = []

    def make(*args, **kwargs):
        made.append(Loop(*args, log_dir=tmp_path / f'logs{len(made)}', **kwargs))
        return made[-1]
    yield make
    for running in made:
        running.close()
