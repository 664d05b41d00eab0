"""
Benchmark: what taking one lockstep message costs in rclpy, as an object and raw.

    .venv/bin/python bench/perf/bench_take_cost.py [--count N] [--quick] [--json FILE]

One GraphNode publishes each of the lockstep messages (imu/data, the wheels'
joint_states, wheel_cmd, built by `conversions` as the nodes build them) to itself
and takes it with the subscription's own take (as LeanExecutor does), timing the
take with time.thread_time: once with the message class (rclpy builds the Python
message object, the default) and once raw (`raw=True`: the serialized CDR bytes).
Delivery is intra-process and the cache warm, so these are lower bounds for the
graph (`--quick`: 1000 takes per case). DDS stays on this machine (LOCALHOST) on
ROS_DOMAIN_ID (default 31).
"""

import argparse
import os
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '31')

import perf_output  # noqa: E402 - bench/perf/perf_output.py, next to this script
import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from sensor_msgs.msg import Imu  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.ros.infra import conversions  # noqa: E402
from twowheel_ros.ros.infra.graph_node import GraphNode  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402


def _messages():
    stamp = conversions.stamp_from_ns(123456789)
    return (
        ('imu/data', Imu, conversions.imu_estimate_msg(
            stamp, 'imu_link', 0.01, 0.02, 1e-5, 1e-4, (0.1, 0.0, 9.8), 0.01)),
        ('joint_states', JointState,
         conversions.wheel_joint_state(stamp, (0.1, 0.2), (0.3, 0.4))),
        ('wheel_cmd', Float64MultiArray, conversions.wheel_cmd_msg(1.0, 2.0, stamp)),
    )


def main(argv=None):
    """Time the takes and print them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--count', type=int, default=None, help='takes per case (2000)')
    perf_output.add_options(parser, '1000 takes per case')
    args = parser.parse_args(argv)
    args.count = perf_output.quick_default(args, 'count', 1000, 2000)
    figures = perf_output.Figures('bench_take_cost', {'count': args.count})
    print(f'bench_take_cost: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} '
          f'cores, {args.count} takes per case')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = GraphNode('bench_take_cost', context=context)
    try:
        for topic, msg_type, msg in _messages():
            per_take_us = {}
            for raw in (False, True):
                sub = node.create_subscription(msg_type, topic, lambda _: None,
                                               qos_for(topic), raw=raw)
                pub = node.create_publisher(msg_type, topic, qos_for(topic))
                time.sleep(0.3)
                cpu_s = 0.0
                taken = 0
                for _ in range(args.count):
                    pub.publish(msg)
                    cpu0 = time.thread_time()
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, sub.raw)
                    cpu_s += time.thread_time() - cpu0
                    taken += got is not None
                kind = 'raw bytes' if raw else 'message object'
                print(f'  {topic} ({msg_type.__name__}) as {kind}: '
                      f'{1e6 * cpu_s / args.count:.1f} us CPU per take ({taken} taken)')
                per_take_us[raw] = figures.add(f'take as {kind} (CPU)',
                                               1e6 * cpu_s / args.count, 'us', topic)
                node.destroy_subscription(sub)
                node.destroy_publisher(pub)
            figures.add('message object / raw bytes', per_take_us[False] / per_take_us[True],
                        'ratio', topic)
        figures.write(args.json)
    finally:
        node.destroy_node()
        context.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
