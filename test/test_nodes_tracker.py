"""feature_tracker built in-process: features in target order with the image header, lost, bad input."""
import math
import re
import time
from pathlib import Path

import cv2

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from socovs_ros.core.pose import invert_transform, transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.nodes import conversions as c
from socovs_ros.nodes.feature_tracker import FeatureTrackerNode
from socovs_ros.nodes.targets import dot_target
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.target import load_target

TARGET, SCENARIO = dot_target('case1_general', '')
CONFIG = Path(__file__).resolve().parents[1] / 'config'
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


class TrackerHarness:
    def __init__(self, context, hint, extra=()):
        self.context = context
        hinted = []
        if hint is not None:
            xyz, rpy = xyz_rpy_deg_from_transform(hint)
            hinted = [Parameter('initial_pose_hint', value=[float(v) for v in np.concatenate((xyz, rpy))])]
        self.node = FeatureTrackerNode(context=self.context, parameter_overrides=[
            Parameter('scenario', value='case1_general'), *hinted, *extra])
        self.probe = rclpy.create_node('probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.image_pub = self.probe.create_publisher(Image, 'camera/image_raw', RELIABLE)
        self.info_pub = self.probe.create_publisher(CameraInfo, 'camera/camera_info', RELIABLE)
        self.features, self.poses, self.statuses = [], [], []
        sub = self.probe.create_subscription
        subs = [sub(PolygonStamped, 'feature_tracker/features', self.features.append, RELIABLE),
                sub(PoseStamped, 'feature_tracker/target_pose', self.poses.append, RELIABLE),
                sub(DiagnosticStatus, 'feature_tracker/status', self.statuses.append, RELIABLE)]
        for _ in range(500):
            if self.image_pub.get_subscription_count() and self.info_pub.get_subscription_count() and \
                    all(s.get_publisher_count() for s in subs):
                break
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()

    def header(self, age=0.0):
        now = self.probe.get_clock().now().nanoseconds * 1e-9
        return Header(stamp=c.seconds_to_stamp(now - age), frame_id='camera_optical_frame')

    def send(self, image_msg=None, info_msg=None, T_target_camera=None, age=0.0):
        """Publish camera_info and an image (rendered at T_target_camera unless given); await the answer."""
        header = self.header(age)
        self.info_pub.publish(info_msg or c.camera_to_msg(SCENARIO.controller_camera, header))
        if image_msg is None:
            rendered = render_target(SCENARIO.camera, TARGET, invert_transform(T_target_camera))
            image_msg = c.image_to_msg(rendered.image, header)
        count = len(self.statuses) + len(self.node.guard.counts)
        self.image_pub.publish(image_msg)
        for _ in range(200):
            self.executor.spin_once(timeout_sec=0.01)
            if len(self.statuses) + sum(self.node.guard.counts.values()) > count:
                break
        self.executor.spin_once(timeout_sec=0.05)
        return header


def spin_until(h, condition, timeout=2.0) -> bool:
    for _ in range(int(timeout / 0.01)):
        if condition():
            return True
        h.executor.spin_once(timeout_sec=0.01)
    return bool(condition())


@pytest.fixture
def tracker(ros_contexts):
    made = []

    def make(hint=SCENARIO.initial_pose, extra=()):
        made.append(TrackerHarness(ros_contexts(), hint, extra))
        return made[-1]
    yield make
    for h in made:
        h.close()


def test_features_in_target_order_with_the_image_header_and_the_target_pose(tracker):
    h = tracker()
    T = SCENARIO.initial_pose
    header = h.send(T_target_camera=T)
    assert h.statuses[-1].message == 'ok', c.diagnostic_values(h.statuses[-1])
    features = h.features[-1]
    assert features.header.stamp == header.stamp and features.header.frame_id == 'camera_optical_frame'
    points = c.points_from_polygon(features, 4)
    truth = render_target(SCENARIO.camera, TARGET, invert_transform(T)).centres_undistorted_px
    np.testing.assert_allclose(points, truth, atol=0.2)
    pose = c.transform_from_pose_msg(h.poses[-1])
    assert h.poses[-1].header.stamp == header.stamp
    np.testing.assert_allclose(pose[:3, 3], invert_transform(T)[:3, 3], atol=5e-3)
    # the next frames are tracked without the hint
    moved = T @ transform_from_xyz_rpy_deg([0.005, 0.0, 0.01], [0.0, 0.0, 1.0])
    h.send(T_target_camera=moved)
    assert h.statuses[-1].message == 'ok' and len(h.features) == 2


def test_the_hint_counts_from_the_first_camera_info_not_from_the_node_start(tracker):
    # a camera that comes up seconds after the tracker (a slow driver, a cold start in CI) must find the
    # hint still valid: case 1's dots are identical, without it they stay 'ambiguous'
    h = tracker(extra=[Parameter('prior_timeout', value=0.5)])
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        h.executor.spin_once(timeout_sec=0.05)
    h.send(T_target_camera=SCENARIO.initial_pose)
    assert h.statuses[-1].message == 'ok', c.diagnostic_values(h.statuses[-1])


def test_a_dot_outside_the_image_is_lost_and_no_partial_features_are_published(tracker):
    h = tracker()
    h.send(T_target_camera=SCENARIO.initial_pose)
    assert len(h.features) == 1
    outside = transform_from_xyz_rpy_deg([0.6, 0.0, -1.5], [0.0, 0.0, 0.0])   # a column of dots off-image
    h.send(T_target_camera=outside)
    assert h.statuses[-1].message == 'lost'
    values = c.diagnostic_values(h.statuses[-1])
    assert int(values['tracked']) < 4 and values['reason']
    assert len(h.features) == 1 and len(h.poses) == 1


@pytest.mark.parametrize('bad, kind', [('encoding', 'image_encoding'), ('step', 'image'),
                                       ('truncated', 'image'), ('future', 'image_stamp'),
                                       ('far_past', 'image_stamp'), ('empty', 'image')])
def test_malformed_images_are_counted_get_a_status_and_do_not_crash(tracker, bad, kind):
    h = tracker()
    header = h.header(age={'future': -1.0, 'far_past': 10.0}.get(bad, 0.0))
    rendered = render_target(SCENARIO.camera, TARGET, invert_transform(SCENARIO.initial_pose))
    msg = c.image_to_msg(rendered.image, header)
    if bad == 'encoding':
        msg.encoding = '16UC1'
    elif bad == 'step':
        msg.step = msg.width - 1
    elif bad == 'truncated':
        msg.data = msg.data[:1000]
    elif bad == 'empty':
        msg.height = msg.width = msg.step = 0
        msg.data = b''
    h.send(image_msg=msg)
    assert h.node.guard.counts[kind] == 1 and h.features == []
    assert len(h.statuses) == 1 and h.statuses[-1].message == 'lost'        # a status for every image
    values = c.diagnostic_values(h.statuses[-1])
    assert values['reason'].startswith('rejected image: ') and values[f'rejected_{kind}'] == '1'
    if bad == 'encoding':
        assert "'16UC1'" in values['reason']
    h.send(T_target_camera=SCENARIO.initial_pose)    # still alive and tracking
    assert h.statuses[-1].message == 'ok' and len(h.features) == 1
    assert c.diagnostic_values(h.statuses[-1])[f'rejected_{kind}'] == '1'


def test_camera_info_with_zero_focal_length_is_rejected(tracker):
    h = tracker()
    info = c.camera_to_msg(SCENARIO.controller_camera, h.header())
    info.k[4] = 0.0
    h.send(info_msg=info, T_target_camera=SCENARIO.initial_pose)
    assert h.node.guard.counts['camera_info'] >= 1 and h.node.tracker is None and h.features == []
    spin_until(h, lambda: h.statuses)
    assert h.statuses[-1].message == 'lost'           # the image is answered: no camera_info yet
    values = c.diagnostic_values(h.statuses[-1])
    assert 'no valid camera_info' in values['reason'] and values['rejected_image_before_camera_info'] == '1'


@pytest.mark.parametrize('encoding', ['mono16', 'bgra8', 'bayer_rggb8', 'yuv422'])
def test_driver_encodings_are_tracked(tracker, encoding):
    """A Bayer camera (the Firefly MV's colour models), mono16, bgra8, yuv422: features as from mono8."""
    h = tracker()
    rendered = render_target(SCENARIO.camera, TARGET, invert_transform(SCENARIO.initial_pose))
    gray = rendered.image
    if encoding == 'mono16':
        pixels = gray.astype('<u2') * 257
    elif encoding == 'bgra8':
        pixels = np.dstack((gray, gray, gray, np.full_like(gray, 255)))
    elif encoding == 'yuv422':
        pixels = np.dstack((np.full_like(gray, 128), gray))        # U/V 128 (no colour), Y
    else:
        pixels = gray                                             # a grey scene: every CFA site sees it
    msg = Image(header=h.header(), height=gray.shape[0], width=gray.shape[1], encoding=encoding,
                is_bigendian=0, step=pixels.nbytes // gray.shape[0], data=pixels.tobytes())
    h.send(image_msg=msg)
    assert h.statuses[-1].message == 'ok', c.diagnostic_values(h.statuses[-1])
    points = c.points_from_polygon(h.features[-1], 4)
    np.testing.assert_allclose(points, rendered.centres_undistorted_px, atol=0.2)


def test_every_rejection_kind_is_logged_on_its_own_throttle_and_in_diagnostics(tracker):
    h = tracker()
    logged = []
    h.node.guard.logger = type('Logger', (), {'warning': lambda self, text: logged.append(text)})()
    good = render_target(SCENARIO.camera, TARGET, invert_transform(SCENARIO.initial_pose)).image
    for _ in range(3):
        bad_encoding = c.image_to_msg(good, h.header())
        bad_encoding.encoding = 'bgr16'
        h.send(image_msg=bad_encoding)
        h.send(image_msg=c.image_to_msg(good, h.header(age=10.0)))
    assert spin_until(h, lambda: len(h.statuses) == 6)
    assert len(logged) == 2 and 'image_encoding' in logged[0] and 'image_stamp' in logged[1]
    assert h.node.guard.counts == {'image_encoding': 3, 'image_stamp': 3}
    arrays = []
    h.probe.create_subscription(DiagnosticArray, '/diagnostics', arrays.append, RELIABLE)
    assert spin_until(h, lambda: arrays, 3.0)
    values = c.diagnostic_values(arrays[-1].status[0])
    assert values['images'] == '6' and values['ok_frames'] == '0'
    assert values['rejected_image_encoding'] == '3' and values['rejected_image_stamp'] == '3'


def test_status_names_the_task_and_the_camera(tracker):
    h = tracker()
    h.send(T_target_camera=SCENARIO.initial_pose)
    status = h.statuses[-1]
    assert status.name == 'feature_tracker: tracking' and status.hardware_id == 'camera_optical_frame'


def test_the_opt_in_debug_image_shows_the_found_dots(tracker):
    from rclpy.qos import qos_profile_sensor_data
    plain = tracker()
    assert plain.probe.count_publishers('feature_tracker/debug_image') == 0     # off by default
    h = tracker(extra=[Parameter('debug_image', value=True), Parameter('debug_image_rate', value=0.1)])
    images = []
    h.probe.create_subscription(Image, 'feature_tracker/debug_image', images.append, qos_profile_sensor_data)
    assert spin_until(h, lambda: h.node.debug_pubs[0].get_subscription_count() > 0)
    header = h.send(T_target_camera=SCENARIO.initial_pose)
    assert spin_until(h, lambda: images)
    debug = images[-1]
    assert debug.encoding == 'bgr8' and debug.header.stamp == header.stamp
    pixels = c.image_from_msg(debug)
    assert (debug.width, debug.height) == (SCENARIO.camera.width, SCENARIO.camera.height)
    # the green circles of the found dots and the red status text, on a grey camera image
    green = (pixels[..., 1] > 150) & (pixels[..., 0] < 60) & (pixels[..., 2] < 60)
    red = (pixels[..., 2] > 150) & (pixels[..., 0] < 60) & (pixels[..., 1] < 60)
    assert green.sum() > 4 * 20 and red.sum() > 20
    for _ in range(2):                               # at most debug_image_rate (0.1 Hz) per second
        h.send(T_target_camera=SCENARIO.initial_pose)
    spin_until(h, lambda: len(images) > 1, timeout=0.5)
    assert len(images) == 1 and len(h.features) == 3


def test_the_debug_image_shows_a_rejected_distractor_the_desired_features_and_the_bounds(tracker):
    from rclpy.qos import qos_profile_sensor_data
    from socovs_ros.vision.debug_view import COLOURS, REJECTED_HALF_SIDE_PX, REJECTION_COLOURS
    desired = [200.0, 200.0, 312.0, 200.0, 312.0, 312.0, 200.0, 312.0]
    bounds = [10.0, 20.0, 500.0, 490.0]
    h = tracker(extra=[Parameter('debug_image', value=True), Parameter('debug_image_bounds', value=bounds),
                       Parameter('debug_desired_features', value=desired)])
    images = []
    h.probe.create_subscription(Image, 'feature_tracker/debug_image', images.append, qos_profile_sensor_data)
    assert spin_until(h, lambda: h.node.debug_pubs[0].get_subscription_count() > 0)
    frame = render_target(SCENARIO.camera, TARGET, invert_transform(SCENARIO.initial_pose)).image.copy()
    cv2.circle(frame, (440, 440), 15, 40, -1, cv2.LINE_AA)      # a fifth dot: not one of the target's
    h.send(image_msg=c.image_to_msg(frame, h.header()))
    assert h.statuses[-1].message == 'ok', c.diagnostic_values(h.statuses[-1])
    assert spin_until(h, lambda: images)
    pixels = c.image_from_msg(images[-1])
    r = REJECTED_HALF_SIDE_PX
    extra = np.all(pixels == np.array(REJECTION_COLOURS['extra'], np.uint8), axis=2)
    assert extra[440 - r:440 + r + 1, 440 - r].all() and not extra[:300].any()
    magenta = np.all(pixels == np.array(COLOURS['desired'], np.uint8), axis=2)
    for u, v in np.reshape(desired, (4, 2)).astype(int):
        assert magenta[v - 7:v + 8, u - 7:u + 8].sum() >= 12
    yellow = np.all(pixels == np.array(COLOURS['bounds'], np.uint8), axis=2)
    assert yellow[20, 100:400].all() and yellow[100:400, 500].all() and not yellow[25:480, 15:495].any()
    # a bad overlay is refused with its reason; the node keeps publishing
    result = h.node.set_parameters([Parameter('debug_image_bounds', value=[10.0, 20.0, 5.0, 490.0])])[0]
    assert not result.successful and 'u_min < u_max' in result.reason
    h.send(T_target_camera=SCENARIO.initial_pose)
    assert h.statuses[-1].message == 'ok'


def test_a_tracker_option_changes_what_is_found_live_and_a_bad_value_is_refused(tracker):
    """The paper's target of four dot sizes (20-32 px across here: 310-800 px²), found by size without a
    prior (prior_timeout 0): min_area_px 500 leaves fewer than four, lost; 12 finds all four."""
    crs = CONFIG / 'targets' / 'crs_a255_dots.yaml'
    target = load_target(crs)
    T_camera_target = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [10, 5, 20])
    frame = render_target(SCENARIO.camera, target, T_camera_target).image

    def send():
        h.send(image_msg=c.image_to_msg(frame, h.header()))
        return h.statuses[-1].message, c.diagnostic_values(h.statuses[-1])['reason']

    options = [Parameter('target_file', value=str(crs)), Parameter('prior_timeout', value=0.0),
               Parameter('min_area_px', value=500.0)]
    h = tracker(hint=None, extra=options)
    status, reason = send()
    assert status == 'lost' and re.search('found [123] dot-like blobs for 4', reason), reason
    assert all(r.successful for r in h.node.set_parameters([Parameter('min_area_px', value=12.0)]))
    assert send()[0] == 'ok'
    assert send()[0] == 'ok'                   # tracking: the windows, not a detection
    assert all(r.successful for r in h.node.set_parameters([Parameter('min_area_px', value=500.0)]))
    assert send()[0] == 'lost'                 # the track restarts: the option applies at once
    for bad, why in ((Parameter('min_area_px', value=-1.0), 'out of range'),
                     (Parameter('block_size', value=10), 'block_size: expected an odd integer'),
                     (Parameter('pose_method', value='dlt'), 'pose_method: expected one of')):
        result = h.node.set_parameters([bad])[0]
        assert not result.successful and why in result.reason, result.reason
    assert h.node.get_parameter('min_area_px').value == 500.0 and send()[0] == 'lost'   # still running
    assert all(r.successful for r in h.node.set_parameters([Parameter('min_area_px', value=12.0)]))
    assert send()[0] == 'ok'


def test_an_out_of_range_or_misspelt_option_at_start_up_is_one_line(ros_contexts):
    from socovs_ros.core.errors import ConfigError
    context = ros_contexts()
    for override, message in ((Parameter('max_axis_ratio', value=0.5), 'max_axis_ratio'),
                              (Parameter('min_aera_px', value=30.0), "did you mean 'min_area_px'")):
        with pytest.raises(ConfigError, match=message):
            FeatureTrackerNode(context=context, parameter_overrides=[
                Parameter('scenario', value='case1_general'), override])


def test_the_compressed_debug_image_is_the_same_drawing_as_jpeg(tracker):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CompressedImage
    h = tracker(extra=[Parameter('debug_image', value=True)])
    raw, jpeg = [], []
    h.probe.create_subscription(CompressedImage, 'feature_tracker/debug_image/compressed', jpeg.append,
                                qos_profile_sensor_data)
    assert spin_until(h, lambda: h.node.debug_pubs[1].get_subscription_count() > 0)
    h.send(T_target_camera=SCENARIO.initial_pose)
    assert spin_until(h, lambda: jpeg) and jpeg[-1].format == 'bgr8; jpeg compressed bgr8'
    assert h.node.debug_pubs[0].get_subscription_count() == 0     # the raw one is not drawn for nobody
    h.probe.create_subscription(Image, 'feature_tracker/debug_image', raw.append, qos_profile_sensor_data)
    assert spin_until(h, lambda: h.node.debug_pubs[0].get_subscription_count() > 0)
    h.node.last_debug = -math.inf
    h.send(T_target_camera=SCENARIO.initial_pose)
    assert spin_until(h, lambda: raw and len(jpeg) > 1)
    decoded = cv2.imdecode(np.frombuffer(bytes(jpeg[-1].data), np.uint8), cv2.IMREAD_COLOR).astype(int)
    assert raw[-1].header.stamp == jpeg[-1].header.stamp
    assert np.abs(decoded - c.image_from_msg(raw[-1]).astype(int)).mean() < 2.0
