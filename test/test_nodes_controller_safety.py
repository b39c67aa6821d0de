"""Issue #20's findings against the controller node (in-process, a feeder playing the arm, the
robot_state_publisher and /clock): each leaves no moving command after it.

The arm of ros2_control's JointGroupVelocityController holds the last command it received, so "the arm
stops" means: every command published after the event (the tick in flight aside) is exactly zero and of
the model's size, and the state says why.
"""
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool

from socovs_ros.nodes import conversions as c
from test_nodes_controller import RELIABLE, START, ArmHarness, Harness, harness_factory

arm = harness_factory(ArmHarness)


def servo(h, seconds=0.4):
    h.feed_arm(seconds)
    assert h.state() == 'servoing', h.values()['reason']
    return len(h.commands)


def assert_stopped(h, since, words):
    assert h.state() in ('lost', 'fault') and words in h.values()['reason'], h.values()['reason']
    after = h.command_array()[since + 1:]
    assert len(after) > 0 and not np.any(after), after


# ------------------------------------------------------------------------------ joint-state gates
@pytest.mark.parametrize('bad, words', [
    ('outside', 'outside its range'), ('jump', 'moved'), ('old', 'old')])
def test_implausible_joint_states_stop_the_arm(arm, bad, words):
    h = arm()
    count = servo(h)
    q = h.q.copy()
    kwargs = {'outside': {'positions': np.where(np.arange(5) == 1, 2.2, q).tolist()},
              'jump': {'positions': (q + [1.0, 0, 0, 0, 0]).tolist()},
              'old': {'age': 0.15}}[bad]     # 150 ms: older than the default joint_state_timeout 0.1 s
    h.feed_arm(0.3, integrate=False, **kwargs)
    assert_stopped(h, count + 1, words)
    assert h.node.guard.counts['joint_states'] > 3
    assert any('rejected_joint_states' in c.diagnostic_values(d.status[0]) for d in h.diagnostics)
    h.feed_arm(0.3)                                         # the true positions again: servoing resumes
    assert h.state() == 'servoing'


def test_a_second_joint_states_publisher_is_refused(arm):
    h = arm()
    count = servo(h)
    intruder = h.feeder.create_publisher(JointState, 'joint_states', RELIABLE)
    names = list(h.scenario.robot.model.joint_names)
    for _ in range(15):                        # all-zero positions at 10 Hz beside the arm's 50 Hz
        intruder.publish(JointState(header=h.header(), name=names, position=[0.0] * 5))
        h.feed_arm(0.1, integrate=False)
    assert_stopped(h, count + 2, 'joint_states')
    assert 'publishers on joint_states' in h.node.guard.last_reason['joint_states'] or \
        'sequence' in h.node.guard.last_reason['joint_states']


# ------------------------------------------------------------------------------ robot model
def _urdf(h, change):
    text = open(h.scenario.robot.model_path).read()
    if change == 'six_joints':
        return text.replace('<joint name="tool0_fixed" type="fixed">', '<joint name="tool_extra" '
                            'type="revolute">\n    <axis xyz="0 0 1"/>\n    <limit lower="-1" upper="1" '
                            'velocity="1" effort="1"/>')
    if change == 'longer_links':
        return text.replace('xyz="0 0 0.254"', 'xyz="0 0 0.354"')
    return text.replace('velocity="3.67"', 'velocity="36.7"')   # ten times the speed limits


@pytest.mark.parametrize('change', ['six_joints', 'longer_links', 'faster'])
def test_a_new_robot_description_while_servoing_stops_the_arm_with_fault(arm, change):
    h = arm()
    count = servo(h)
    h.description_pub.publish(String(data=_urdf(h, change)))
    h.feed_arm(0.3, integrate=False)
    assert_stopped(h, count + 1, 'changed while enabled')
    assert {'six_joints': 'are not those of joint_states', 'faster': 'more than max_joint_speed',
            'longer_links': 'a different model'}[change] in h.values()['reason']
    assert h.command_array().shape[1] == 5 and all(len(m.data) == 5 for m in h.commands)
    assert h.statuses[-1].level == c.DiagnosticStatus.ERROR
    h.call(h.enable_client, SetBool.Request(data=False))       # adopted only while disabled
    h.spin(0.1)
    adopted = change == 'longer_links'       # the others fail the checks: the enabled model stays
    assert h.node.session.model_fault == '' and h.node.session.robot.n == 5
    assert ('robot_model' in h.values()) == adopted
    assert h.statuses[-1].level == (c.DiagnosticStatus.WARN if adopted else c.DiagnosticStatus.OK)


def test_waiting_for_joint_states_while_enabled_is_a_warning(arm):
    h = arm()
    for _ in range(20):                        # the first statuses (slow to come on a loaded machine)
        h.spin(0.1)
        if h.statuses:
            break
    assert h.state() == 'waiting' and 'no ' in h.values()['reason']
    assert h.statuses[-1].level == c.DiagnosticStatus.WARN


# ------------------------------------------------------------------------------ clock jumps
class SimClockHarness(Harness):
    """The controller on use_sim_time with the feeder's /clock; `t` is the simulated time."""

    def __init__(self, context, **overrides):
        self.t = 1000.0
        super().__init__(context, use_sim_time=True, **overrides)
        self.clock_pub = self.feeder.create_publisher(Clock, '/clock', RELIABLE)

    def header(self, age: float = 0.0) -> Header:
        return Header(stamp=c.seconds_to_stamp(self.t - age), frame_id='camera_optical_frame')

    def step(self, T, seconds, dt=0.02):
        for _ in range(int(round(seconds / dt))):
            self.t += dt
            self.clock_pub.publish(Clock(clock=c.seconds_to_stamp(self.t)))
            self.executor.spin_once(timeout_sec=0.005)
            self.publish_camera()
            self.publish_view(T)
            self.spin_wall(dt)

    def spin_wall(self, seconds):
        import time
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)


sim_clock = harness_factory(SimClockHarness)


@pytest.mark.parametrize('tick_on_features', [True, False])
@pytest.mark.parametrize('jump', [-5.0, 2.0])
def test_a_clock_jump_stops_the_arm_and_resumes_on_data_after_it(sim_clock, tick_on_features, jump):
    h = sim_clock(tick_on_features=tick_on_features)
    h.step(START, 0.6)
    assert h.state() == 'servoing', h.values()['reason']
    count = len(h.twists)
    h.t += jump
    h.step(START, 0.1)                         # a few ticks of the new time: the jump is seen at once
    reasons = [c.diagnostic_values(s)['reason'] for s in h.statuses[-20:]]
    assert any('clock jumped ' + ('back' if jump < 0 else 'forward') in r for r in reasons), reasons
    stopped = h.twist_array(count + 1)
    assert any(not np.any(twist) for twist in stopped[:5]), stopped[:5]     # stopped at once
    h.step(START, 0.5)                         # data stamped after the jump: servoing again
    assert h.state() == 'servoing', h.values()['reason']
