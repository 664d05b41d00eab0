"""
Experiment: how long a publish waits when the subscribing process is stopped or killed.

    .venv/bin/python bench/experiments/bench_publish_to_stopped_peer.py [--signal stop|kill]
        [--topics imu,joint_states] [--trials N] [--after-s S]

Each trial starts a subscriber process (four `Imu` topics best effort, as `imu/data`,
and four `JointState` topics reliable, as `joint_states`), waits until this process's
publishers are matched, publishes one message on each chosen topic every 5 ms (a
"round"), and after 1 s stops (SIGSTOP) or kills (SIGKILL) the subscriber, then goes on
for `--after-s` seconds. It prints, per trial, the longest round before and after the
signal and the rounds over 20 ms after it with the topics that held them, and one JSON
line at the end. The publication mode and transport are the environment's: run it with
`RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS` or `ASYNCHRONOUS`, and
`FASTDDS_BUILTIN_TRANSPORTS=UDPv4` or unset (doc/decisions/process-faults.md).

The machine is shared (2 cores): read the load printed with the figures. DDS stays
on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 29).
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '29')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from sensor_msgs.msg import Imu  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402

TOPICS = {'imu': (Imu, 'imu/data'), 'joint_states': (JointState, 'joint_states')}
COPIES = 4
ROUND_S = 0.005
SLOW_ROUND_S = 0.02


def _names(kind):
    return [f'stopped_peer/{kind}_{i}' for i in range(COPIES)]


def subscriber():
    """Subscribe to every topic of the experiment and spin until killed."""
    rclpy.init()
    node = rclpy.create_node('stopped_peer_sub')
    for kind, (msg_type, graph_topic) in TOPICS.items():
        for name in _names(kind):
            node.create_subscription(msg_type, name, lambda msg: None, qos_for(graph_topic))
    rclpy.spin(node)


def trial(node, kinds, signum, after_s):
    """Run one trial; return (worst round before, worst after, slow rounds after)."""
    pubs = [(node.create_publisher(TOPICS[k][0], name, qos_for(TOPICS[k][1])), k)
            for k in kinds for name in _names(k)]
    child = subprocess.Popen([sys.executable, __file__, '--subscriber'])
    try:
        deadline = time.monotonic() + 30.0
        while (min(p.get_subscription_count() for p, _ in pubs) < 1
               and time.monotonic() < deadline):
            rclpy.spin_once(node, timeout_sec=0.01)
        msgs = {'imu': Imu(), 'joint_states': JointState(
            name=['left', 'right'], position=[0.0, 0.0], velocity=[0.0, 0.0])}
        worst_before = worst_after = 0.0
        slow = []
        t_signal = None
        start = next_s = time.monotonic()
        while next_s < start + 1.0 + after_s:
            if t_signal is None and next_s >= start + 1.0:
                child.send_signal(signum)
                t_signal = time.monotonic()
            t0 = time.monotonic()
            held = []
            for pub, kind in pubs:
                t1 = time.monotonic()
                pub.publish(msgs[kind])
                if time.monotonic() - t1 > SLOW_ROUND_S:
                    held.append(pub.topic_name)
            round_s = time.monotonic() - t0
            if t_signal is None:
                worst_before = max(worst_before, round_s)
            else:
                worst_after = max(worst_after, round_s)
                if round_s > SLOW_ROUND_S:
                    slow.append({'t_s': round(t0 - t_signal, 3), 'round_s': round(round_s, 3),
                                 'held_by': held})
            next_s += ROUND_S
            time.sleep(max(0.0, next_s - time.monotonic()))
    finally:
        child.send_signal(signal.SIGCONT)
        child.kill()
        child.wait()
        for pub, _ in pubs:
            node.destroy_publisher(pub)
    return worst_before, worst_after, slow


def main():
    """Run the trials and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--signal', choices=('stop', 'kill'), default='stop')
    parser.add_argument('--topics', default='imu,joint_states')
    parser.add_argument('--trials', type=int, default=6)
    parser.add_argument('--after-s', type=float, default=2.0)
    parser.add_argument('--subscriber', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.subscriber:
        subscriber()
        return 0
    kinds = [k.strip() for k in args.topics.split(',') if k.strip()]
    signum = signal.SIGSTOP if args.signal == 'stop' else signal.SIGKILL
    rclpy.init()
    node = rclpy.create_node('stopped_peer_pub')
    mode = os.environ.get('RMW_FASTRTPS_PUBLICATION_MODE', '(rmw default)')
    transports = os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', '(default)')
    results = []
    try:
        for k in range(args.trials):
            before, after, slow = trial(node, kinds, signum, args.after_s)
            results.append({'worst_before_s': before, 'worst_after_s': after, 'slow': slow})
            sys.stdout.write(f'trial {k + 1}: worst round {before * 1e3:.1f} ms before, '
                             f'{after * 1e3:.1f} ms after SIG{args.signal.upper()}; '
                             f'{len(slow)} rounds > {SLOW_ROUND_S * 1e3:.0f} ms: {slow[:4]}\n')
            sys.stdout.flush()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    held = sum(1 for r in results if r['slow'])
    print(json.dumps({'signal': args.signal, 'topics': kinds, 'publication_mode': mode,
                      'transports': transports, 'trials': len(results),
                      'trials_with_a_round_over_20ms': held,
                      'worst_after_s': max((r['worst_after_s'] for r in results), default=None),
                      'load_1min': os.getloadavg()[0]}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
