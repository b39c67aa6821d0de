"""visual_servo_controller built in-process: its wiring. Live parameters, services, topics and their
conversions, timers, status and diagnostics; the loop's rules themselves (gates, goals, limits, the
fallback, the rate knobs) are core.session's, tested without rclpy in test_session.py.

The node runs on a SingleThreadedExecutor together with a feeder node that publishes CameraInfo, the
tracker's features and target pose (the exact projections of the target at a chosen camera pose)
and records what the controller publishes. Each test has its own ROS domain.
"""
import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, Header, String
from std_srvs.srv import SetBool, Trigger

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import (invert_transform, points_in_frame, transform_from_xyz_rpy_deg,
                                  transform_points, twist_adjoint)
from socovs_ros.nodes import conversions as c
from socovs_ros.nodes.visual_servo_controller import VisualServoControllerNode

CASE = 'case1_general'
CAMERA = PinholeCamera(512, 512, 1000.0, 1000.0, 256.0, 256.0)
POINTS = np.array([[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]])
GOAL = transform_from_xyz_rpy_deg([0.0, 0.0, -1.5], [0.0, 0.0, 0.0])       # case1's desired pose
START = transform_from_xyz_rpy_deg([-0.4, 0.0, -2.1], [8.0, 6.0, 70.0])     # case1's initial pose
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class Harness:
    """A controller node with overrides and a feeder/recorder node on one executor and domain."""

    def __init__(self, context, **overrides):
        self.context = context
        params = {'scenario': CASE, 'rate_hz': 50.0, 'start_enabled': True, 'linear_velocity_limit': 2.0,
                  'angular_velocity_limit': 3.0, **overrides}
        self.node = VisualServoControllerNode(
            context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.feeder = rclpy.create_node('feeder', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        for n in (self.node, self.feeder):
            self.executor.add_node(n)
        f = self.feeder
        self.info_pub = f.create_publisher(CameraInfo, 'camera/camera_info', qos_profile_sensor_data)
        self.features_pub = f.create_publisher(PolygonStamped, 'feature_tracker/features', RELIABLE)
        self.pose_pub = f.create_publisher(PoseStamped, 'feature_tracker/target_pose', RELIABLE)
        self.tracker_pub = f.create_publisher(DiagnosticStatus, 'feature_tracker/status', RELIABLE)
        self.twists, self.statuses, self.diagnostics = [], [], []
        subscriptions = [
            f.create_subscription(TwistStamped, 'servo_node/delta_twist_cmds', self.twists.append, RELIABLE),
            f.create_subscription(DiagnosticStatus, 'visual_servo_controller/status', self.statuses.append,
                                  RELIABLE),
            f.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append, RELIABLE)]
        self.enable_client = f.create_client(SetBool, 'visual_servo_controller/enable')
        self.capture_client = f.create_client(Trigger, 'visual_servo_controller/capture_goal')
        publishers = [self.info_pub, self.features_pub, self.pose_pub, self.tracker_pub]
        for _ in range(500):   # discovery, at most 5 s
            if all(p.get_subscription_count() for p in publishers) and \
                    all(s.get_publisher_count() for s in subscriptions):
                break
            self.executor.spin_once(timeout_sec=0.01)
        self.twists.clear()
        self.statuses.clear()
        self.diagnostics.clear()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.feeder.destroy_node()

    def header(self, age: float = 0.0) -> Header:
        stamp = self.feeder.get_clock().now().nanoseconds * 1e-9 - age
        return Header(stamp=c.seconds_to_stamp(stamp), frame_id='camera_optical_frame')

    def publish_camera(self, camera: PinholeCamera = CAMERA):
        self.info_pub.publish(c.camera_to_msg(camera, self.header()))

    def publish_view(self, T_target_camera, age: float = 0.0, features=None, pose=True, T_camera_target=None):
        """The features and target pose of a camera at T_target_camera, stamped `age` s ago (features
        or the published pose T_camera_target replaced when given)."""
        header = self.header(age)
        if features is None:
            features = CAMERA.project(transform_points(invert_transform(T_target_camera), POINTS))
        if T_camera_target is None:
            T_camera_target = invert_transform(T_target_camera)
        self.features_pub.publish(c.polygon_from_points(features, header))
        if pose:
            self.pose_pub.publish(c.pose_msg_from_transform(T_camera_target, header))

    def spin(self, seconds: float):
        end = self.feeder.get_clock().now().nanoseconds * 1e-9 + seconds
        while self.feeder.get_clock().now().nanoseconds * 1e-9 < end:
            self.executor.spin_once(timeout_sec=0.01)

    def feed(self, T_target_camera, seconds: float, **kwargs):
        """Publish camera_info and the view every 20 ms for `seconds`."""
        end = self.feeder.get_clock().now().nanoseconds * 1e-9 + seconds
        while self.feeder.get_clock().now().nanoseconds * 1e-9 < end:
            self.publish_camera()
            self.publish_view(T_target_camera, **kwargs)
            self.spin(0.02)

    def call(self, client, request):
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=5.0)
        return future.result()

    def set(self, **values):
        """Set parameters as `ros2 param set` would (through the node's parameter callbacks)."""
        return self.node.set_parameters([Parameter(k, value=v) for k, v in values.items()])

    def state(self) -> str:
        return self.statuses[-1].message

    def values(self) -> dict:
        return c.diagnostic_values(self.statuses[-1])

    def twist_array(self, since: int = 0) -> np.ndarray:
        return np.array([c.twist_from_msg(m) for m in self.twists[since:]]).reshape(-1, 6)


def harness_factory(kind):
    """A fixture giving make(**overrides) -> a `kind` harness on a domain of its own; closed after."""
    @pytest.fixture
    def factory(ros_contexts):
        made = []

        def make(**overrides):
            made.append(kind(ros_contexts(), **overrides))
            return made[-1]
        yield make
        for h in made:
            h.close()
    return factory


harness = harness_factory(Harness)


# ------------------------------------------------------------------------------------- parameters
def test_invalid_parameters_are_rejected_with_their_reason_and_change_nothing(harness):
    h = harness()
    before = h.node.settings.config
    cases = {'lambda': (1.0, 'lambda: must lie in (0, 1)'),
             'alpha': (-0.5, 'alpha: must be >= 0, or -1'),
             'gain': (0.0, 'gain: must lie in (0, 1]'),
             'method': ('mpc', 'method: expected one of soco, ibvs, pbvs'),
             'depth_mode': ('guess', 'depth_mode: expected one of'),
             'image_bounds': ([500.0, 10.0, 10.0, 500.0], 'image_bounds: min must be below max'),
             'axis_mask': ([True, False], 'axis_mask: expected 6'),
             'desired_features': ([1.0, 2.0, 3.0], 'desired_features: expected 8 numbers'),
             'desired_pose': ([0.0, 0.0, -1.0], 'desired_pose: expected [x, y, z'),
             'rate_hz': (0.0, 'out of range'),
             'twist_topic': ('other', 'read-only'),
             'scenario': ('case3_rot180', 'read-only')}
    for name, (value, reason) in cases.items():
        result, = h.set(**{name: value})
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
    assert h.node.settings.config == before


def test_valid_parameters_take_effect_at_the_next_tick(harness):
    h = harness(method='soco')
    results = h.set(**{'lambda': 0.9, 'rate_hz': 20.0, 'linear_velocity_limit': 0.05,
                       'image_bounds': [10.0, 10.0, 500.0, 500.0], 'axis_mask': [True] * 4 + [False, True]})
    assert all(r.successful for r in results)
    config = h.node.settings.config
    assert config.error_reduction_rate == 0.9 and config.dt == pytest.approx(0.05)
    assert config.linear_velocity_limit == 0.05 and config.image_bounds == (10.0, 10.0, 500.0, 500.0)
    assert config.axis_mask == (True, True, True, True, False, True)
    assert h.node.timer.timer_period_ns == 50_000_000
    # the time constant makes the decay per second independent of rate_hz
    h.set(convergence_time_constant=2.0)
    lam20 = h.node.settings.config.error_reduction_rate
    h.set(rate_hz=40.0)
    lam40 = h.node.settings.config.error_reduction_rate
    assert lam20 == pytest.approx(math.exp(-0.05 / 2.0)) and lam40 == pytest.approx(math.exp(-0.025 / 2.0))
    assert lam20 ** 20 == pytest.approx(lam40 ** 40)
    assert h.node.settings.config.gain == pytest.approx(1.0 - lam40)
    # the method can change live: a new controller of that kind serves the next tick
    h.feed(START, 0.2)
    h.set(method='ibvs')
    h.feed(START, 0.2)
    assert type(h.node.session.controller).__name__ == 'IbvsController' and h.values()['method'] == 'ibvs'


def test_parameters_the_node_does_not_own_are_accepted(harness):
    h = harness()
    result, = h.set(use_sim_time=False)
    assert result.successful
    accepted = SetParametersResult(successful=True)
    assert h.node.params._validate([Parameter('someone_elses', value=3)]) == accepted


def test_a_bad_override_at_start_up_is_a_one_line_config_error(ros_contexts):
    from socovs_ros.core.errors import ConfigError
    with pytest.raises(ConfigError, match=r"^lambda: must lie in \(0, 1\)"):
        Harness(ros_contexts(), **{'lambda': 1.0})


# ------------------------------------------------------------------------------------------ safety
def test_no_motion_until_enabled_then_servoing_then_disabled_stops(harness):
    h = harness(start_enabled=False)
    h.spin(0.2)
    assert h.state() == 'disabled' and h.values()['reason'] == 'no camera_info yet'
    h.feed(START, 0.3)
    assert h.state() == 'disabled' and h.values()['reason'] == '' and h.twists == []
    assert h.call(h.enable_client, SetBool.Request(data=True)).success
    h.feed(START, 0.3)
    assert h.state() == 'servoing'
    moving = h.twist_array()
    assert np.abs(moving).max() > 1e-3
    assert h.call(h.enable_client, SetBool.Request(data=False)).success
    h.spin(0.1)
    assert np.all(h.twist_array()[-1] == 0.0)    # one zero twist at the transition ...
    count = len(h.twists)
    h.feed(START, 0.3)
    assert h.state() == 'disabled' and len(h.twists) == count   # ... then silence


@pytest.mark.parametrize('tick_on_features', [False, True])
def test_stale_features_stop_the_robot_within_the_feature_timeout(harness, tick_on_features):
    h = harness(feature_timeout=0.2, tick_on_features=tick_on_features)
    h.feed(START, 0.3)
    assert h.state() == 'servoing'
    for _ in range(100):       # no more features
        h.spin(0.05)
        if h.state() == 'lost':
            break
    assert h.state() == 'lost' and 'old' in h.values()['reason']
    h.spin(0.1)
    newest_features = h.node.session.measurement.stamp
    stamps = np.array([c.stamp_to_seconds(m.header.stamp) for m in h.twists])
    moving = np.any(h.twist_array() != 0.0, axis=1)
    assert np.any(stamps > newest_features + 0.2)
    assert not np.any(moving[stamps > newest_features + 0.2])   # zero twist once the features are stale


def test_tracker_lost_stops_at_once(harness):
    h = harness()
    h.feed(START, 0.2)
    stamp = h.node.get_clock().now().nanoseconds * 1e-9
    h.tracker_pub.publish(c.diagnostic('feature_tracker', DiagnosticStatus.WARN, 'lost',
                                       {'stamp': f'{stamp:.9f}', 'reason': 'lost: 1 of 4 dots lost'}))
    h.spin(0.1)
    assert h.state() == 'lost' and '1 of 4 dots lost' in h.values()['reason']
    assert np.all(h.twist_array()[-1] == 0.0)


@pytest.mark.parametrize('bad', ['three_points', 'nan', 'future', 'far_past', 'no_pose'])
def test_malformed_features_are_counted_and_never_move_the_robot(harness, bad):
    h = harness()
    uv = CAMERA.project(points_in_frame(START, POINTS))
    with_nan = uv.copy()
    with_nan[1, 0] = np.nan
    kwargs = {'three_points': {'features': uv[:3]}, 'nan': {'features': with_nan},
              'future': {'age': -1.0}, 'far_past': {'age': 5.0}, 'no_pose': {'pose': False}}[bad]
    h.feed(START, 0.3, **kwargs)
    assert h.state() == 'waiting'
    assert not np.any(h.twist_array())
    if bad != 'no_pose':
        assert h.node.guard.counts['features'] > 0


def test_rejected_messages_are_counted_in_diagnostics(harness):
    h = harness()
    h.feed(START, 1.2, age=5.0)    # /diagnostics: 1 Hz and on every state change
    diagnostics = c.diagnostic_values(h.diagnostics[-1].status[0])
    assert int(diagnostics['rejected_features']) > 10 and 'solve_time_us' in diagnostics


def test_camera_info_with_zero_focal_length_is_rejected(harness):
    h = harness()
    bad = c.camera_to_msg(CAMERA, h.header())
    bad.k[0] = 0.0
    for _ in range(5):
        h.info_pub.publish(bad)
        h.publish_view(START)
        h.spin(0.02)
    assert h.node.session.camera is None and h.node.guard.counts['camera_info'] > 0
    assert h.state() == 'waiting' and 'camera_info' in h.values()['reason']
    assert not np.any(h.twist_array())


def test_camera_info_reader_parses_only_new_calibrations():
    reader = c.CameraInfoReader()
    msg = c.camera_to_msg(CAMERA, Header(frame_id='camera_optical_frame'))
    assert reader.read(msg) and reader.camera == CAMERA
    msg.header.stamp.sec = 5                      # the same calibration, another frame
    assert not reader.read(msg) and reader.camera == CAMERA
    msg.k[0] = 900.0                              # recalibrated: fx changed
    assert reader.read(msg) and reader.camera.fx == 900.0
    msg.k[0] = 0.0
    with pytest.raises(c.MalformedMessage, match='f'):
        reader.read(msg)
    assert reader.camera.fx == 900.0              # a bad message changes nothing
    msg.k[0] = 900.0
    assert not reader.read(msg)


def test_converged_at_the_goal_with_zero_twist_and_capture_goal(harness):
    h = harness()
    h.feed(GOAL, 0.3)
    assert h.state() == 'converged' and not np.any(h.twist_array())
    # teaching by showing: the current view becomes the goal
    elsewhere = transform_from_xyz_rpy_deg([0.1, 0.0, -1.8], [0.0, 0.0, 10.0])
    h.feed(elsewhere, 0.2)
    assert h.state() == 'servoing'
    assert h.call(h.capture_client, Trigger.Request()).success
    h.feed(elsewhere, 0.3)
    assert h.state() == 'converged' and float(h.values()['feature_error_max_px']) < 1e-6
    # a new desired pose parameter replaces the captured goal
    h.set(desired_pose=[0.0, 0.0, -1.5, 0.0, 0.0, 0.0])
    h.feed(elsewhere, 0.2)
    assert h.state() == 'servoing'


def test_capture_goal_fails_without_fresh_features(harness):
    h = harness()
    response = h.call(h.capture_client, Trigger.Request())
    assert not response.success and 'no goal captured' in response.message


def test_hand_eye_publishes_the_twist_in_the_tool_frame(harness):
    hand_eye = [0.0, 0.05, 0.1, 0.0, 0.0, 90.0]
    plain, tool = harness(), harness(hand_eye=hand_eye, tool_frame='crs_tool')
    for h in (plain, tool):
        h.feed(START, 0.2)
    assert plain.twists[-1].header.frame_id == 'camera_optical_frame'
    assert tool.twists[-1].header.frame_id == 'crs_tool'
    # the same (deterministic) first twist, re-expressed by the adjoint of T_tool_camera
    T_tool_camera = transform_from_xyz_rpy_deg(hand_eye[:3], hand_eye[3:])
    np.testing.assert_allclose(c.twist_from_msg(tool.twists[0]),
                               twist_adjoint(T_tool_camera) @ c.twist_from_msg(plain.twists[0]), atol=1e-9)


def test_status_reports_errors_and_the_answered_features_stamp(harness):
    h = harness()
    h.feed(START, 0.2)
    values = h.values()
    assert h.state() == 'servoing'
    assert float(values['feature_error_max_px']) > 100 and float(values['position_error_m']) > 0.5
    features_stamp, twist_stamp = float(values['features_stamp']), float(values['twist_stamp'])
    assert 0.0 <= twist_stamp - features_stamp < 1.0
    assert min(abs(twist_stamp - c.stamp_to_seconds(m.header.stamp)) for m in h.twists) < 1e-6
    assert float(values['solve_time_us']) > 0 and float(values['alpha']) > 0


def test_a_lost_status_from_the_far_future_does_not_latch(harness):
    h = harness()
    h.feed(START, 0.2)
    h.tracker_pub.publish(c.diagnostic('feature_tracker', DiagnosticStatus.WARN, 'lost',
                                       {'stamp': '1e12', 'reason': 'lost: forged'}))
    h.feed(START, 0.3)
    assert h.state() == 'servoing' and h.node.guard.counts['tracker_status'] == 1
    assert 'future' in h.node.guard.last_reason['tracker_status']


def test_desired_pose_alone_recomputes_the_features(harness):
    h = harness()
    h.feed(START, 0.1)
    goal_uv = CAMERA.project(points_in_frame(GOAL, POINTS)).reshape(-1).tolist()
    assert all(r.successful for r in h.set(desired_features=goal_uv))
    assert all(r.successful for r in h.set(desired_pose=[0.05, 0.0, -1.5, 0.0, 0.0, 0.0]))
    new_pose = transform_from_xyz_rpy_deg([0.05, 0.0, -1.5], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(h.node.session.goal.features_px,
                               CAMERA.project(points_in_frame(new_pose, POINTS)))
    assert list(h.node.get_parameter('desired_features').value) == []


@pytest.mark.parametrize('name', ['lambda', 'gain'])
def test_a_rate_that_the_time_constant_would_override_is_refused_not_ignored(harness, name):
    h = harness(convergence_time_constant=2.0)
    before = h.node.settings.config.error_reduction_rate
    result, = h.set(**{name: 0.5})
    assert not result.successful and 'has no effect while convergence_time_constant' in result.reason
    assert h.node.settings.config.error_reduction_rate == before
    results = h.node.set_parameters_atomically([Parameter('convergence_time_constant', value=0.0),
                                                Parameter(name, value=0.5)])
    assert results.successful, results.reason          # both in one call: the rate knob changes hands
    config = h.node.settings.config
    assert (config.error_reduction_rate if name == 'lambda' else config.gain) == 0.5


@pytest.mark.parametrize('name, value, words', [
    ('feature_timeout', 60.0, 'out of range'), ('linear_velocity_limit', 0.0, 'out of range'),
    ('angular_velocity_limit', 0.0, 'out of range'), ('working_range_m', [1.0, 0.5], 'working_range_m:'),
    ('max_reprojection_px', 0.0, 'out of range')])
def test_safety_parameters_have_finite_bounds(harness, name, value, words):
    result, = harness().set(**{name: value})
    assert not result.successful and words in result.reason, result.reason


def test_camera_info_with_the_principal_point_outside_is_rejected(harness):
    h = harness()
    bad = c.camera_to_msg(CAMERA, h.header())
    bad.k[2] = -1e6
    for _ in range(5):
        h.info_pub.publish(bad)
        h.publish_view(START)
        h.spin(0.02)
    assert h.node.session.camera is None and 'principal point cx' in h.node.guard.last_reason['camera_info']


def test_diagnostics_on_every_transition_including_disabled_to_waiting(harness):
    h = harness(start_enabled=False)
    h.spin(0.1)
    h.diagnostics.clear()
    assert h.call(h.enable_client, SetBool.Request(data=True)).success
    h.spin(0.05)
    assert [d.status[0].message for d in h.diagnostics][:1] == ['waiting']
    h.feed(START, 0.2)
    assert 'servoing' in [d.status[0].message for d in h.diagnostics]


# ------------------------------------------------------------------ joint space (issue #8's ROS part)
ARM_CASE = 'a255_exp3_rot60'


class ArmHarness(Harness):
    """The controller in joint space on the A255 scenario; the feeder is robot_state_publisher (the URDF
    on robot_description, transient-local) and the arm (joint_states), and records the joint commands."""

    def __init__(self, context, **overrides):
        from socovs_ros.core.scenario import load_scenario
        from socovs_ros.nodes.runtime import resolve_case
        self.scenario = load_scenario(resolve_case(ARM_CASE))
        robot = self.scenario.robot
        params = {'scenario': ARM_CASE, 'space': 'joint', 'base_link': robot.base_link,
                  'tip_link': robot.tip_link, 'hand_eye': [0.0, 0.0, 0.05, 0.0, 0.0, 0.0], **overrides}
        super().__init__(context, **params)
        f = self.feeder
        self.joint_state_pub = f.create_publisher(JointState, 'joint_states', RELIABLE)
        self.description_pub = f.create_publisher(String, 'robot_description', c.DESCRIPTION_QOS)
        self.commands = []
        self.command_sub = f.create_subscription(Float64MultiArray, 'forward_velocity_controller/commands',
                                                 self.commands.append, RELIABLE)
        with open(robot.model_path) as urdf:
            self.description_pub.publish(String(data=urdf.read()))
        self.q = robot.initial_joints.copy()
        for _ in range(300):
            if self.command_sub.get_publisher_count() and self.joint_state_pub.get_subscription_count():
                break
            self.executor.spin_once(timeout_sec=0.01)

    def camera_pose(self):
        return self.scenario.robot.camera_pose(self.q)

    def publish_camera(self, camera=None):
        super().publish_camera(self.scenario.camera)

    def publish_view(self, T_target_camera, age=0.0, features=None, pose=True, T_camera_target=None):
        header = self.header(age)
        T_camera_target = invert_transform(T_target_camera) if T_camera_target is None else T_camera_target
        if features is None:
            features = self.scenario.camera.project(transform_points(invert_transform(T_target_camera),
                                                                     self.scenario.target_points))
        self.features_pub.publish(c.polygon_from_points(features, header))
        if pose:
            self.pose_pub.publish(c.pose_msg_from_transform(T_camera_target, header))

    def publish_joints(self, names=None, positions=None, age=0.0):
        names = list(self.scenario.robot.model.joint_names) if names is None else names
        positions = self.q.tolist() if positions is None else positions
        self.joint_state_pub.publish(JointState(header=self.header(age), name=names, position=positions))

    def feed_arm(self, seconds, integrate=True, **joint_kwargs):
        """Camera, joint states and the view of the arm every 20 ms; integrate the commanded q̇."""
        end = self.feeder.get_clock().now().nanoseconds * 1e-9 + seconds
        while self.feeder.get_clock().now().nanoseconds * 1e-9 < end:
            self.publish_camera()
            self.publish_joints(**joint_kwargs)
            self.publish_view(self.camera_pose())
            count = len(self.commands)
            self.spin(0.02)
            if integrate and len(self.commands) > count:
                self.q = self.q + 0.02 * np.array(self.commands[-1].data)

    def command_array(self):
        return np.array([m.data for m in self.commands]).reshape(-1, self.scenario.robot.model.n)


arm = harness_factory(ArmHarness)


def test_joint_space_commands_joint_velocities_inside_the_joint_speed_limits(arm):
    h = arm()
    h.feed_arm(1.0)
    assert h.state() == 'servoing' and h.values()['space'] == 'joint', h.values()['reason']
    commands = h.command_array()
    model = h.scenario.robot.model
    assert len(commands) > 10 and np.abs(commands).max() > 1e-3
    assert np.all(np.abs(commands) <= model.velocity + 1e-12)
    assert h.twists == []                                 # joint space: no twist is published
    errors = [float(c.diagnostic_values(s)['feature_error_max_px']) for s in h.statuses
              if s.message == 'servoing']
    assert errors[-1] < 0.9 * errors[0]                   # the executed joint motion reduces the error


@pytest.mark.parametrize('bad, words', [
    ({'names': ['waist', 'shoulder', 'elbow', 'wrist_pitch', 'gripper']}, 'unknown joint'),
    ({'positions': [0.0, float('nan'), 0.0, 0.0, 0.0]}, 'NaN'),
    ({'positions': [0.0, 0.1, 0.2]}, 'names but 3 positions'),
    ({'age': 5.0}, 'old'),
])
def test_bad_joint_states_are_rejected_counted_and_stop_the_arm(arm, bad, words):
    h = arm()
    h.feed_arm(0.4)
    assert h.state() == 'servoing'
    names = list(h.scenario.robot.model.joint_names)
    if 'names' in bad:
        bad = {'names': names[:4] + ['gripper']}
    count = len(h.commands)
    h.feed_arm(0.4, integrate=False, **bad)
    assert h.node.guard.counts['joint_states'] > 5 and words in h.node.guard.last_reason['joint_states']
    # from the first rejection on (the tick in flight aside) no motion, although plausible features go on
    assert h.state() == 'lost' and not np.any(h.command_array()[count + 2:])


def test_stale_joint_states_stop_the_arm(arm):
    h = arm(joint_state_timeout=0.1)
    h.feed_arm(0.4)
    assert h.state() == 'servoing'
    end = h.feeder.get_clock().now().nanoseconds * 1e-9 + 0.4
    while h.feeder.get_clock().now().nanoseconds * 1e-9 < end:     # the view goes on, the joints do not
        h.publish_camera()
        h.publish_view(h.camera_pose())
        h.spin(0.02)
    assert h.state() == 'lost' and 'joint_states are' in h.values()['reason']
    assert not np.any(h.command_array()[-3:])
