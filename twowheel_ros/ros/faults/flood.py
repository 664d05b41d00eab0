"""
A message flood from a process of its own: `python -m twowheel_ros.ros.faults.flood`.

    python -m twowheel_ros.ros.faults.flood --namespace NS [--rate HZ] [--duration S]

Publishes zero `geometry_msgs/Twist` on `NS/cmd_vel` at up to `--rate` messages per
second for `--duration` seconds once a subscriber is matched (it prints `flooding`
then), then prints `sent N in T s` (what it achieved: Python publishes as fast as the
CPU it gets).
"""

import argparse
import os
import sys
import time

from geometry_msgs.msg import Twist
import rclpy

from twowheel_ros.ros.infra.qos import qos_for

# Messages published between clock reads: the pacing costs little per message.
_BATCH = 50
_MATCH_TIMEOUT_S = 30.0


def flood(node, rate_hz, duration_s):
    """Publish zero Twists on cmd_vel at up to `rate_hz` for `duration_s`; return (n, s)."""
    pub = node.create_publisher(Twist, 'cmd_vel', qos_for('cmd_vel'))
    deadline = time.monotonic() + _MATCH_TIMEOUT_S
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    msg = Twist()
    sent = 0
    sys.stdout.write('flooding\n')
    sys.stdout.flush()
    start = time.monotonic()
    end = start + duration_s
    now = start
    while now < end:
        for _ in range(_BATCH):
            pub.publish(msg)
        sent += _BATCH
        now = time.monotonic()
        ahead_s = sent / rate_hz - (now - start)
        if ahead_s > 0.0:
            time.sleep(ahead_s)
            now = time.monotonic()
    return sent, now - start


def main(argv=None):
    """Run the flood and print what it sent."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--namespace', required=True)
    parser.add_argument('--rate', type=float, default=10_000.0, help='messages/s (10000)')
    parser.add_argument('--duration', type=float, default=2.0, help='seconds (2)')
    args = parser.parse_args(argv)
    # A flood never leaves this machine, whoever starts it.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(args=['--ros-args', '--disable-stdout-logs'])
    node = rclpy.create_node('fault_flood', namespace=args.namespace)
    try:
        sent, took_s = flood(node, args.rate, args.duration)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    sys.stdout.write(f'sent {sent} in {took_s:.3f} s\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
