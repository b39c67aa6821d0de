"""command_watchdog: between the controller and the arm, it stops the arm whatever dies (issue #20).

ros2_control's JointGroupVelocityController has no command timeout: it executes the last command it
received until another one comes, so a controller that dies, hangs or sends garbage would leave the arm
moving. This node forwards each command of the controller, synchronously in its subscription
callback, when core.command_gate says it is fresh, finite, of the right size and within the speed
limits, and while the controller's heartbeat (its ~/status) is fresh; otherwise it publishes an
exactly zero command. Its timer (steady clock, at `rate_hz`) publishes zeros, at that rate, for as long
as no command was forwarded within `command_timeout` or the heartbeat is older than
`heartbeat_timeout`; on exit (runtime.run) it publishes one more zero.

Joint space (`space: joint`): Float64MultiArray from `joint_input` to `<joint_controller>/commands`
(the JointGroupVelocityController contract: one velocity per joint, in the model's order), the size and
the speed limits from the URDF (`robot_description_file`, or the `robot_description` topic,
transient-local, as robot_state_publisher publishes it: the first valid one is kept). Camera space:
TwistStamped from `twist_input` to `twist_topic` (MoveIt Servo or a twist driver), the per-axis limits
`linear_velocity_limit` and `angular_velocity_limit`, the twist's stamp no older than command_timeout.

`~/status` (DiagnosticStatus, every timer tick): forwarding, zeroing or waiting, the reason, the last
rejection's reason, counts;
`/diagnostics` (DiagnosticArray, hardware_id = the output topic) at 1 Hz and on every change.
"""
import math
import sys
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String

from socovs_ros.core.command_gate import CommandGate, GateLimits
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.robot import RobotModel
from socovs_ros.core.schema import WATCHDOG as SPECS
from socovs_ros.nodes.conversions import (DESCRIPTION_QOS, RECORD_QOS, InputGuard, diagnostic,
                                          diagnostic_array, stamp_to_seconds)
from socovs_ros.nodes.parameters import LiveParameters, declare
from socovs_ros.nodes.runtime import run

#: The controller's command QoS (visual_servo_controller.COMMAND_QOS), on both sides of the watchdog.
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_PERIOD_S = 1.0


class CommandWatchdogNode(Node):
    NAME = 'command_watchdog'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in SPECS if s.read_only])
        self.space, self.chain = fixed['space'], (fixed['base_link'], fixed['tip_link'])
        self.robot: Optional[RobotModel] = None
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.gate: Optional[CommandGate] = None
        self.timer = None
        self.reason, self.forwarded, self.zeros = 'no command yet', 0, 0
        self.last_rejection = ''           # why the last rejected command was (kept until another one)
        self.last_frame, self.last_report = '', (None, None)
        self.last_diagnostics = -math.inf
        if self.space == 'joint':
            self.output = self.create_publisher(Float64MultiArray, f'{fixed["joint_controller"]}/commands',
                                                COMMAND_QOS)
            self.create_subscription(Float64MultiArray, fixed['joint_input'], self._on_joint_command,
                                     COMMAND_QOS, raw=True)
            if fixed['robot_description_file']:
                self.robot = RobotModel.from_urdf(fixed['robot_description_file'], *self.chain)
            else:
                self.create_subscription(String, 'robot_description', self._on_robot_description,
                                         DESCRIPTION_QOS)
        else:
            self.output = self.create_publisher(TwistStamped, fixed['twist_topic'], COMMAND_QOS)
            self.create_subscription(TwistStamped, fixed['twist_input'], self._on_twist, COMMAND_QOS,
                                     raw=True)
        # its arrival is the heartbeat: not deserialized (the controller's status is large)
        self.create_subscription(DiagnosticStatus, fixed['controller_status'], self._on_heartbeat, RECORD_QOS,
                                 raw=True)
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', RECORD_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', RECORD_QOS)
        self.params = LiveParameters(self, [s for s in SPECS if not s.read_only], self._limits, self._apply)
        self._apply(self.params.settings)

    # ------------------------------------------------------------------------------ parameters
    def _limits(self, values: dict) -> tuple:
        """(GateLimits, timer period) of the parameter values and the model; ConfigError if bad."""
        period = 1.0 / values['rate_hz']
        timeout = values['command_timeout'] or 2.0 * period
        if timeout < period:
            raise ConfigError(f'command_timeout: {timeout} s is shorter than a period of rate_hz '
                              f'({period:g} s): every command would be stale before the next')
        if self.space == 'camera':
            speed = (values['linear_velocity_limit'],) * 3 + (values['angular_velocity_limit'],) * 3
        else:
            speed = () if self.robot is None else tuple(self.robot.velocity.tolist())
        return GateLimits(speed, timeout, values['heartbeat_timeout']), period

    def _apply(self, settings: tuple) -> None:
        limits, period = settings
        if self.gate is None:
            self.gate = CommandGate(limits)
        self.gate.limits = limits
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(period, self._on_timer, clock=self.steady)

    # ---------------------------------------------------------------------------------- inputs
    def _now(self) -> float:
        """The watchdog's own clock for arrival ages: steady (a jump of ROS time cannot fool it)."""
        return time.monotonic()

    def _on_heartbeat(self, data: bytes) -> None:
        self.gate.heartbeat(self._now())

    def _on_joint_command(self, data: bytes) -> None:
        if self.robot is None:
            self.guard.reject('command', 'no robot_description yet: the joint count is unknown')
            return
        self._gate(data, deserialize_message(data, Float64MultiArray).data, None)

    def _on_twist(self, data: bytes) -> None:
        msg = deserialize_message(data, TwistStamped)
        lin, ang = msg.twist.linear, msg.twist.angular
        self.last_frame = msg.header.frame_id
        self._gate(data, (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z), stamp_to_seconds(msg.header.stamp))

    def _gate(self, data: bytes, values, stamp: Optional[float]) -> None:
        """Forward the message as it came (its serialized bytes: the loop's latency), or zero the arm."""
        stamp_now = None if stamp is None else self.get_clock().now().nanoseconds * 1e-9
        problem = self.gate.check(values, self._now(), stamp, stamp_now)
        if problem:
            self.stop_motion()
            self.guard.reject('command', problem)
            self.last_rejection = problem
        else:
            self.output.publish(data)
            self.forwarded += 1
        self.reason = problem and f'rejected: {problem}'

    def _on_robot_description(self, msg: String) -> None:
        """The first valid URDF fixes the joint count and the speed limits; a different later one is
        refused (the arm's velocity controller was configured with the first)."""
        try:
            model = RobotModel.from_urdf(msg.data, *self.chain)
        except ConfigError as error:
            self.guard.reject('robot_description', str(error))
            return
        if self.robot is None:
            self.robot = model
            self._apply(self._limits(self.params.values))
        elif model.joint_names != self.robot.joint_names or \
                (model.velocity != self.robot.velocity).any():
            self.guard.reject('robot_description', f'a different model ({", ".join(model.joint_names)}) '
                              'while running: kept the first; restart the watchdog to change the arm')

    # ---------------------------------------------------------------------------------- output
    def stop_motion(self) -> None:
        """Publish one exactly zero command (nothing in joint space before the joint count is known)."""
        if self.space == 'joint':
            if self.robot is None:
                return
            self.output.publish(Float64MultiArray(data=[0.0] * self.robot.n))
        else:
            zero = TwistStamped()
            zero.header.stamp, zero.header.frame_id = self.get_clock().now().to_msg(), self.last_frame
            self.output.publish(zero)
        self.zeros += 1

    def _on_timer(self) -> None:
        """Zeros at the command rate while the commands or the heartbeat are stale; the status."""
        idle = self.gate.idle(self._now())
        if idle:
            self.stop_motion()
            self.reason = idle
        state = 'waiting' if self.space == 'joint' and self.robot is None else \
            'zeroing' if self.reason else 'forwarding'
        reason = 'no robot_description yet' if state == 'waiting' else self.reason
        heartbeat_lost = 'heartbeat' in reason
        level = DiagnosticStatus.WARN if heartbeat_lost or reason.startswith('rejected') or \
            state == 'waiting' else DiagnosticStatus.OK
        values = {'reason': reason, 'last_rejection': self.last_rejection, 'forwarded': self.forwarded,
                  'zeros': self.zeros, 'space': self.space,
                  'command_timeout': self.gate.limits.command_timeout, **self.guard.summary()}
        name = self.get_fully_qualified_name()
        hardware_id = self.output.topic_name
        self.status_pub.publish(diagnostic(name, level, state, values, hardware_id))
        now = self._now()
        if (state, level) != self.last_report or now - self.last_diagnostics >= DIAGNOSTICS_PERIOD_S:
            self.last_report, self.last_diagnostics = (state, level), now
            self.diagnostics_pub.publish(diagnostic_array(diagnostic(name, level, state, values, hardware_id),
                                                          self.get_clock().now().to_msg()))


def main(args=None):
    sys.exit(run(CommandWatchdogNode, args))


if __name__ == '__main__':
    main()
