"""The node adds only transport: every event the controller node gave its ServoSession during a ROS run,
replayed into a fresh session (as the simulator drives one), gives the same states, reasons and
commands, tick for tick."""
import numpy as np
from std_srvs.srv import SetBool

from socovs_ros.core.session import ServoSession
from test_nodes_controller import GOAL, START, ArmHarness, Harness, harness_factory

EVENTS = ('apply', 'set_camera', 'set_robot', 'set_enabled', 'capture_goal', 'tracker_lost_at', 'reject',
          'features', 'pose', 'measure', 'joint_positions', 'tick')

harness = harness_factory(Harness)
arm = harness_factory(ArmHarness)


def record(session):
    """Wrap the session's event methods: the outermost calls and their results go into the log."""
    log, depth = [], [0]

    def wrap(name, method):
        def call(*args, **kwargs):
            depth[0] += 1
            try:
                result = method(*args, **kwargs)
            finally:
                depth[0] -= 1
            if depth[0] == 0:
                log.append((name, args, kwargs, result))
            return result
        return call
    for name in EVENTS:
        setattr(session, name, wrap(name, getattr(session, name)))
    return log


def replay(log, node, settings, enabled):
    session = ServoSession(settings, node.target_points, space=node.space,
                           scenario_goal_pose=node.session.goals.scenario_pose,
                           hand_eye=node.session.hand_eye, enabled=enabled)
    ticks = 0
    for name, args, kwargs, result in log:
        again = getattr(session, name)(*args, **kwargs)
        if name == 'tick':
            ticks += 1
            assert (again.state, again.reason, again.control_status) == \
                (result.state, result.reason, result.control_status), name
            assert (again.command.values is None) == (result.command.values is None)
            if result.command.values is not None:
                np.testing.assert_allclose(again.command.values, result.command.values, atol=1e-9, rtol=0)
        elif name in ('features', 'pose', 'measure', 'joint_positions', 'set_robot', 'capture_goal'):
            assert again == result, name
    return ticks


def test_a_camera_space_run_replays_decision_for_decision(harness):
    h = harness(start_enabled=False)
    settings, log = h.node.settings, record(h.node.session)
    h.feed(START, 0.3)
    h.call(h.enable_client, SetBool.Request(data=True))
    h.feed(START, 0.5)
    h.feed(GOAL, 0.3)                # an implausible leap (lost), then the goal reached
    h.call(h.enable_client, SetBool.Request(data=False))
    h.spin(0.1)
    states = {entry[3].state.value for entry in log if entry[0] == 'tick'}
    assert {'disabled', 'servoing', 'lost'} <= states, states
    assert replay(log, h.node, settings, enabled=False) > 20


def test_a_joint_space_run_replays_decision_for_decision(arm):
    h = arm()
    settings = h.node.settings
    log = record(h.node.session)
    h.feed_arm(0.6)
    assert h.state() == 'servoing'
    robot_events = [entry for entry in log if entry[0] == 'joint_positions']
    assert len(robot_events) > 10
    # the robot model came from robot_description before the recording started: give it to the replay
    log.insert(0, ('set_robot', (_untooled(h),), {}, ''))
    log.insert(0, ('set_camera', (h.node.session.camera,), {}, None))
    assert replay(log, h.node, settings, enabled=True) > 10


def _untooled(h):
    from socovs_ros.core.robot import RobotModel
    robot = h.scenario.robot
    return RobotModel.from_urdf(robot.model_path, robot.base_link, robot.tip_link)
