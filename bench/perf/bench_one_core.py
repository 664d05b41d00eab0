"""
Benchmark: the whole robot graph on one core: the control loop's period jitter.

    .venv/bin/python bench/perf/bench_one_core.py [--seconds S] [--core N]
        [--composed] [--fifo PRIORITY] [--json PATH]

Runs `twowheel_bringup --no-trajectory` with the three hardware nodes on their
in-process emulators (`transport: emulator`), every process pinned to one core by
`taskset -c N` (default core 0; the children inherit it), for S seconds (default
60) after 8 s of start-up. This process observes from the other cores: it takes
`balance_controller/state` (here at the loop's rate), whose `step_period_wall_s` is
the controller's own wall-clock time between two steps (its timer), and reports the period jitter
|period - nominal| at p50, p99 and max, and the missed deadlines: the periods in
which no step ran (a gap of k nominal periods misses k - 1). It also reads the
pinned processes' CPU time (/proc/<pid>/stat) over the window.

Jitter is a wall-clock figure: other work on the same core disturbs it. The load
average is printed and written with the figures. `--fifo P` starts the graph with
`chrt -f P` (SCHED_FIFO, as a robot's control processes run; needs the privilege),
so that ordinary processes on the core no longer delay it. Writes bench/results/one_core.json
(or --json). DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 71).
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '71')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.ros import graph  # noqa: E402
from twowheel_ros.ros.balance_controller_node import state_fields  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEFAULT_JSON = os.path.join(ROOT, 'bench', 'results', 'one_core.json')
WARMUP_S = 8.0
CLOCK_TICKS_S = os.sysconf('SC_CLK_TCK')
EMULATOR_PARAMS = """
/**/md25_driver:
  ros__parameters:
    transport: emulator
/**/sca3000_imu:
  ros__parameters:
    transport: emulator
/**/linear_actuator:
  ros__parameters:
    transport: emulator
/**/balance_controller:
  ros__parameters:
    state_rate: @RATE@
"""


def _proc_cpu_s(pid):
    with open(f'/proc/{pid}/stat') as src:
        fields = src.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_S


def _graph_pids(root_pid):
    """Return the pid of bringup and of every child it started."""
    pids = [root_pid]
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as src:
                ppid = int(src.read().rsplit(')', 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == root_pid:
            pids.append(int(entry))
    return pids


def _nominal_period_s():
    import yaml
    with open(graph.default_params_file('robot')) as src:
        params = yaml.safe_load(src)
    return 1.0 / float(params['/**/balance_controller']['ros__parameters']['rate'])


def summarise(periods_s, nominal_s):
    """Return the jitter percentiles (s) and missed deadlines of the step periods."""
    periods = np.array([p for p in periods_s if math.isfinite(p)])
    if not len(periods):
        return {'steps': 0}
    jitter = np.abs(periods - nominal_s)
    missed = int(sum(max(0, int(round(p / nominal_s)) - 1) for p in periods))
    return {'steps': int(len(periods)), 'nominal_period_s': nominal_s,
            'period_mean_s': float(np.mean(periods)),
            'jitter_p50_s': float(np.percentile(jitter, 50)),
            'jitter_p99_s': float(np.percentile(jitter, 99)),
            'jitter_max_s': float(np.max(jitter)),
            'missed_deadlines': missed}


def main(argv=None):
    """Run the pinned graph, observe its loop, print and write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='measurement window in s (default 60)')
    parser.add_argument('--core', type=int, default=0, help='the core (default 0)')
    parser.add_argument('--composed', action='store_true',
                        help='twowheel_bringup --composed (one process)')
    parser.add_argument('--fifo', type=int, default=0, metavar='PRIORITY',
                        help='run the graph SCHED_FIFO at this priority (1-99; 0 = no)')
    parser.add_argument('--json', default=DEFAULT_JSON)
    args = parser.parse_args(argv)
    if not 0 <= args.fifo <= 99:
        parser.error(f'--fifo must be 0..99, got {args.fifo}')
    nominal_s = _nominal_period_s()
    load0 = os.getloadavg()[0]
    print(f'bench_one_core: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{load0:.2f} on {os.cpu_count()} cores; graph on core {args.core}, '
          f'{"composed" if args.composed else "separate processes"}, {args.seconds} s'
          + (f', SCHED_FIFO {args.fifo}' if args.fifo else ''))
    others = sorted(os.sched_getaffinity(0) - {args.core})
    if others:
        # The observer stays off the graph's core.
        os.sched_setaffinity(0, others)
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    rclpy.init()
    node = rclpy.create_node('bench_one_core')
    spinner = SingleThreadedExecutor()
    spinner.add_node(node)
    periods = []
    window = {'open': False}

    def on_state(msg):
        if window['open']:
            periods.append(state_fields(msg)['step_period_wall_s'])

    node.create_subscription(Float64MultiArray, 'balance_controller/state', on_state,
                             qos_for('balance_controller/state'))
    with tempfile.TemporaryDirectory() as folder:
        params = os.path.join(folder, 'emulators.yaml')
        with open(params, 'w') as out:
            # Every step's period goes out on balance_controller/state.
            out.write(EMULATOR_PARAMS.replace('@RATE@', repr(1.0 / nominal_s)))
        fifo = ['chrt', '-f', str(args.fifo)] if args.fifo else []
        argv_ = fifo + ['taskset', '-c', str(args.core), bringup, '--no-trajectory',
                        '--params', params] + (['--composed'] if args.composed else [])
        proc = subprocess.Popen(argv_, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            end = time.monotonic() + WARMUP_S
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
            pids = _graph_pids(proc.pid)
            cpu0 = {pid: _proc_cpu_s(pid) for pid in pids}
            window['open'] = True
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
            window['open'] = False
            cpu1 = {pid: _proc_cpu_s(pid) for pid in pids}
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            spinner.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
    result = summarise(periods, nominal_s)
    result['graph_cpu_pct'] = 100.0 * sum(cpu1[p] - cpu0[p] for p in pids) / args.seconds
    result['expected_steps'] = int(round(args.seconds / nominal_s))
    print(f'  steps {result["steps"]} of {result["expected_steps"]} expected; graph CPU '
          f'{result["graph_cpu_pct"]:.1f} % of the core')
    if result['steps']:
        print(f'  period jitter p50 {1e3 * result["jitter_p50_s"]:.3f} ms, p99 '
              f'{1e3 * result["jitter_p99_s"]:.3f} ms, max {1e3 * result["jitter_max_s"]:.3f} '
              f'ms; missed deadlines {result["missed_deadlines"]}')
    load1 = os.getloadavg()[0]
    print(f'  load average at the end {load1:.2f}')
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w') as out:
        json.dump({'bench': 'one_core', 'composed': args.composed, 'core': args.core,
                   'sched_fifo_priority': args.fifo,
                   'window_s': args.seconds, 'load_average_start': load0,
                   'load_average_end': load1, 'cpu_count': os.cpu_count(),
                   'command': 'bench/perf/bench_one_core.py ' + ' '.join(argv or sys.argv[1:]),
                   'result': result}, out, indent=2)
        out.write('\n')
    print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
