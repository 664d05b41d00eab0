"""
Benchmark: CPU of one publish, as a message object and as CDR bytes.

    .venv/bin/python bench/perf/bench_publish_cost.py [--count N] [--period S] [--quick]
        [--json FILE]

For each message the graph publishes every sample (the wheels' joint_states,
imu/data, wheel_cmd), publishes N of them on a topic nobody subscribes to, one every
`--period` s (default 0.005, as the 200 Hz graph does: a tight loop keeps everything
in the caches and measures a fraction of it), and reports the median thread CPU
per publish over 3 rounds, the two ways taking turns: the message object
filled again by its `conversions` function and handed to `Publisher.publish` (rclpy
converts it to C, the rmw serializes it), and the same message packed by
`cdr_writer` into bytes (`publish` then hands them to the rmw as they are). Without a
subscriber the rmw sends nothing, so the difference is the conversion alone
(`--quick`, make bench: 100 publishes per round). DDS
stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 74).
"""

import argparse
import os
import statistics
import time

import perf_output  # bench/perf/perf_output.py, next to this script

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '74')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from sensor_msgs.msg import Imu  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.ros.infra import conversions  # noqa: E402
from twowheel_ros.ros.infra.cdr_writer import Float64ArrayWire  # noqa: E402
from twowheel_ros.ros.infra.cdr_writer import ImuWire  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402

STAMP = conversions.stamp_from_ns(1_000_000_002)
ANGLES = (0.1, 0.2)
RATES = (0.3, 0.4)
TILT = (0.01, 0.02, 1e-6, 1e-4, (0.1, 0.0, 9.8), 1e-3)


def _cases():
    """Return {name: (msg type, qos topic, publish-an-object, publish-bytes factory)}."""
    joint_wire = conversions.wheel_joint_state_wire()
    imu_wire = ImuWire(conversions.IMU_FRAME)
    cmd_wire = Float64ArrayWire(2)
    label = conversions.wheel_cmd_label(STAMP)
    return {
        'joint_states (wheels)': (
            JointState, 'joint_states',
            lambda msg: conversions.wheel_joint_state(STAMP, ANGLES, RATES, msg=msg),
            lambda: joint_wire.pack(STAMP, ANGLES, RATES)),
        'imu/data': (
            Imu, 'imu/data',
            lambda msg: conversions.imu_estimate_msg(STAMP, conversions.IMU_FRAME, *TILT,
                                                     msg=msg),
            lambda: imu_wire.pack(STAMP, conversions.imu_estimate_values(*TILT))),
        'wheel_cmd': (
            Float64MultiArray, 'wheel_cmd',
            lambda msg: conversions.wheel_cmd_msg(1.0, -1.0, STAMP, msg=msg),
            lambda: cmd_wire.pack(label, (1.0, -1.0))),
    }


def _cpu_us(publish, count, period_s):
    """Return the thread CPU (us) per call of `publish`, called every `period_s`."""
    cpu_s = 0.0
    for _ in range(count):
        cpu0 = time.thread_time()
        publish()
        cpu_s += time.thread_time() - cpu0
        time.sleep(period_s)
    return 1e6 * cpu_s / count


def main(argv=None):
    """Publish every case both ways and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--count', type=int, default=None,
                        help='publishes per round (default 300)')
    perf_output.add_options(parser, '100 publishes per round')
    parser.add_argument('--period', type=float, default=0.005,
                        help='s between publishes (default 0.005)')
    args = parser.parse_args(argv)
    args.count = perf_output.quick_default(args, 'count', 100, 300)
    figures = perf_output.Figures('bench_publish_cost', {'count': args.count,
                                                         'period_s': args.period})
    rclpy.init()
    node = rclpy.create_node('bench_publish_cost')
    try:
        print(f'load average {os.getloadavg()[0]:.2f}; no subscriber, CPU per publish')
        print('| message | object filled and published, us | CDR bytes packed and '
              'published, us | object / bytes |')
        print('|---|---|---|---|')
        for name, (msg_type, topic, fill, pack) in _cases().items():
            # A topic of its own: no graph node can be listening on it.
            pub = node.create_publisher(msg_type, f'bench_publish_cost/{topic}',
                                        qos_for(topic))
            msg = fill(None)
            rounds = [(_cpu_us(lambda: pub.publish(fill(msg)), args.count, args.period),
                       _cpu_us(lambda: pub.publish(pack()), args.count, args.period))
                      for _ in range(3)]
            object_us = statistics.median(r[0] for r in rounds)
            bytes_us = statistics.median(r[1] for r in rounds)
            print(f'| {name} | {object_us:.1f} | {bytes_us:.1f} | '
                  f'{object_us / bytes_us:.2f} |')
            figures.add('publish as a message object (CPU)', object_us, 'us', name)
            figures.add('publish as CDR bytes (CPU)', bytes_us, 'us', name)
            figures.add('message object / CDR bytes', object_us / bytes_us, 'ratio', name)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
