"""
The robot graph's ROS floor (bench/perf/ros_floor_graph.py): the graph's nodes, hollowed.

Each floor node keeps the real node's name, publishers and subscriptions, has one
timer at the real node's fastest period, sends its messages (the bytes the real nodes
send) and drains its polled inputs without reading them.
"""

import importlib.util
import os
import time

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.ros.infra.lean_executor import align_timer_phases
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.polled_input import is_polled
from twowheel_ros.ros.infra.polled_input import take_message
from twowheel_ros.ros.infra.qos import qos_for

HERE = os.path.dirname(os.path.abspath(__file__))


def _bench_module(name):
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(HERE, '..', 'bench', 'perf', f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


floor = _bench_module('ros_floor_graph')
# The robot graph with each hardware node on its in-process emulator, as the bench runs it.
EMULATORS = _bench_module('graph_process').EMULATOR_PARAMS


def test_floor_nodes_publish_the_graphs_bytes_and_drain_their_inputs(ros_context, tmp_path):
    import rclpy

    params = tmp_path / 'emulators.yaml'
    params.write_text(EMULATORS)
    names = tuple(floor.FLOOR_PUBLISHES)
    nodes = [make() for make in floor.factories(str(params), names, context=ros_context)]
    listener = rclpy.create_node('floor_listener', context=ros_context)
    executor = LeanExecutor(context=ros_context)
    got = {}
    for msg_type, topic in ((JointState, 'joint_states'), (Imu, 'imu/data'),
                            (Float64MultiArray, 'wheel_cmd')):
        listener.create_subscription(
            msg_type, topic, lambda data, topic=topic: got.setdefault(topic, []).append(data),
            qos_for(topic), raw=True)
    try:
        assert [node.get_name() for node in nodes] == list(names)
        periods = {node.get_name(): [t.timer_period_ns for t in node.timers] for node in nodes}
        assert periods == {'md25_driver': [5_000_000], 'sca3000_imu': [5_000_000],
                           'linear_actuator': [20_000_000], 'balance_controller': [5_000_000]}
        for node in nodes + [listener]:
            executor.add_node(node)
        align_timer_phases(nodes)
        deadline = time.monotonic() + 60.0
        while (min(len(got.get(topic, ())) for topic in ('joint_states', 'imu/data', 'wheel_cmd'))
               < 20 and time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.1)
        # The bytes of the nodes' templates; the actuator publishes a message object,
        # which rclpy serializes with padding that is not set.
        assert set(got['imu/data']) == {floor._imu_data()}
        assert set(got['wheel_cmd']) == {floor._wheel_cmd()}
        joints = {tuple(deserialize_message(data, JointState).name)
                  for data in got['joint_states']}
        assert floor._wheels_joint_states() in got['joint_states']
        assert joints == {tuple(floor._payload_joint_states().name),
                          tuple(deserialize_message(floor._wheels_joint_states(),
                                                    JointState).name)}
        # Right after a node's tick nothing is left on its polled inputs.
        topics = set()
        for node in nodes:
            polled = [sub for sub in node.subscriptions if is_polled(sub)]
            topics.update(sub.topic_name for sub in polled)
            next(iter(node.timers)).callback()
            assert [take_message(sub) for sub in polled] == [None] * len(polled)
        assert topics == {'/joint_states', '/imu/data', '/wheel_cmd', '/payload/target'}
    finally:
        for node in nodes:
            node.on_shutdown()
            node.destroy_node()
        listener.destroy_node()
        executor.shutdown()
