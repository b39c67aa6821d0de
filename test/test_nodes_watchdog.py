"""command_watchdog in-process (runtime.serve in a thread, as runtime.run spins it) and as a process.

Its neighbours are stand-ins on the same domain, in a context of their own: a controller publishing
commands and its ~/status heartbeat, and the arm recording what the watchdog sends. Each exit path of
runtime (an exception in a callback, a shutdown of the context, SIGINT, SIGTERM) must leave an exactly
zero command as the last the arm received, after a moving one.
"""
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from socovs_ros.core.robot import RobotModel
from socovs_ros.nodes.command_watchdog import COMMAND_QOS, CommandWatchdogNode
from socovs_ros.nodes.conversions import RECORD_QOS, diagnostic_values, seconds_to_stamp
from socovs_ros.nodes.runtime import StoppingContext, serve

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / 'config' / 'robots' / 'crs_a255.urdf'
SPEED = RobotModel.from_urdf(str(URDF), 'base_link', 'tool0').velocity     # rad/s, the model's order
JOINT = {'space': 'joint', 'robot_description_file': str(URDF), 'rate_hz': 30.0}
CAMERA = {'space': 'camera', 'rate_hz': 30.0, 'linear_velocity_limit': 0.1, 'angular_velocity_limit': 0.5}
MOVING = (0.5 * SPEED).tolist()


class Neighbours:
    """The controller and the arm around the watchdog, on their own executor."""

    def __init__(self, context, space: str):
        self.node = rclpy.create_node('neighbours', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.space = space
        self.arm, self.statuses, self.diagnostics = [], [], []     # arm: (receive time, values)
        n = self.node
        if space == 'joint':
            self.command_pub = n.create_publisher(Float64MultiArray, 'visual_servo_controller/commands',
                                                  COMMAND_QOS)
            arm = n.create_subscription(Float64MultiArray, 'forward_velocity_controller/commands',
                                        lambda m: self.arm.append((time.monotonic(), list(m.data))),
                                        RECORD_QOS)
        else:
            self.command_pub = n.create_publisher(TwistStamped, 'visual_servo_controller/twist', COMMAND_QOS)
            arm = n.create_subscription(TwistStamped, 'servo_node/delta_twist_cmds',
                                        lambda m: self.arm.append((time.monotonic(), twist_values(m))),
                                        RECORD_QOS)
        self.heartbeat_pub = n.create_publisher(DiagnosticStatus, 'visual_servo_controller/status',
                                                RECORD_QOS)
        n.create_subscription(DiagnosticStatus, 'command_watchdog/status', self.statuses.append, RECORD_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append, RECORD_QOS)
        assert self.spin_until(lambda: self.command_pub.get_subscription_count() and arm.get_publisher_count()
                               and self.heartbeat_pub.get_subscription_count(), 20.0), 'no watchdog'

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not condition():
            self.executor.spin_once(timeout_sec=0.01)
        return bool(condition())

    def send(self, values, heartbeat: bool = True, stamp_age: float = 0.0) -> None:
        """One command (None: none) and the controller's status with it (it sends one every tick)."""
        if heartbeat:
            self.heartbeat_pub.publish(DiagnosticStatus(message='servoing'))
        if values is None:
            return
        if self.space == 'joint':
            self.command_pub.publish(Float64MultiArray(data=[float(v) for v in values]))
            return
        msg = TwistStamped()
        msg.header.stamp = seconds_to_stamp(self.node.get_clock().now().nanoseconds * 1e-9 - stamp_age)
        lin, ang = msg.twist.linear, msg.twist.angular
        lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(v) for v in values)
        self.command_pub.publish(msg)

    def servo(self, values, seconds: float, rate_hz: float = 30.0, heartbeat: bool = True) -> None:
        """Commands at rate_hz for `seconds`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send(values, heartbeat)
            self.spin(1.0 / rate_hz)

    def after(self, t: float) -> list:
        return [values for received, values in self.arm if received > t]

    def reason(self) -> str:
        return diagnostic_values(self.statuses[-1])['reason'] if self.statuses else ''

    def said(self, words: str) -> bool:
        """A status of the watchdog gave `words` as the reason of its last rejection."""
        return any(words in diagnostic_values(s)['last_rejection'] for s in self.statuses)


def twist_values(msg: TwistStamped) -> list:
    lin, ang = msg.twist.linear, msg.twist.angular
    return [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]


def with_parameters(node_class, params: dict):
    """node_class building itself with these parameter overrides (what --ros-args -p gives)."""
    class Configured(node_class):
        def __init__(self, **kwargs):
            super().__init__(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()], **kwargs)
    return Configured


class Served:
    """A node spun by runtime.serve in a thread, in a StoppingContext; `neighbours` in another context."""

    def __init__(self, domain: int, node_class, params: dict):
        self.context = StoppingContext()
        rclpy.init(context=self.context, domain_id=domain)
        self.stop = threading.Event()
        self.code = None
        self.thread = threading.Thread(target=self._serve, args=(with_parameters(node_class, params),))
        self.thread.start()
        self.side_context = rclpy.Context()
        rclpy.init(context=self.side_context, domain_id=domain)
        self.neighbours = Neighbours(self.side_context, params['space'])

    def _serve(self, node_class) -> None:
        self.code = serve(node_class, self.context, self.stop.is_set)

    def join(self, timeout: float = 10.0):
        self.thread.join(timeout)
        assert not self.thread.is_alive(), 'serve did not return'
        self.neighbours.spin(0.3)        # what is in flight arrives
        return self.code

    def close(self) -> None:
        self.stop.set()
        self.thread.join(10.0)
        self.context.try_shutdown()
        self.neighbours.executor.shutdown()
        self.neighbours.node.destroy_node()
        rclpy.try_shutdown(context=self.side_context)


@pytest.fixture
def served(ros_domain):
    made = []

    def make(params, node_class=CommandWatchdogNode):
        made.append(Served(ros_domain, node_class, params))
        return made[-1]
    yield make
    for running in made:
        running.close()


def test_good_joint_commands_are_forwarded_unchanged_and_bad_ones_zeroed_with_the_reason(served):
    side = served(JOINT).neighbours
    side.servo(MOVING, 0.3)
    assert side.arm[-1][1] == MOVING          # the same values, the model's order
    n = len(SPEED)
    for bad, words in (([0.1] * (n - 1), f'has {n - 1} values, expected {n}'),
                       ([0.1] * (n + 1), f'has {n + 1} values, expected {n}'),
                       ([math.nan] + [0.0] * (n - 1), 'value 0 is nan'),
                       ([0.0] * (n - 1) + [1.01 * SPEED[-1]], f'value {n - 1} is'),
                       ([-math.inf] + [0.0] * (n - 1), 'value 0 is -inf')):
        side.send(MOVING)
        assert side.spin_until(lambda: side.arm[-1][1] == MOVING, 5.0)
        side.send(bad)
        assert side.spin_until(lambda: side.arm[-1][1] == [0.0] * n, 5.0), (bad, side.arm[-1])
        assert side.spin_until(lambda: side.said(words), 5.0), (words, side.reason())
    status = side.statuses[-1]
    assert status.level == DiagnosticStatus.WARN
    assert status.hardware_id == '/forward_velocity_controller/commands'
    assert side.spin_until(lambda: any(int(diagnostic_values(a.status[0]).get('rejected_command', 0)) >= 5
                                       for a in side.diagnostics), 5.0)     # (and any before the heartbeat)
    assert all(a.status[0].hardware_id == '/forward_velocity_controller/commands' for a in side.diagnostics)


def test_zeros_at_a_steady_rate_when_the_commands_stop_and_when_the_heartbeat_stops(served):
    side = served({**JOINT, 'heartbeat_timeout': 0.2}).neighbours
    side.servo(MOVING, 0.5)
    assert side.arm and side.arm[-1][1] == MOVING and side.statuses[-1].message == 'forwarding'
    stopped = time.monotonic()
    side.servo(None, 1.0)                    # the controller lives but commands nothing
    zeros = side.after(stopped)
    assert len(zeros) >= 15 and all(v == [0.0] * len(SPEED) for v in zeros), zeros[:3]  # ~30 at 30 Hz
    assert side.statuses[-1].message == 'zeroing' and 'last command' in side.reason()
    assert side.statuses[-1].level == DiagnosticStatus.OK
    side.servo(MOVING, 0.5)
    gone = time.monotonic()
    side.spin(1.0)                           # the controller is gone: nothing at all arrives
    zeros = side.after(gone)
    assert len(zeros) >= 15 and all(v == [0.0] * len(SPEED) for v in zeros), zeros[:3]
    assert 'controller heartbeat' in side.reason() and side.statuses[-1].level == DiagnosticStatus.WARN
    side.servo(MOVING, 0.5)                  # it comes back: forwarded again
    assert side.arm[-1][1] == MOVING
    silent = time.monotonic()
    side.servo(MOVING, 1.0, heartbeat=False)    # commands, but no ~/status: a controller that hangs half
    late = side.after(silent + 0.2 + 0.1)
    assert len(late) >= 15 and all(v == [0.0] * len(SPEED) for v in late), late[:3]
    assert 'controller heartbeat' in side.reason()


def test_camera_twists_are_forwarded_and_stale_or_too_fast_ones_zeroed(served):
    side = served(CAMERA).neighbours
    good = [0.05, -0.1, 0.0, 0.0, 0.5, -0.2]
    side.servo(good, 0.3)
    assert side.arm[-1][1] == good
    for bad, age, words in ((good[:3] + [0.51, 0.0, 0.0], 0.0, 'value 3 is 0.51, beyond'),
                            ([0.11] + good[1:], 0.0, 'value 0 is 0.11, beyond'),
                            (good, 1.0, 'command stamp 1.0'),
                            (good, -0.5, 'in the future')):
        side.send(good)
        assert side.spin_until(lambda: side.arm[-1][1] == good, 5.0)
        side.send(bad, stamp_age=age)
        assert side.spin_until(lambda: side.arm[-1][1] == [0.0] * 6, 5.0), (bad, age)
        assert side.spin_until(lambda: side.said(words), 5.0), (words, side.reason())


def test_an_invalid_command_timeout_is_a_one_line_error_exit_2(served, capfd):
    run = served({**JOINT, 'command_timeout': 0.01})      # below a period of 30 Hz
    run.thread.join(10.0)
    assert run.code == 2
    assert 'command_timeout: 0.01 s is shorter than a period' in capfd.readouterr().err


class FailingWatchdog(CommandWatchdogNode):
    """A bug: the callback of a command with this value raises."""

    TRIGGER = 0.123

    def _on_joint_command(self, data: bytes):
        if deserialize_message(data, Float64MultiArray).data[0] == self.TRIGGER:
            raise RuntimeError('a bug in a callback')
        super()._on_joint_command(data)


def test_an_exception_in_a_callback_zeros_the_arm_and_exits_1_with_one_line(served, capfd):
    run = served(JOINT, FailingWatchdog)
    side = run.neighbours
    side.servo(MOVING, 0.3)
    assert side.arm[-1][1] == MOVING
    side.send([FailingWatchdog.TRIGGER] + MOVING[1:])
    assert run.join() == 1
    assert side.arm[-1][1] == [0.0] * len(SPEED)
    err = capfd.readouterr().err
    assert 'command_watchdog: error: RuntimeError: a bug in a callback (at ' in err and 'Traceback' not in err


def test_a_shutdown_of_the_context_zeros_the_arm_before_it_ends(served):
    run = served(JOINT)
    side = run.neighbours
    side.servo(MOVING, 0.3)
    assert side.arm[-1][1] == MOVING
    run.context.shutdown()                   # e.g. rclpy.shutdown(context=...) from anywhere in the process
    assert run.join() == 0
    assert side.arm[-1][1] == [0.0] * len(SPEED)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_zero_the_arm_and_exit_0_without_a_traceback(ros_domain, sig, tmp_path):
    command = [str(Path(sys.executable).parent / 'command_watchdog'), '--ros-args'] + \
        [arg for k, v in JOINT.items() for arg in ('-p', f'{k}:={v}')]
    log = tmp_path / 'watchdog.log'
    with open(log, 'w') as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        side = Neighbours(context, 'joint')
        for _ in range(20):                  # forwarding for a while first (slow to start under load)
            side.servo(MOVING, 0.25)
            if np.count_nonzero([v == MOVING for _, v in side.arm]) > 5:
                break
        assert side.arm and side.arm[-1][1] == MOVING
        side.send(MOVING)
        process.send_signal(sig)             # while it forwards
        side.servo(MOVING, 0.2)
        assert process.wait(10) == 0
        side.spin(0.3)
        assert side.arm[-1][1] == [0.0] * len(SPEED)
        assert 'Traceback' not in log.read_text(), log.read_text()
        assert np.count_nonzero([v == MOVING for _, v in side.arm]) > 5
    finally:
        if process.poll() is None:
            process.kill()
        rclpy.try_shutdown(context=context)


def test_the_first_robot_description_fixes_the_joint_count_and_a_different_one_is_refused(served):
    from std_msgs.msg import String

    from socovs_ros.nodes.conversions import DESCRIPTION_QOS
    run = served({'space': 'joint', 'rate_hz': 30.0})       # the URDF from the topic
    side = run.neighbours
    side.servo(MOVING, 0.3)
    assert not side.arm and side.statuses[-1].message == 'waiting'   # the joint count is unknown: silence
    description = side.node.create_publisher(String, 'robot_description', DESCRIPTION_QOS)
    description.publish(String(data=URDF.read_text()))
    side.servo(MOVING, 0.3)
    assert side.arm[-1][1] == MOVING
    description.publish(String(data=(ROOT / 'config' / 'robots' / 'ur5e.urdf').read_text()))  # 6 joints
    assert side.spin_until(lambda: any(diagnostic_values(a.status[0]).get('rejected_robot_description') == '1'
                                       for a in side.diagnostics), 5.0)
    side.servo(MOVING, 0.3)                  # still the A255's five joints
    assert side.arm[-1][1] == MOVING
    side.send([0.1] * 6)
    assert side.spin_until(lambda: side.arm[-1][1] == [0.0] * len(SPEED), 5.0)
