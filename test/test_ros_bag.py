"""The recorder's rosbag2 (run_bag.RunBag) on its own: a topic appears only once something publishes it,
with the QoS its publisher offered, in a bag whose metadata says jazzy.

A robot driver's `joint_states` (not published by the mock, so absent from the demo's bag) is
recorded as sent: read back with rosbags' reader, every message in order with its values.
"""
import numpy as np
import rclpy
import yaml
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from socovs_ros.tools.loop_recorder import LoopRecorder

JOINTS = ['joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5']
SENT = 20


def test_joint_states_are_recorded_when_a_robot_publishes_them(ros_domain, tmp_path):
    from sensor_msgs.msg import JointState
    recorder = LoopRecorder(ros_domain, bag=tmp_path / 'bag')
    robot = rclpy.create_node('robot', context=recorder.context)
    offered = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = robot.create_publisher(JointState, 'joint_states', offered)
    try:
        assert recorder.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)
        for k in range(SENT):
            message = JointState(name=JOINTS, position=[0.1 * k] * len(JOINTS))
            message.header.stamp = robot.get_clock().now().to_msg()
            publisher.publish(message)
            recorder.spin(0.02)
        recorder.spin(0.3)
    finally:
        robot.destroy_node()
        recorder.close()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'bag') as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {'/joint_states': 'sensor_msgs/msg/JointState'}
        received = [typestore.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
                    for _, _, data in reader.messages()]
    assert len(received) == SENT
    assert all(list(m.name) == JOINTS for m in received)
    np.testing.assert_allclose([m.position[0] for m in received], 0.1 * np.arange(SENT))

    # the metadata names the distribution and the QoS the publisher offered (for `ros2 bag play`)
    metadata = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['ros_distro'] == 'jazzy'
    [topic] = metadata['topics_with_message_count']
    [profile] = yaml.safe_load(topic['topic_metadata']['offered_qos_profiles'])
    # reliability and durability as offered (depth and history are not discovered: DDS does not share
    # them, as in `ros2 bag record`'s own metadata)
    assert profile['reliability'] == 2 and profile['durability'] == 2
