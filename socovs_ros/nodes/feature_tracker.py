"""feature_tracker: the target's image points and pose in every camera image.

The target (`target_file`, else the `scenario`'s) is dots (vision.tracker) or one fiducial marker
(`fiducial:` target files: vision.fiducial_tracker, its 4 corners the points; the same outputs, statuses
and pose check; only the image and pose options apply to it).

Subscribes `camera/image_raw` (sensor_msgs/Image, sensor-data QoS; mono8, mono16, bgr8, rgb8, bgra8,
rgba8, bayer_{rggb,bggr,gbrg,grbg}8, yuv422, yuv422_yuy2, converted to mono8 as cv_bridge does:
`vision.encodings`) and `camera/camera_info` (the intrinsics: never parameters). For each image whose
every target point is found it publishes, with the image's header, `~/features` (PolygonStamped: one
point (u, v, 0) per target point, in target order, undistorted pixels) and `~/target_pose`
(PoseStamped: the target in the camera optical frame). A partial detection is never published as
features. `~/status` (diagnostic_msgs/DiagnosticStatus) follows EVERY image, rejected or not: message
'ok' or 'lost', and key-values stamp (the image stamp, s; nan when the stamp itself was refused),
received (when the image arrived, s), reason, tracked (points found), lost (their indices),
reprojection_error_px, time_ms, prior (what ordered the dots: previous_frame, hint, previous (the last
good pose), none), and the
counters of rejected messages by kind. `/diagnostics` (DiagnosticArray) at 1 Hz: the last status with
the counters of images, ok frames and rejections. Each kind of rejection is logged, throttled on its own.
Both statuses are named `feature_tracker: tracking` (the `node: task` convention of
diagnostic_aggregator) with hardware_id the camera's frame_id (from its CameraInfo).

`~/debug_image` (sensor_msgs/Image bgr8, sensor-data QoS, the image's header) and
`~/debug_image/compressed` (sensor_msgs/CompressedImage, JPEG, as image_transport's compressed
transport: what to record, docs/demo.md), opt-in with
`debug_image: true`, drawn only while something subscribes and at most `debug_image_rate` per
second: the frame with each found dot circled and numbered, the model reprojected from the pose, the
blobs the frame did not use as dots with why (colour-coded), the status with its reason, and, when the
`debug_desired_features` (s*) and `debug_image_bounds` ((3.22)) parameters are given (the tracker does
not know the goal: give it the controller's), those too (vision.debug_view); view it in rqt_image_view
or Foxglove.

The tracker's options (vision.tracker.TrackerOptions: detection thresholds, dot size and shape limits,
measurement, occlusion tolerance, pose) are parameters of the same names (core.schema.TRACKER,
vision.tracker_parameters), all live: a change is validated (its range, the options together, the
target) and takes effect at the next image (the track restarts from the last good pose, so the
detection options apply at once); a refused one leaves the old value, and the node runs on.

Reacquisition (`vision.session.TrackingSession`): the dots are ordered by a prior only while it is
recent (`prior_timeout`): the `initial_pose_hint` for that long after the first CameraInfo, the last
good pose for that long after it was measured. After a restart or a longer loss the dots are detected
from scratch (by size, for a target of distinct dot sizes; identical dots then stay 'ambiguous' rather
than guessed).
"""
import math
import sys
from dataclasses import asdict

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from socovs_ros.core.pose import invert_transform
from socovs_ros.core.schema import TRACKER
from socovs_ros.core.settings import pose_parameter
from socovs_ros.nodes.conversions import (RECORD_QOS, CameraInfoReader, InputGuard, MalformedMessage,
                                          check_stamp, diagnostic, diagnostic_array, diagnostic_values,
                                          image_to_msg,
                                          polygon_from_points, pose_msg_from_transform)
from socovs_ros.nodes.parameters import LiveParameters, declare
from socovs_ros.nodes.runtime import run
from socovs_ros.nodes.targets import dot_target
from socovs_ros.vision.debug_view import check_overlays, debug_image
from socovs_ros.vision.encodings import ENCODINGS, ImageFormatError, image_from_buffer
from socovs_ros.vision.fiducial_tracker import make_tracker
from socovs_ros.vision.session import TrackingSession
from socovs_ros.vision.tracker import TrackerOptions
from socovs_ros.vision.tracker_parameters import tracker_options

OUTPUT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_PERIOD_S = 1.0
DEBUG_JPEG_QUALITY = 90


class FeatureTrackerNode(Node):
    NAME = 'feature_tracker'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in TRACKER if s.read_only])
        self.target, _ = dot_target(fixed['scenario'], fixed['target_file'])
        hint = pose_parameter(fixed['initial_pose_hint'], 'initial_pose_hint')
        self.hint = None if hint is None else invert_transform(hint)      # T_camera_target
        self.params = LiveParameters(self, [s for s in TRACKER if not s.read_only], self._options,
                                     self._apply_options)
        self.camera_info = CameraInfoReader()
        self.tracker, self.session = None, None
        self.counts = {'images': 0, 'ok': 0}
        self.last_status = None
        self.hardware_id = ''              # the camera's frame_id, from its CameraInfo
        self.debug_pubs = (self.create_publisher(Image, '~/debug_image', qos_profile_sensor_data),
                           self.create_publisher(CompressedImage, '~/debug_image/compressed',
                                                 qos_profile_sensor_data)) if fixed['debug_image'] else ()
        self.last_debug = -math.inf
        self.features_pub = self.create_publisher(PolygonStamped, '~/features', OUTPUT_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, '~/target_pose', OUTPUT_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', RECORD_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', RECORD_QOS)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                 qos_profile_sensor_data)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, qos_profile_sensor_data)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

    def _options(self, values: dict) -> TrackerOptions:
        """The tracker's options from the parameters (ConfigError: the set is refused); the debug
        overlays checked."""
        check_overlays(values['debug_desired_features'], values['debug_image_bounds'],
                       len(self.target.points))
        return tracker_options(values, self.target)

    def _apply_options(self, options: TrackerOptions) -> None:
        """New options take effect at the next image: the track restarts (from the last good pose, within
        prior_timeout), so that the detection options apply at once."""
        if self.tracker is not None and options != self.tracker.options:
            self.tracker.set_options(options)
            self.tracker.reset()

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self.hardware_id = msg.header.frame_id
        try:
            if not self.camera_info.read(msg):
                return
        except MalformedMessage as error:
            self.guard.reject('camera_info', str(error))
            return
        if self.tracker is None:
            self.tracker = make_tracker(self.target, self.camera_info.camera, **asdict(self.params.settings))
            # the hint is valid for prior_timeout from the first calibration, not from the node's start:
            # a camera driver (or the mock) that comes up seconds later must not find it expired
            self.session = TrackingSession(self.tracker, self.hint, self._now())
        else:
            self.tracker.set_camera(self.camera_info.camera)

    def _read(self, msg: Image, now: float):
        """(image array, stamp s, '') of a usable image, or (None, stamp or nan, reason) after rejecting it
        (counted by kind: image_stamp, image_encoding, image, image_before_camera_info)."""
        try:
            stamp = check_stamp(msg.header.stamp, now, self.params.values['max_image_age'])
        except MalformedMessage as error:
            self.guard.reject('image_stamp', str(error))
            return None, math.nan, str(error)
        kind = 'image' if msg.encoding in ENCODINGS else 'image_encoding'
        try:
            image = image_from_buffer(msg.data, msg.width, msg.height, msg.step, msg.encoding,
                                      msg.is_bigendian)
        except ImageFormatError as error:
            self.guard.reject(kind, str(error))
            return None, stamp, str(error)
        if self.tracker is None:
            reason = 'no valid camera_info yet'
            self.guard.reject('image_before_camera_info', reason)
            return None, stamp, reason
        return image, stamp, ''

    def _on_image(self, msg: Image) -> None:
        now = self._now()
        self.counts['images'] += 1
        image, stamp, reason = self._read(msg, now)
        if image is None:
            self._publish_status(False, f'rejected image: {reason}', stamp, now, {})
            return
        result, prior = self.session.process(image, msg.encoding, now, self.params.values['prior_timeout'])
        ok = self.session.tracking
        if ok:   # publish first: the controller waits for these, the status can follow
            self.counts['ok'] += 1
            self.pose_pub.publish(pose_msg_from_transform(result.pose.T_camera_target, msg.header))
            self.features_pub.publish(polygon_from_points(result.points_px, msg.header))
        lost = [int(i) for i in np.flatnonzero(result.lost)]
        values = {'tracked': len(self.target.points) - len(lost), 'lost': ' '.join(map(str, lost)),
                  'time_ms': float(result.time_ms),
                  'reprojection_error_px': float('nan') if result.pose is None
                  else float(result.pose.reprojection_error_px),
                  'prior': prior}
        self._publish_status(ok, result.reason if ok else f'{result.status}: {result.reason}', stamp, now,
                             values)
        self._publish_debug(image, result, msg.header, now)

    def _publish_debug(self, image: np.ndarray, result, header, now: float) -> None:
        """~/debug_image (bgr8) and ~/debug_image/compressed (JPEG), each when enabled and subscribed, at
        most debug_image_rate per second."""
        values = self.params.values
        wanted = [p for p in self.debug_pubs if p.get_subscription_count() > 0]
        if not wanted or now - self.last_debug < 1.0 / values['debug_image_rate']:
            return
        self.last_debug = now
        drawn = debug_image(image, result, self.tracker, values['debug_desired_features'] or None,
                            values['debug_image_bounds'] or None)
        for publisher in wanted:
            publisher.publish(image_to_msg(drawn, header, 'bgr8') if publisher is self.debug_pubs[0]
                              else _jpeg_msg(drawn, header))

    def _publish_status(self, ok: bool, reason: str, stamp: float, now: float, values: dict) -> None:
        values = {'stamp': f'{stamp:.9f}', 'received': f'{now:.9f}', 'reason': reason,
                  **{'tracked': 0, 'lost': ' '.join(map(str, range(len(self.target.points)))),
                     'time_ms': float('nan'), 'reprojection_error_px': float('nan'), 'prior': 'none'},
                  **values, **self.guard.summary()}
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        self.last_status = diagnostic(self._status_name(), level, 'ok' if ok else 'lost', values,
                                      self.hardware_id)
        self.status_pub.publish(self.last_status)

    def _status_name(self) -> str:
        return f'{self.get_name()}: tracking'

    def _publish_diagnostics(self) -> None:
        counters = {'images': self.counts['images'], 'ok_frames': self.counts['ok'], **self.guard.summary()}
        if self.last_status is None:
            status = diagnostic(self._status_name(), DiagnosticStatus.WARN, 'waiting',
                                {'reason': 'no image yet', **counters}, self.hardware_id)
        else:
            last = self.last_status
            status = diagnostic(last.name, last.level, last.message, {**diagnostic_values(last), **counters},
                                last.hardware_id)
        self.diagnostics_pub.publish(diagnostic_array(status, self.get_clock().now().to_msg()))


def _jpeg_msg(image: np.ndarray, header) -> CompressedImage:
    """A bgr8 image as image_transport's compressed transport sends it (what rqt_image_view's compressed
    plugin and Foxglove decode): about 20 times smaller than raw, so recording it does not flood DDS."""
    _, data = cv2.imencode('.jpg', image, [cv2.IMWRITE_JPEG_QUALITY, DEBUG_JPEG_QUALITY])
    return CompressedImage(header=header, format='bgr8; jpeg compressed bgr8', data=data.tobytes())


def main(args=None):
    sys.exit(run(FeatureTrackerNode, args))


if __name__ == '__main__':
    main()
