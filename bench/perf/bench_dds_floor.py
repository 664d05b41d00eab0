"""
Benchmark: the floor that rclpy and Fast DDS set under the lockstep graph.

    .venv/bin/python bench/perf/bench_dds_floor.py [--round-trips N] [--executors lean,single]
                                               [--quick] [--json FILE]

One lockstep sample of the sim graph is at least one round trip between two
processes: the sim publishes the sample's sensor messages, balance_controller takes
them, steps and publishes wheel_cmd, the sim takes that and advances. This bench
measures that round trip with no work on either side: an echo process (a GraphNode
on the chosen executor, `node_main.make_executor`) takes each `ping` JointState
(two wheels, the joint_states QoS) and publishes it straight back on `pong`; this
process (the same node class and executor) publishes the next ping from the pong
callback and times each round trip with time.perf_counter.

It prints the round trip's p50/p99/max (ms) and what that floor alone allows: at
200 Hz a sample is 5 ms of simulated time, so a lockstep graph can run at most
5 ms / RTT times real time even if the simulator, the estimators and the controller
took no time at all; the lockstep target, 10x, leaves 0.5 ms per sample in total
(`--quick`: 2000 round trips).
The machine is shared (2 cores): the load average is printed with each result.
DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 28).
"""

import argparse
import os
import subprocess
import sys
import time

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '28')

import perf_output  # noqa: E402 - bench/perf/perf_output.py, next to this script
import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from sensor_msgs.msg import JointState  # noqa: E402

from twowheel_ros.ros.infra.graph_node import GraphNode  # noqa: E402
from twowheel_ros.ros.infra.node_main import make_executor  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402

PERIOD_S = 0.005
TARGET_FACTOR = 10.0


def _ping_message():
    msg = JointState()
    msg.name = ['wheel_left_joint', 'wheel_right_joint']
    msg.position = [0.0, 0.0]
    msg.velocity = [0.0, 0.0]
    return msg


def _echo_main(executor_name):
    """Run the echo side until SIGINT/SIGTERM: every ping goes straight back as pong."""
    rclpy.init()
    node = GraphNode('dds_floor_echo')
    qos = qos_for('joint_states')
    pong = node.create_publisher(JointState, 'pong', qos)
    node.create_subscription(JointState, 'ping', pong.publish, qos)
    executor = make_executor(executor_name)
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class _Pinger(GraphNode):
    """Publish a ping from each pong and keep the round-trip times (s)."""

    def __init__(self, round_trips):
        super().__init__('dds_floor_ping')
        qos = qos_for('joint_states')
        self._ping = self.create_publisher(JointState, 'ping', qos)
        self.create_subscription(JointState, 'pong', self._on_pong, qos)
        self._msg = _ping_message()
        self._sent_at = None
        self._warmup = 200
        self._wanted = round_trips
        self.rtt_s = []

    def matched(self):
        return (self._ping.get_subscription_count() > 0
                and self.count_publishers('pong') > 0)

    def send(self):
        self._sent_at = time.perf_counter()
        self._ping.publish(self._msg)

    def done(self):
        return len(self.rtt_s) >= self._wanted

    def _on_pong(self, _msg):
        now = time.perf_counter()
        if self._warmup > 0:
            self._warmup -= 1
        else:
            self.rtt_s.append(now - self._sent_at)
        if not self.done():
            self.send()


def _measure(executor_name, round_trips, timeout_s=120.0):
    env = dict(os.environ)
    echo = subprocess.Popen([sys.executable, __file__, '--echo', executor_name], env=env,
                            start_new_session=True)
    rclpy.init()
    node = _Pinger(round_trips)
    executor = make_executor(executor_name)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while not node.matched():
            if time.monotonic() > deadline:
                raise RuntimeError('the echo process never matched ping/pong')
            executor.spin_once(timeout_sec=0.1)
        # A lost ping (none should be: reliable) would stall the chain: re-send then.
        node.send()
        deadline = time.monotonic() + timeout_s
        last = -1
        while not node.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
            if len(node.rtt_s) == last:
                node.send()
            last = len(node.rtt_s)
        return np.array(node.rtt_s)
    finally:
        echo.terminate()
        echo.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv=None):
    """Measure the round-trip floor per executor and print it with its ceiling."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--round-trips', type=int, default=None, help='default 5000')
    parser.add_argument('--executors', default='lean,single')
    parser.add_argument('--echo', help=argparse.SUPPRESS)
    perf_output.add_options(parser, '2000 round trips per executor')
    args = parser.parse_args(argv)
    if args.echo:
        _echo_main(args.echo)
        return 0
    args.round_trips = perf_output.quick_default(args, 'round_trips', 2000, 5000)
    figures = perf_output.Figures('bench_dds_floor', {'round_trips': args.round_trips,
                                                      'executors': args.executors})
    print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {args.round_trips} round trips '
          f'per executor; lockstep target {TARGET_FACTOR:.0f}x = '
          f'{1e3 * PERIOD_S / TARGET_FACTOR:.2f} ms per sample in all')
    for name in args.executors.split(','):
        load = os.getloadavg()[0]
        rtt_ms = 1e3 * _measure(name, args.round_trips)
        if len(rtt_ms) == 0:
            print(f'{name}: no round trip completed')
            continue
        p50, p99 = np.percentile(rtt_ms, [50, 99])
        figures.add_percentiles('round trip', rtt_ms, 'ms', group=name)
        figures.add('lockstep ceiling with zero work (p50)', 1e3 * PERIOD_S / p50, 'x', name)
        print(f'{name}: load {load:.2f}, n={len(rtt_ms)}: round trip p50 {p50:.3f} ms, '
              f'p99 {p99:.3f} ms, max {rtt_ms.max():.3f} ms -> lockstep ceiling with '
              f'zero work {1e3 * PERIOD_S / p50:.1f}x (p50)')
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
