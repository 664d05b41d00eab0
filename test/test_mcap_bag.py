"""The MCAP bag writer: files that the mcap ROS 2 reader decodes back to what was sent."""

from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from twowheel_ros.ros.recording.mcap_bag import McapBag
from twowheel_ros.ros.recording.mcap_bag import message_definition_text


def test_definition_includes_every_nested_type_once():
    text = message_definition_text('nav_msgs/msg/Odometry')
    for dep in ('std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/PoseWithCovariance',
                'geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
                'geometry_msgs/Vector3'):
        assert text.count(f'MSG: {dep}\n') == 1, dep


def test_bad_type_names_are_refused():
    with pytest.raises(ValueError, match='pkg/msg/Name'):
        message_definition_text('JointState')
    with pytest.raises(LookupError, match='no_such_pkg/msg/Nothing'):
        message_definition_text('no_such_pkg/msg/Nothing')


def test_round_trip_through_the_ros2_reader(tmp_path):
    path = str(tmp_path / 'run.mcap')
    bag = McapBag(path)
    bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
    joints = JointState()
    joints.name = ['left_wheel_joint', 'right_wheel_joint']
    joints.position = [0.25, -0.5]
    joints.header.stamp.sec = 3
    bag.write('/joint_states', serialize_message(joints), 3_000_000_000)
    odom = Odometry()
    odom.pose.pose.position.x = 2.0
    odom.child_frame_id = 'base_footprint'
    bag.write('/odom', serialize_message(odom), 3_005_000_000)
    bag.close()
    assert bag.message_count == 2

    got = [(m.channel.topic, m.log_time_ns, m.ros_msg) for m in read_ros2_messages(path)]
    assert [(t, ns) for t, ns, _ in got] == [('/joint_states', 3_000_000_000),
                                             ('/odom', 3_005_000_000)]
    assert list(got[0][2].name) == ['left_wheel_joint', 'right_wheel_joint']
    assert list(got[0][2].position) == [0.25, -0.5]
    assert got[0][2].header.stamp.sec == 3
    assert got[1][2].pose.pose.position.x == 2.0
    assert got[1][2].child_frame_id == 'base_footprint'
