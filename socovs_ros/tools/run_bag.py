"""The demo's run as a rosbag2 in MCAP, written with the rosbags library (pure Python).

rosbags writes the rosbag2 directory (metadata.yaml + <name>.mcap) with the ROS 2 Jazzy message
definitions as MCAP schemas, so `ros2 bag play`, Foxglove and PlotJuggler open it. The recorder hands
over each message as the CDR bytes it received (a raw subscription: nothing is deserialized for the
bag), stamped with its receive time as `ros2 bag record` does; the MCAP chunks are zstd-compressed
(the format's own compression, which those readers decode). Each topic's metadata holds the QoS
profiles its publishers offered (what `ros2 bag play` offers again, e.g. transient-local), and
`ros_distro` is jazzy (rosbags writes its own name there: rewritten after closing).
"""
import shutil
from pathlib import Path
from typing import Dict, Sequence

#: the distribution whose message definitions (typestore) the bag holds
ROS_DISTRO = 'jazzy'
#: rosbag2 metadata version: the older of the two rosbags writes (8, with type hashes; 9 adds fields),
#: since rosbag2 readers accept older versions, not necessarily newer ones
BAG_VERSION = 8


def bag_qos(profile):
    """The rosbags Qos of an rclpy QoSProfile (the rmw enum values are the same)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def duration(d):
        return QosTime(sec=d.nanoseconds // 1_000_000_000, nsec=d.nanoseconds % 1_000_000_000)
    return Qos(QosHistory(int(profile.history)), profile.depth, QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), duration(profile.deadline), duration(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), duration(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def type_name(msg_type) -> str:
    """'sensor_msgs/msg/Image' for the rclpy message class sensor_msgs.msg.Image."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


class RunBag:
    """A rosbag2 (MCAP) being written at `path` (a directory, replaced if it exists)."""

    def __init__(self, path: Path):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}

    def write(self, topic: str, msg_type: str, data: bytes, receive_ns: int, offered: Sequence = ()) -> None:
        """One message (CDR bytes) on `topic`; a topic's connection is added at its first message, with
        the `offered` QoS profiles (rclpy QoSProfile, its publishers')."""
        connection = self.connections.get(topic)
        if connection is None:
            connection = self.connections[topic] = self.writer.add_connection(
                topic, msg_type, typestore=self.typestore,
                offered_qos_profiles=[bag_qos(q) for q in offered])
            self.counts[topic] = 0
        self.writer.write(connection, receive_ns, data)
        self.counts[topic] += 1

    def close(self) -> None:
        self.writer.close()
        metadata = self.path / 'metadata.yaml'
        text = metadata.read_text(encoding='utf-8')
        text = text.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')
        metadata.write_text(text, encoding='utf-8')


def offered(node, topic: str, bag: RunBag) -> list:
    """The QoS profiles of the topic's publishers, looked up (on node's graph) only before the topic's
    first message is written."""
    if topic in bag.connections:
        return []
    return [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
