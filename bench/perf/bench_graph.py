"""
Benchmark of the node graph: loop jitter, sensor-to-command latency, lockstep speed.

    .venv/bin/python bench/perf/bench_graph.py [--seconds S] [--executors lean,single]
                                          [--parts jitter,latency,lockstep,headless]
                                          [--quick] [--json FILE]

Three measurements, each with the balance_controller executable as its own process
(its executor chosen by TWOWHEEL_EXECUTOR, node_main.make_executor) and a bench
node in this process (SingleThreadedExecutor):

1. control loop period jitter at 200 Hz: balance_controller in timer mode on the
   system clock, fed by the bench with joint_states + imu/data at 200 Hz; the
   periods are the controller's own wall-clock step periods, as it reports them in
   balance_controller/state (`step_period_wall_s`). Jitter = |period - 5 ms|.
2. sensor-to-command latency: balance_controller in lockstep mode (one step per
   sample); the bench publishes joint_states + imu/data stamped with the system
   time and takes, for each wheel_cmd (which names its sample's stamp), receive
   time - stamp: two DDS hops plus the controller's step.
3. lockstep real-time factor of the whole sim graph (`twowheel_bringup --sim
   --lockstep --scenario step`): simulated seconds per wall second over a window
   after start-up, from the stamps of sim/state; and the headless runner's factor
   for the same scenario (`scenario_runner.run_scenario`, io='rig') for reference.
   It also reports the CPU time (all threads) that the sim and balance_controller
   processes spend per control period, which the machine's load disturbs less than
   the wall-clock factor.

Targets: p99 jitter < 1 ms, p99 latency < 2 ms, lockstep >= 10x. The machine is
shared (2 cores): run it when it is quiet, and read the load printed (`--quick`: 4 s
windows).
DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 27).
"""

import argparse
import math
import os
import subprocess
import sys
import time

import graph_process  # bench/perf/graph_process.py, next to this script
import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '27')

import perf_output  # noqa: E402 - bench/perf/perf_output.py, next to this script
import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.control.period import CONTROL_PERIOD_S  # noqa: E402
from twowheel_ros.model.vehicle import default_vehicle_params  # noqa: E402
from twowheel_ros.ros import bringup  # noqa: E402
from twowheel_ros.ros.balance_controller_node import state_fields  # noqa: E402
from twowheel_ros.ros.infra import conversions  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402
from twowheel_ros.scenarios.catalogue import build_scenario  # noqa: E402
from twowheel_ros.scenarios.runner import run_scenario  # noqa: E402

PERIOD_S = CONTROL_PERIOD_S
# The processes of the lockstep graph whose CPU time per sample is reported.
CPU_NODES = ('sim', 'balance_controller')
DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def _pct(values, q):
    return float(np.percentile(values, q)) if len(values) else math.nan


def _start(argv, executor):
    env = dict(os.environ)
    env['TWOWHEEL_EXECUTOR'] = executor
    env['PYTHONUNBUFFERED'] = '1'
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


class SensorFeed:
    """The bench node: fake upright-at-rest sensors in, wheel_cmd and state out."""

    def __init__(self, context):
        """Create publishers and subscriptions in `context`."""
        self.node = rclpy.create_node('bench_graph', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.joint_pub = self.node.create_publisher(JointState, '/joint_states',
                                                    qos_for('joint_states'))
        self.imu_pub = self.node.create_publisher(Imu, '/imu/data', qos_for('imu/data'))
        self.latencies = []
        self.states = []
        self.node.create_subscription(Float64MultiArray, '/wheel_cmd', self._on_cmd, DEEP)
        self.node.create_subscription(
            Float64MultiArray, '/balance_controller/state',
            lambda m: self.states.append(state_fields(m)), DEEP)

    def _on_cmd(self, msg):
        now_ns = time.time_ns()
        sample_ns = conversions.wheel_cmd_sample_ns(msg)
        if sample_ns is not None:
            self.latencies.append((now_ns - sample_ns) * 1e-9)

    def publish_sample(self):
        """Publish one sample (wheels and tilt) stamped with the system time."""
        stamp = conversions.stamp_from_ns(time.time_ns())
        self.joint_pub.publish(conversions.wheel_joint_state(stamp, (0.0, 0.0), (0.0, 0.0)))
        self.imu_pub.publish(conversions.imu_estimate_msg(
            stamp, conversions.IMU_FRAME, 0.0, 0.0, 1e-6, 1e-4, (0.0, 0.0, 9.81), 1e-3))

    def wait_for_controller(self, timeout_s):
        """Spin until balance_controller subscribes to both inputs; return True if so."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if (self.joint_pub.get_subscription_count() > 0
                    and self.imu_pub.get_subscription_count() > 0):
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def run(self, seconds):
        """Publish samples every 5 ms (wall, absolute deadlines) for `seconds`."""
        start = time.monotonic()
        next_t = start
        while time.monotonic() - start < seconds:
            now = time.monotonic()
            if now >= next_t:
                self.publish_sample()
                next_t += PERIOD_S
                if next_t < now:
                    next_t = now + PERIOD_S
            self.executor.spin_once(timeout_sec=max(0.0, min(next_t - time.monotonic(),
                                                             PERIOD_S)))

    def drain(self, seconds):
        """Spin for `seconds` more to collect what is in flight."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self):
        """Destroy the bench node."""
        self.executor.shutdown()
        self.node.destroy_node()


def _controller_argv(lockstep):
    spec = next(s for s in bringup.graph.nodes('sim') if s.name == 'balance_controller')
    return bringup.resolve_command(spec) + [
        '--ros-args', '-p', f'lockstep:={"true" if lockstep else "false"}',
        '-p', 'use_sim_time:=false', '-p', 'state_rate:=200.0']


def measure_controller(context, executor, seconds, lockstep):
    """Run one controller against the sensor feed; return (feed, how it stopped)."""
    proc = _start(_controller_argv(lockstep), executor)
    feed = SensorFeed(context)
    try:
        if not feed.wait_for_controller(30.0):
            return feed, 'controller never subscribed'
        feed.run(1.0)   # warm-up, discarded
        feed.latencies.clear()
        feed.states.clear()
        feed.run(seconds)
        feed.drain(0.5)
    finally:
        ended = graph_process.stop_group(proc)
    return feed, ended


def _children_cpu_s(parent_pid, names):
    """Return {name: user + system CPU s} of the children of `parent_pid` running `names`."""
    ticks = os.sysconf('SC_CLK_TCK')
    found = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                argv = [a.decode(errors='replace') for a in f.read().split(b'\0')[:2]]
        except OSError:
            continue
        if int(fields[1]) != parent_pid:
            continue
        for name in names:
            if any(os.path.basename(arg) == name for arg in argv):
                found[name] = (int(fields[11]) + int(fields[12])) / ticks
    return found


def measure_lockstep_rtf(context, executor, seconds):
    """
    Return the lockstep sim graph's (sim s per wall s, samples, CPU, how bringup stopped).

    CPU is {node: CPU ms per control period} of the sim and balance_controller processes
    over the window (all their threads, DDS ones included).
    """
    env = dict(os.environ)
    env['TWOWHEEL_EXECUTOR'] = executor
    proc = subprocess.Popen(
        [sys.executable, '-m', 'twowheel_ros.ros.bringup', '--sim', '--lockstep', '--scenario',
         'step'], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    node = rclpy.create_node('bench_rtf', context=context)
    spinner = SingleThreadedExecutor(context=context)
    spinner.add_node(node)
    stamps = []
    node.create_subscription(
        JointState, '/sim/state',
        lambda m: stamps.append((time.monotonic(), conversions.stamp_to_ns(m.header.stamp))),
        DEEP)
    try:
        end = time.monotonic() + 60.0
        # start-up: wait until the sim has run 0.5 s
        while time.monotonic() < end and not (stamps and stamps[-1][1] > 5e8):
            spinner.spin_once(timeout_sec=0.05)
        first = len(stamps)
        cpu0 = _children_cpu_s(proc.pid, CPU_NODES)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            spinner.spin_once(timeout_sec=0.05)
        cpu1 = _children_cpu_s(proc.pid, CPU_NODES)
        window = stamps[first:]
    finally:
        ended = graph_process.stop_group(proc, grace_s=10.0)
        spinner.shutdown()
        node.destroy_node()
    if len(window) < 2:
        return math.nan, len(window), {}, ended
    wall = window[-1][0] - window[0][0]
    sim = (window[-1][1] - window[0][1]) * 1e-9
    periods = sim / PERIOD_S
    cpu = {name: 1e3 * (cpu1[name] - cpu0[name]) / periods
           for name in CPU_NODES if name in cpu0 and name in cpu1 and periods > 0}
    return sim / wall if wall > 0 else math.nan, len(window), cpu, ended


def main(argv=None):
    """Run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measurement window of each run (wall s, default 8)')
    # `events` (rclpy's EventsExecutor) stalls on this pip build: ask for it explicitly.
    parser.add_argument('--executors', default='lean,single',
                        help='controller executors to try (node_main names)')
    parser.add_argument('--parts', default='jitter,latency,lockstep,headless',
                        help='which measurements to run (comma-separated, default all)')
    perf_output.add_options(parser, '4 s windows')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 4.0, 8.0)
    figures = perf_output.Figures('bench_graph', {'seconds': args.seconds,
                                                  'executors': args.executors,
                                                  'parts': args.parts})
    parts = {name.strip() for name in args.parts.split(',') if name.strip()}
    executors = [name.strip() for name in args.executors.split(',') if name.strip()]
    print(f'bench_graph: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; bench node executor: single')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    try:
        for executor in executors:
            if 'jitter' in parts:
                _print_jitter(context, executor, args.seconds, figures)
            if 'latency' in parts:
                _print_latency(context, executor, args.seconds, figures)
            if 'lockstep' in parts:
                rtf, samples, cpu, ended = measure_lockstep_rtf(context, executor,
                                                                args.seconds)
                cpu_text = ', '.join(f'{name} {ms:.3f} ms' for name, ms in cpu.items())
                figures.add('lockstep sim graph real-time factor', rtf, 'x', executor)
                for name, ms in cpu.items():
                    figures.add(f'{name} CPU per control period (lockstep)', ms, 'ms',
                                executor)
                print(f'[{executor}] lockstep sim graph (sim + balance_controller + '
                      f'wheel_trajectory, all on {executor}): {rtf:.2f}x real time over '
                      f'{samples} samples; CPU per sample: {cpu_text or "n/a"}; '
                      f'bringup {ended}')
        if 'headless' in parts:
            params = default_vehicle_params()
            result = run_scenario(build_scenario('step', params, duration_s=5.0), params,
                                  io='rig', seed=0)
            print(f'headless runner (no ROS, io=rig, same scenario): '
                  f'{result.real_time_factor:.2f}x real time')
            figures.add('headless runner real-time factor (step)', result.real_time_factor,
                        'x')
    finally:
        context.try_shutdown()
    figures.write(args.json)
    return 0


def _print_jitter(context, executor, seconds, figures):
    feed, ended = measure_controller(context, executor, seconds, lockstep=False)
    periods = np.array([s['step_period_wall_s'] for s in feed.states
                        if math.isfinite(s['step_period_wall_s'])])
    jitter = np.abs(periods - PERIOD_S)
    compute = np.array([s['compute_wall_s'] for s in feed.states])
    feed.close()
    print(f'[{executor}] loop period at 200 Hz (timer, system clock), {periods.size} '
          f'steps: mean {1e3 * np.mean(periods) if periods.size else math.nan:.3f} ms; '
          f'jitter p50 {1e3 * _pct(jitter, 50):.3f} ms, p99 {1e3 * _pct(jitter, 99):.3f}'
          f' ms, max {1e3 * (jitter.max() if jitter.size else math.nan):.3f} ms; step '
          f'compute p50 {1e3 * _pct(compute, 50):.3f} ms, p99 '
          f'{1e3 * _pct(compute, 99):.3f} ms; controller {ended}')
    figures.add_percentiles('loop period jitter at 200 Hz', jitter, 'ms', executor, scale=1e3)
    figures.add_percentiles('step compute', compute, 'ms', executor, scale=1e3)


def _print_latency(context, executor, seconds, figures):
    feed, ended = measure_controller(context, executor, seconds, lockstep=True)
    lat = np.array(feed.latencies)
    sent = int(round(seconds / PERIOD_S))
    feed.close()
    print(f'[{executor}] sensor-to-command latency (bench -> controller, one step per '
          f'sample -> bench), {lat.size} of ~{sent} samples answered: p50 '
          f'{1e3 * _pct(lat, 50):.3f} ms, p99 {1e3 * _pct(lat, 99):.3f} ms, max '
          f'{1e3 * (lat.max() if lat.size else math.nan):.3f} ms; controller {ended}')
    figures.add_percentiles('sensor-to-command latency', lat, 'ms', executor, scale=1e3)
    figures.add('samples answered', lat.size / max(sent, 1), 'ratio', executor)


if __name__ == '__main__':
    sys.exit(main())
