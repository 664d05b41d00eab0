"""
Benchmark: bad input on the controller's subscriptions against its control rate.

    .venv/bin/python bench/experiments/bench_bad_inputs.py [--phase-s S] [--flood-s S]
        [--flood-hz F] [--conversion]

Starts `twowheel_bringup --sim --no-trajectory` in real time (the robot balancing at
rest) and, after a quiet phase, sends three inputs, each followed by a phase of
`--phase-s` seconds: a trajectory with finite but absurd positions (1e30 rad); a
trajectory of 100 000 points; and a flood of valid, zero cmd_vel published at
`--flood-hz` (default 10 000; the rate reached is measured) for `--flood-s` seconds.
For each phase it reports the rate of wheel_cmd in 0.25 s windows of wall time (min and mean; the
loop runs at 200 Hz), the largest |pitch| of sim/state, the controller's own steps,
deadline misses, compute and period maxima from its diagnostics, and at the end its
inputs diagnostics (drops and refusals). Prints one JSON object.

With `--conversion` it only measures, in this process, what taking in a trajectory
of 10 000 points costs per point: rclpy's whole-message conversion
(deserialize_message) against the controller's point-by-point CDR reader and
conversion (ros/infra/trajectory_wire.py, control/trajectory_intake.py), best of 3.

The machine is shared (2 cores): read the load printed with the figures. DDS stays
on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 27).
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '27')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402

from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402

WINDOW_S = 0.25


def _trajectory(n_points, position_rad):
    msg = JointTrajectory()
    msg.joint_names = ['left_wheel_joint', 'right_wheel_joint']
    points = []
    for k in range(n_points):
        point = JointTrajectoryPoint(positions=[position_rad * (k > 0)] * 2)
        point.time_from_start.sec = k // 100
        point.time_from_start.nanosec = (k % 100) * 10_000_000
        points.append(point)
    msg.points = points
    return msg


class Watch:
    """The bench node: wheel_cmd arrival times, the true pitch, diagnostics."""

    def __init__(self, context):
        """Create the bench node in `context`."""
        self.node = rclpy.create_node('bench_bad_inputs', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.cmd_times = []
        self.pitch = []
        self.inputs = {}
        self.loop_reports = []
        self.node.create_subscription(Float64MultiArray, '/wheel_cmd',
                                      lambda m: self.cmd_times.append(time.monotonic()),
                                      qos_for('wheel_cmd'))
        self.node.create_subscription(JointState, '/sim/state', self._on_state,
                                      qos_for('sim/state'))
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      qos_for('diagnostics'))
        self.traj_pub = self.node.create_publisher(JointTrajectory, '/wheel_trajectory',
                                                   qos_for('wheel_trajectory'))
        self.cmd_pub = self.node.create_publisher(Twist, '/cmd_vel', qos_for('cmd_vel'))

    def _on_state(self, msg):
        index = list(msg.name).index('body_pitch_joint')
        self.pitch.append((time.monotonic(), abs(msg.position[index])))

    def _on_diag(self, msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith(': inputs'):
                self.inputs = values
            elif status.name.endswith(': control loop') and 'window_steps' in values:
                self.loop_reports.append((time.monotonic(), values))

    def spin_for(self, seconds):
        """Spin the bench node for `seconds` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def phase(self, name, start, end):
        """Return the figures of one phase between two monotonic times."""
        times = [t for t in self.cmd_times if start <= t < end]
        counts = []
        t = start
        while t + WINDOW_S <= end:
            counts.append(sum(1 for x in times if t <= x < t + WINDOW_S) / WINDOW_S)
            t += WINDOW_S
        pitch = [p for t, p in self.pitch if start <= t < end]
        # The controller's own reports that cover the phase (one per second).
        reports = [v for t, v in self.loop_reports if start < t <= end + 1.0]
        return {'phase': name, 'wheel_cmd_hz_min': min(counts) if counts else None,
                'wheel_cmd_hz_mean': len(times) / (end - start),
                'max_abs_pitch_rad': max(pitch) if pitch else None,
                'controller_steps': sum(int(v['window_steps']) for v in reports),
                'controller_deadline_misses': sum(int(v['window_deadline_misses'])
                                                  for v in reports),
                'controller_compute_max_ms': max((float(v['compute_max_ms'])
                                                  for v in reports), default=None),
                'controller_period_max_ms': max((float(v['period_max_ms'])
                                                 for v in reports), default=None)}


def measure_conversion(n_points=10_000, repeats=3):
    """Return {way: us per point} of taking in a serialized n-point trajectory."""
    # Imported here: the graph phases also run against code that has no such reader.
    from twowheel_ros.control.trajectory_intake import convert_all
    from twowheel_ros.ros.infra.trajectory_wire import CdrTrajectorySource
    data = serialize_message(_trajectory(n_points, 0.1))
    ways = {'rclpy deserialize_message': lambda: deserialize_message(data, JointTrajectory),
            'CDR reader + conversion': lambda: convert_all(CdrTrajectorySource(data))}
    out = {}
    for name, way in ways.items():
        best = float('inf')
        for _ in range(repeats):
            t0 = time.perf_counter()
            way()
            best = min(best, time.perf_counter() - t0)
        out[name] = 1e6 * best / n_points
    return out


def main(argv=None):
    """Run the phases (or the conversion measurement) and print the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--phase-s', type=float, default=4.0)
    parser.add_argument('--flood-s', type=float, default=2.0)
    parser.add_argument('--flood-hz', type=float, default=10000.0,
                        help='cmd_vel messages per second in the flood (paced in batches)')
    parser.add_argument('--conversion', action='store_true')
    args = parser.parse_args(argv)
    if args.conversion:
        print(json.dumps({'load_avg_1min': os.getloadavg()[0],
                          'us_per_point': measure_conversion()}, indent=1))
        return 0
    # Serialized here, so that publishing costs this process no time in the phase.
    huge = serialize_message(_trajectory(100_000, 0.0))
    absurd = serialize_message(_trajectory(3, 1e30))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'twowheel_ros.ros.bringup', '--sim', '--no-trajectory'],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    watch = Watch(rclpy.get_default_context())
    rows = []
    try:
        deadline = time.monotonic() + 60.0
        while len(watch.cmd_times) < 400 and time.monotonic() < deadline:
            watch.spin_for(0.1)
        t0 = time.monotonic()
        watch.spin_for(args.phase_s)
        rows.append(watch.phase('quiet', t0, time.monotonic()))
        for name, msg in (('1e30 rad trajectory', absurd),
                          ('100000-point trajectory', huge)):
            t0 = time.monotonic()
            watch.traj_pub.publish(msg)
            watch.spin_for(args.phase_s)
            rows.append(watch.phase(name, t0, time.monotonic()))
        t0 = time.monotonic()
        sent = 0
        zero = Twist()
        while time.monotonic() < t0 + args.flood_s:
            for _ in range(50):
                watch.cmd_pub.publish(zero)
            sent += 50
            watch.executor.spin_once(timeout_sec=0.0)
            # Keep to --flood-hz: wait for the time the next batch is due.
            due = t0 + sent / args.flood_hz
            while time.monotonic() < due:
                watch.executor.spin_once(timeout_sec=max(due - time.monotonic(), 0.0))
        flood_s = time.monotonic() - t0
        watch.spin_for(max(args.phase_s - flood_s, 0.5))
        row = watch.phase('cmd_vel flood', t0, time.monotonic())
        row['flood_msgs_per_s'] = sent / flood_s
        rows.append(row)
        watch.spin_for(1.5)  # the next diagnostics report
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        watch.node.destroy_node()
        rclpy.shutdown()
    print(json.dumps({'load_avg_1min': os.getloadavg()[0], 'phases': rows,
                      'controller_inputs_diagnostics': watch.inputs}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
