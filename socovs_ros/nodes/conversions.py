"""Conversions between ROS 2 messages and the numpy types of core/vision, with the checks of bad input.

Every `*_from_msg` function raises `MalformedMessage` (one line naming what is wrong) instead of
returning NaN or crashing; nodes count and log those with `InputGuard`.
"""
import math
import time
from collections import Counter
from typing import Dict, Optional

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped, TwistStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.clock import CLOCK_SKEW_S
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import transform
from socovs_ros.vision.camera_info import camera_from_calibration

#: Channels of the image encodings the tracker accepts.
IMAGE_CHANNELS = {'mono8': 1, 'bgr8': 3, 'rgb8': 3}
#: Status and ground-truth topics: reliable and deep enough that a slow recorder misses nothing.
RECORD_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: robot_state_publisher's robot_description: reliable, transient-local (latched).
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


class MalformedMessage(ValueError):
    """A message that cannot be used: wrong encoding or size, NaN, missing points, bad stamp."""


class InputGuard:
    """Counts rejected messages by kind and logs them on the node's logger, each kind throttled on its
    own (one shared throttle would let a flood of one kind hide every other)."""

    def __init__(self, logger, throttle_s: float = 2.0):
        self.logger = logger
        self.throttle_s = throttle_s
        self.counts: Counter = Counter()
        self.last_reason: Dict[str, str] = {}
        self._logged: Dict[str, float] = {}

    def reject(self, kind: str, reason: str) -> None:
        self.counts[kind] += 1
        self.last_reason[kind] = reason
        now = time.monotonic()
        if now - self._logged.get(kind, -math.inf) >= self.throttle_s:
            self._logged[kind] = now
            self.logger.warning(f'rejected {kind} ({self.counts[kind]} so far): {reason}')

    def summary(self) -> Dict[str, str]:
        """Counters as diagnostic key-values, e.g. {'rejected_image': '3'}."""
        return {f'rejected_{kind}': str(n) for kind, n in sorted(self.counts.items())}


def stamp_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    nanosec = min(int(round((seconds - sec) * 1e9)), 999_999_999)
    return Time(sec=sec, nanosec=nanosec)


def check_stamp(stamp: Time, now_s: float, max_age_s: float) -> float:
    """The stamp in seconds, or MalformedMessage when it is zero, from the future, or older than max_age_s."""
    t = stamp_to_seconds(stamp)
    if t == 0.0:
        raise MalformedMessage('header stamp is zero')
    if t > now_s + CLOCK_SKEW_S:
        raise MalformedMessage(f'header stamp {t - now_s:.3f} s in the future')
    if now_s - t > max_age_s:
        raise MalformedMessage(f'header stamp {now_s - t:.3f} s old (limit {max_age_s:.3f} s)')
    return t


def image_from_msg(msg: Image) -> np.ndarray:
    """A sensor_msgs/Image as a uint8 array (h, w) or (h, w, 3), a view of the message buffer."""
    channels = IMAGE_CHANNELS.get(msg.encoding)
    if channels is None:
        raise MalformedMessage(f'image encoding {msg.encoding!r} not supported '
                               f'(expected one of {", ".join(IMAGE_CHANNELS)})')
    h, w, step = msg.height, msg.width, msg.step
    if h == 0 or w == 0:
        raise MalformedMessage(f'image size {w}x{h} is empty')
    if step < w * channels:
        raise MalformedMessage(f'image step {step} below width*channels {w * channels}')
    if len(msg.data) != step * h:
        raise MalformedMessage(f'image data has {len(msg.data)} bytes, expected step*height = {step * h}')
    rows = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, :w * channels]
    return rows if channels == 1 else rows.reshape(h, w, channels)


def image_to_msg(image: np.ndarray, header: Header, encoding: str = 'mono8') -> Image:
    image = np.ascontiguousarray(image, dtype=np.uint8)
    msg = Image(header=header, height=image.shape[0], width=image.shape[1], encoding=encoding,
                is_bigendian=0)
    msg.step = image.shape[1] * IMAGE_CHANNELS[encoding]
    msg.data = image.tobytes()
    return msg


def camera_from_msg(msg: CameraInfo) -> PinholeCamera:
    """Intrinsics from a sensor_msgs/CameraInfo (K, and D of its distortion model)."""
    try:
        return camera_from_calibration(msg.width, msg.height, msg.k, msg.d, msg.distortion_model)
    except ConfigError as error:
        raise MalformedMessage(str(error)) from None


class CameraInfoReader:
    """camera_from_msg for a stream of CameraInfo: a message with the same size, model, D and K as the
    last one accepted is not parsed again (cameras publish one with every image). Whether the image
    contains the controller's (3.22) bounds is the servo session's rule (core.session)."""

    def __init__(self):
        self.camera: Optional[PinholeCamera] = None
        self._key = None

    def read(self, msg: CameraInfo) -> bool:
        """Update `camera` from msg; True when it changed. Raises MalformedMessage like camera_from_msg."""
        key = (msg.width, msg.height, msg.distortion_model, msg.k.tobytes(), msg.d.tobytes())
        if key == self._key:
            return False
        camera = camera_from_msg(msg)
        self._key, changed, self.camera = key, camera != self.camera, camera
        return changed


def camera_to_msg(camera: PinholeCamera, header: Header) -> CameraInfo:
    msg = CameraInfo(header=header, width=camera.width, height=camera.height,
                     distortion_model=camera.distortion_model)
    msg.d = list(camera.distortion)
    msg.k = camera.matrix.reshape(-1).tolist()
    msg.r = np.eye(3).reshape(-1).tolist()
    msg.p = np.hstack((camera.matrix, np.zeros((3, 1)))).reshape(-1).tolist()
    return msg


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    trace = np.trace(R)
    k = int(np.argmax([trace, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = np.sqrt(1.0 + trace) / 2.0
        q = np.array([(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w), w])
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        x = np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[m, m], 0.0)) / 2.0
        q = np.empty(4)
        q[i], q[j], q[m] = x, (R[j, i] + R[i, j]) / (4 * x), (R[m, i] + R[i, m]) / (4 * x)
        q[3] = (R[m, j] - R[j, m]) / (4 * x)
    return q if q[3] >= 0 else -q


def rotation_from_quaternion(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform_from_pose_msg(msg: PoseStamped) -> np.ndarray:
    """4x4 transform of a PoseStamped (the pose's frame in header.frame_id)."""
    p, q = msg.pose.position, msg.pose.orientation
    values = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
    norm = np.linalg.norm(values[3:])
    if not np.all(np.isfinite(values)) or not 0.9 < norm < 1.1:
        raise MalformedMessage('pose has a non-finite value or a non-unit quaternion')
    return transform(rotation_from_quaternion(values[3:]), values[:3])


def pose_msg_from_transform(T: np.ndarray, header: Header) -> PoseStamped:
    msg = PoseStamped(header=header)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in T[:3, 3])
    q = quaternion_from_rotation(T[:3, :3])
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return msg


def points_from_polygon(msg: PolygonStamped, expected: int) -> np.ndarray:
    """(n, 2) pixel points of a PolygonStamped with exactly `expected` finite points."""
    if len(msg.polygon.points) != expected:
        raise MalformedMessage(f'features have {len(msg.polygon.points)} points, expected {expected}')
    points = np.array([[p.x, p.y] for p in msg.polygon.points], dtype=float)
    if not np.all(np.isfinite(points)):
        raise MalformedMessage('features contain NaN or infinite coordinates')
    return points


def joint_positions_from_msg(msg: JointState, names) -> np.ndarray:
    """The positions of the joints `names`, in that order, from a sensor_msgs/JointState that names
    exactly those joints (any order), one finite position each."""
    if len(msg.position) != len(msg.name):
        raise MalformedMessage(f'joint_states: {len(msg.name)} names but {len(msg.position)} positions')
    unknown = sorted(set(msg.name) - set(names))
    if unknown:
        raise MalformedMessage(f'joint_states: unknown joint(s) {", ".join(unknown)} (the model has '
                               f'{", ".join(names)})')
    missing = [n for n in names if n not in msg.name]
    if missing or len(msg.name) != len(names):
        raise MalformedMessage(f'joint_states: joint(s) {", ".join(missing) or "repeated"} missing, '
                               f'expected {", ".join(names)}')
    index = {name: i for i, name in enumerate(msg.name)}
    q = np.array([msg.position[index[n]] for n in names], dtype=float)
    if not np.all(np.isfinite(q)):
        raise MalformedMessage('joint_states: a position is NaN or infinite')
    return q


def polygon_from_points(points_px: np.ndarray, header: Header) -> PolygonStamped:
    msg = PolygonStamped(header=header)
    msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0) for u, v in points_px]
    return msg


def twist_msg(twist: np.ndarray, stamp: Time, frame_id: str) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    lin, ang = msg.twist.linear, msg.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(v) for v in twist)
    return msg


def twist_from_msg(msg: TwistStamped) -> np.ndarray:
    lin, ang = msg.twist.linear, msg.twist.angular
    twist = np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
    if not np.all(np.isfinite(twist)):
        raise MalformedMessage('twist has a non-finite component')
    return twist


def diagnostic(name: str, level: bytes, message: str, values: Dict[str, object],
               hardware_id: str = '') -> DiagnosticStatus:
    """A DiagnosticStatus with the values as strings (floats with 6 significant digits)."""
    def text(v):
        return f'{v:.6g}' if isinstance(v, (float, np.floating)) else str(v)
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=text(v)) for k, v in values.items()])


def diagnostic_array(status: DiagnosticStatus, stamp: Time) -> DiagnosticArray:
    """A /diagnostics message of one status, stamped."""
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def diagnostic_values(msg: DiagnosticStatus) -> Dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}
