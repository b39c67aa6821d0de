"""feature_tracker: the dot target's image points and pose in every camera image.

Subscribes `camera/image_raw` (sensor_msgs/Image, mono8 / bgr8 / rgb8, sensor-data QoS) and
`camera/camera_info` (the intrinsics: never parameters). For each image whose every target point is
found it publishes, with the image's header, `~/features` (PolygonStamped: one point (u, v, 0) per
target point, in target order, undistorted pixels) and `~/target_pose` (PoseStamped: the target in
the camera optical frame). A partial detection is never published as features. `~/status`
(diagnostic_msgs/DiagnosticStatus) follows every image: message 'ok' or 'lost', and key-values stamp
(the image stamp, s), received (when the image arrived, s), reason, tracked (points found), lost
(their indices), reprojection_error_px, time_ms, and the counters of rejected messages.
"""
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from socovs_ros.core.pose import invert_transform
from socovs_ros.nodes.conversions import (RECORD_QOS, CameraInfoReader, InputGuard, MalformedMessage,
                                          check_stamp, diagnostic, image_from_msg, polygon_from_points,
                                          pose_msg_from_transform)
from socovs_ros.nodes.parameters import LiveParameters, Spec, declare, pose_parameter
from socovs_ros.nodes.runtime import run
from socovs_ros.nodes.targets import dot_target
from socovs_ros.vision.tracker import DotTracker

OUTPUT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)

SPECS = (
    Spec('scenario', '', "scenario file or case name (config/cases) whose target is tracked", read_only=True),
    Spec('target_file', '', 'target model file (points, dot diameters, polarity); replaces the scenario\'s',
         read_only=True),
    Spec('initial_pose_hint', Parameter.Type.DOUBLE_ARRAY, '[x, y, z, roll, pitch, yaw_deg]: T_target_camera '
         'roughly at start-up, to order dots of identical sizes (the operator\'s initialisation); '
         'unset: none',
         read_only=True),
    Spec('max_image_age', 0.5, 'images older than this (s, by header stamp) are dropped', (0.001, 60.0)),
)


class FeatureTrackerNode(Node):
    NAME = 'feature_tracker'

    def __init__(self, **node_kwargs):
        super().__init__(self.NAME, **node_kwargs)
        self.guard = InputGuard(self.get_logger())
        fixed = declare(self, [s for s in SPECS if s.read_only])
        self.target, _ = dot_target(fixed['scenario'], fixed['target_file'])
        hint = pose_parameter(fixed['initial_pose_hint'], 'initial_pose_hint')
        #: T_camera_target given to the tracker when it has no track: the hint, then the last good pose
        self.prior = None if hint is None else invert_transform(hint)
        self.tracking = False
        self.params = LiveParameters(self, [s for s in SPECS if not s.read_only], dict, lambda values: None)
        self.camera_info = CameraInfoReader()
        self.tracker = None
        self.features_pub = self.create_publisher(PolygonStamped, '~/features', OUTPUT_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, '~/target_pose', OUTPUT_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status', RECORD_QOS)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_camera_info,
                                 qos_profile_sensor_data)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, qos_profile_sensor_data)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            if not self.camera_info.read(msg):
                return
        except MalformedMessage as error:
            self.guard.reject('camera_info', str(error))
            return
        if self.tracker is None:
            self.tracker = DotTracker(self.target, self.camera_info.camera)
        else:
            self.tracker.set_camera(self.camera_info.camera)

    def _on_image(self, msg: Image) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        try:
            stamp = check_stamp(msg.header.stamp, now, self.params.values['max_image_age'])
            image = image_from_msg(msg)
        except MalformedMessage as error:
            self.guard.reject('image', str(error))
            return
        if self.tracker is None:
            self.guard.reject('image', 'no valid camera_info yet')
            return
        result = self.tracker.process(image, msg.encoding, pose_hint=None if self.tracking else self.prior)
        ok = result.status == 'ok' and result.pose is not None and not result.lost.any()
        self.tracking = ok
        if ok:   # publish first: the controller waits for these, the status can follow
            self.prior = result.pose.T_camera_target
            self.pose_pub.publish(pose_msg_from_transform(result.pose.T_camera_target, msg.header))
            self.features_pub.publish(polygon_from_points(result.points_px, msg.header))
        lost = [int(i) for i in np.flatnonzero(result.lost)]
        values = {'stamp': f'{stamp:.9f}', 'received': f'{now:.9f}',
                  'reason': result.reason if ok else f'{result.status}: {result.reason}',
                  'tracked': len(self.target.points) - len(lost),
                  'lost': ' '.join(map(str, lost)), 'time_ms': float(result.time_ms),
                  'reprojection_error_px': float('nan') if result.pose is None
                  else float(result.pose.reprojection_error_px), **self.guard.summary()}
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        self.status_pub.publish(diagnostic(self.get_fully_qualified_name(), level, 'ok' if ok else 'lost',
                                           values))


def main(args=None):
    sys.exit(run(FeatureTrackerNode, args))


if __name__ == '__main__':
    main()
