"""
The ROS floor of the robot graph: its nodes with their ROS work and none of their own.

    .venv/bin/python bench/perf/ros_floor_graph.py --params FILE [--node NAME | --composed]

Builds the robot graph's nodes as `twowheel_bringup` does (`composition.node_factories`:
the same names, parameters, publishers, subscriptions, services and QoS, on the
LeanExecutor), then replaces each node's timers by one at the period of its fastest
timer whose tick does only the ROS part of the node's tick: it takes every waiting
message of the node's polled inputs and drops it unread, and publishes what the node
publishes on the robot graph without a trajectory (`FLOOR_PUBLISHES`: the topics, the
ticks between two messages, the message), built once: the per-sample messages as the
bytes of the nodes' CDR templates, the others as the message objects they publish.
Composed (`--composed`, every node in this process) the timers are aligned as
`run_nodes` aligns the graph's. With neither option the four nodes run as separate
processes of this script (`--node NAME` each), as `twowheel_bringup` starts them.

What the processes take is what rclpy and DDS cost this graph on this machine: the
floor that `bench_cpu_graph.py` measures beside the graph (configurations
`floor-robot` and `floor-robot-composed`).
"""

import argparse
import os
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64

from twowheel_ros.ros import composition
from twowheel_ros.ros import graph
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.cdr_writer import Float64ArrayWire
from twowheel_ros.ros.infra.cdr_writer import ImuWire
from twowheel_ros.ros.infra.node_main import run_nodes
from twowheel_ros.ros.infra.polled_input import is_polled
from twowheel_ros.ros.infra.polled_input import take_message

# DDS stays on this machine, on a domain of its own unless the caller set one (read
# when rclpy is initialised).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '71')

VARIANT = 'robot'
STAMP = conversions.stamp_from_ns(1_000_000_000)


def _wheels_joint_states():
    # The templates the nodes pack their per-sample messages into (cdr_writer).
    return conversions.wheel_joint_state_wire().pack(STAMP, (0.0, 0.0), (0.0, 0.0))


def _imu_data():
    return ImuWire(conversions.IMU_FRAME).pack(STAMP, (0.0,) * ImuWire.VALUES)


def _wheel_cmd():
    # The label carries the sample's stamp, as the controller's does.
    return Float64ArrayWire(2).pack(conversions.wheel_cmd_label(STAMP), (0.0, 0.0))


def _payload_joint_states():
    return conversions.payload_joint_state(STAMP, 0.0, 0.0)


def _payload_target():
    return Float64(data=0.0)


def _diagnostics():
    return conversions.diagnostic_array(STAMP, [DiagnosticStatus(
        level=DiagnosticStatus.OK, name='balance_controller', message='ok')])


# Per node: (topic, ticks between two messages, the message's maker). The robot graph
# on its emulators without a trajectory publishes these (`bench_cpu_graph.py` records
# each process's messages per second, the floor's beside the graph's): the others go
# out only when heard or on a change.
FLOOR_PUBLISHES = {
    'md25_driver': (('joint_states', 1, _wheels_joint_states),),
    'sca3000_imu': (('imu/data', 1, _imu_data),),
    'linear_actuator': (('joint_states', 1, _payload_joint_states),),
    'balance_controller': (('wheel_cmd', 1, _wheel_cmd), ('payload/target', 20, _payload_target),
                           ('diagnostics', 200, _diagnostics)),
}


def _publisher(node, topic):
    name = node.resolve_topic_name(topic)
    for pub in node.publishers:
        if pub.topic_name == name:
            return pub
    raise ValueError(f'{node.get_name()} has no publisher on {name}')


def hollow(node):
    """Replace the timers of `node` (a graph node) by its ROS floor's tick; return it."""
    period_ns = min(tmr.timer_period_ns for tmr in node.timers)
    for tmr in list(node.timers):
        node.destroy_timer(tmr)
    polled = [sub for sub in node.subscriptions if is_polled(sub)]
    sends = [(_publisher(node, topic), every, make())
             for topic, every, make in FLOOR_PUBLISHES[node.get_name()]]
    ticks = [0]

    def tick():
        for sub in polled:
            # As PolledInputs.take: every waiting message, at most twice the depth.
            for _ in range(2 * max(sub.qos_profile.depth, 1)):
                if take_message(sub) is None:
                    break
        n = ticks[0]
        ticks[0] = n + 1
        for pub, every, msg in sends:
            if n % every == 0:
                pub.publish(msg)
    node.create_timer(period_ns * 1e-9, tick)
    return node


def _params_files(params):
    # As twowheel_bringup: the variant's default file first, then the given one.
    return [graph.default_params_file(VARIANT), os.path.abspath(params)]


def factories(params, names, **node_kwargs):
    """Return the factories of the named floor nodes, in start order (`node_kwargs` to each)."""
    chosen = []
    for name, factory in composition.node_factories(VARIANT, _params_files(params),
                                                    trajectory=False):
        if name in names:
            chosen.append(lambda factory=factory: hollow(factory(**node_kwargs)))
    return chosen


def _run_separate(params):
    """Start one process of this script per node, in start order; wait for them all."""
    procs = [subprocess.Popen([sys.executable, os.path.abspath(__file__), '--params', params,
                               '--node', name])
             for name in FLOOR_PUBLISHES]
    try:
        codes = [proc.wait() for proc in procs]
    except KeyboardInterrupt:
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        codes = [proc.wait() for proc in procs]
    return max(codes, default=0)


def main(argv=None):
    """Run the floor graph until SIGINT; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--params', required=True,
                        help='parameter file of the graph (the emulator transports)')
    form = parser.add_mutually_exclusive_group()
    form.add_argument('--node', choices=sorted(FLOOR_PUBLISHES),
                      help='run this node alone (one of the separate processes)')
    form.add_argument('--composed', action='store_true', help='every node in this process')
    args = parser.parse_args(argv)
    if args.node:
        return run_nodes(factories(args.params, (args.node,)), args=[])
    if args.composed:
        return run_nodes(factories(args.params, tuple(FLOOR_PUBLISHES)), args=[],
                         profile_name='composed')
    return _run_separate(args.params)


if __name__ == '__main__':
    raise SystemExit(main())
