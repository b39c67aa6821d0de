"""Hand-eye stations from a rosbag2 (MCAP or sqlite3) of joint_states, images and CameraInfo.

An image belongs to a station when the arm was at rest around it: every joint_states message within
`settle_s` before and after its stamp (header stamps) lies within `still_rad` of the joints at the
image. Consecutive images at rest at the same joints form one station: each is tracked (one tracker
over the whole bag, in order, as the feature_tracker node does), and the station's undistorted points
are the per-dot median over its images, its pose estimated from them. The bag of `socovs-calibrate
online` has exactly this shape; a bag recorded while jogging the arm by hand and pausing works too.
"""
from dataclasses import dataclass
from typing import List

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.tools.track_sources import Bag
from socovs_ros.vision.hand_eye import Station
from socovs_ros.vision.pose_estimation import estimate_pose
from socovs_ros.vision.session import TrackingSession
from socovs_ros.vision.tracker import DotTracker


@dataclass(frozen=True)
class RestRule:
    """When the arm counts as at rest around an image."""

    settle_s: float = 0.3
    still_rad: float = 2e-4
    min_images: int = 3          # a station needs this many tracked images at rest
    max_images: int = 10         # and tracks at most this many (their median is the station's)

    def validate(self) -> 'RestRule':
        if not (self.settle_s > 0.0 and self.still_rad > 0.0 and 1 <= self.min_images <= self.max_images):
            raise ConfigError(f'rest rule: settle_s, still_rad must be positive and 1 <= min_images <= '
                              f'max_images, got {self.settle_s}, {self.still_rad}, {self.min_images}, '
                              f'{self.max_images}')
        return self


def joint_series(bag: Bag, topic: str, names) -> tuple:
    """(stamps (m,), positions (m, n)) of the bag's joint_states, the joints `names` in that order; a
    message that lacks one of them is skipped."""
    connections = [c for c in bag.reader.connections if c.topic == topic]
    if not connections:
        raise ConfigError(f'--joint-topic {topic}: not in the bag')
    stamps, rows = [], []
    for connection, _, raw in bag.reader.messages(connections=connections):
        msg = bag.reader.deserialize(raw, connection.msgtype)
        index = {name: i for i, name in enumerate(msg.name)}
        if all(n in index for n in names) and len(msg.position) == len(msg.name):
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            rows.append([msg.position[index[n]] for n in names])
    if not rows:
        raise ConfigError(f'--joint-topic {topic}: no message names every joint of the chain '
                          f'({", ".join(names)})')
    order = np.argsort(stamps)
    return np.asarray(stamps)[order], np.asarray(rows, dtype=float)[order]


def _at_rest(stamps: np.ndarray, q: np.ndarray, t: float, rule: RestRule):
    """The joints at time t if the arm was at rest over [t - settle_s, t + settle_s], else None."""
    window = (stamps >= t - rule.settle_s) & (stamps <= t + rule.settle_s)
    if window.sum() < 2 or stamps[window].min() > t - 0.5 * rule.settle_s or \
            stamps[window].max() < t + 0.5 * rule.settle_s:
        return None
    here = q[int(np.argmin(np.abs(stamps - t)))]
    return here if np.abs(q[window] - here).max() <= rule.still_rad else None


def bag_stations(bag: Bag, chain, tracker: DotTracker, joint_topic: str, rule: RestRule = RestRule()):
    """(stations, joint positions of each, images read, images tracked at rest) from the bag. Only
    images at rest are tracked, at most rule.max_images per station."""
    rule.validate()
    stamps, q = joint_series(bag, joint_topic, chain.joint_names)
    session = None
    groups: List[list] = []          # [joints, [points_px, ...]]
    frames = tracked = 0
    for frame in bag.frames():
        frames += 1
        joints = None if frame.image is None else _at_rest(stamps, q, frame.stamp, rule)
        if joints is None:
            continue
        if not groups or np.abs(groups[-1][0] - joints).max() > rule.still_rad:
            groups.append([joints, []])
            tracker.reset()               # the last station's dots are no prior for this one
            session = TrackingSession(tracker)
        if len(groups[-1][1]) >= rule.max_images:
            continue
        result, _ = session.process(frame.image, frame.encoding, frame.stamp)
        tracked += 1
        if result.status == 'ok':
            groups[-1][1].append(result.points_px)
    stations, positions = [], []
    for joints, points in groups:
        if len(points) < rule.min_images:
            continue
        median = np.median(np.array(points), axis=0)
        pose = estimate_pose(median, tracker.target.points, tracker.camera)
        if pose is not None and not pose.failure:
            stations.append(Station(chain.forward(joints), pose.T_camera_target, median))
            positions.append(joints)
    return stations, positions, frames, tracked
