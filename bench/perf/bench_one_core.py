"""
Benchmark: the whole robot graph on one core: the control loop's period jitter.

    .venv/bin/python bench/perf/bench_one_core.py [--seconds S] [--core N]
        [--configs separate,composed,separate-fifo,composed-fifo] [--fifo PRIORITY]
        [--quick] [--json PATH]

Runs `twowheel_bringup --no-trajectory` (or `--composed`) with the three hardware
nodes on their in-process emulators (`transport: emulator`), every process pinned to one core by
`taskset -c N` (default core 0; the children inherit it), for S seconds (default
60) after 8 s of start-up. This process observes from the other cores: it takes
`balance_controller/state` (here at the loop's rate), whose `step_period_wall_s` is
the controller's own wall-clock time between two steps (its timer), and reports the period jitter
|period - nominal| at p50, p99 and max, and the missed deadlines: the periods in
which no step ran (a gap of k nominal periods misses k - 1). It also reads the
pinned processes' CPU time (/proc/<pid>/stat) over the window.

Jitter is a wall-clock figure: other work on the same core disturbs it. The load
average is printed and written with the figures. Each configuration runs in turn:
the graph as separate processes or `--composed`, and each again with `chrt -f P`
(`-fifo`: SCHED_FIFO at `--fifo P`, default 20, as a robot's control processes run;
needs the privilege), so that ordinary processes on the core no longer delay it.
Writes bench/results/one_core.json (or --json; with the `figures` that `make bench`
gathers). `--quick` (make bench): composed and composed-fifo, 10 s each. DDS stays on this machine
(LOCALHOST) on ROS_DOMAIN_ID (default 72).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import graph_process  # bench/perf/graph_process.py, next to this script
import numpy as np
import perf_output  # bench/perf/perf_output.py, next to this script

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '72')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.ros import graph  # noqa: E402
from twowheel_ros.ros.balance_controller_node import state_fields  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402
from twowheel_ros.scenarios import provenance  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEFAULT_JSON = os.path.join(ROOT, 'bench', 'results', 'one_core.json')
WARMUP_S = 8.0
EMULATOR_PARAMS = graph_process.EMULATOR_PARAMS + """/**/balance_controller:
  ros__parameters:
    state_rate: @RATE@
"""


def _graph_pids(root_pid):
    """Return the pid of bringup and of every child it started."""
    return [root_pid] + graph_process.children(root_pid)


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


CONFIGS = {
    'separate': (False, False),
    'composed': (True, False),
    'separate-fifo': (False, True),
    'composed-fifo': (True, True),
}


def run_config(node, spinner, composed, fifo_priority, core, seconds_s, nominal_s):
    """Run the pinned graph once; return its figures."""
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    periods = []
    window = {'open': False}

    def on_state(msg):
        if window['open']:
            periods.append(state_fields(msg)['step_period_wall_s'])

    sub = node.create_subscription(Float64MultiArray, 'balance_controller/state', on_state,
                                   qos_for('balance_controller/state'))
    with tempfile.TemporaryDirectory() as folder:
        params = os.path.join(folder, 'emulators.yaml')
        with open(params, 'w') as out:
            # Every step's period goes out on balance_controller/state.
            out.write(EMULATOR_PARAMS.replace('@RATE@', repr(1.0 / nominal_s)))
        fifo = ['chrt', '-f', str(fifo_priority)] if fifo_priority else []
        argv_ = fifo + ['taskset', '-c', str(core), bringup, '--no-trajectory',
                        '--params', params] + (['--composed'] if composed else [])
        proc = subprocess.Popen(argv_, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            end = time.monotonic() + WARMUP_S
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
            pids = _graph_pids(proc.pid)
            cpu0 = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
            window['open'] = True
            load0 = os.getloadavg()[0]
            end = time.monotonic() + seconds_s
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
            window['open'] = False
            cpu1 = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
        finally:
            graph_process.stop_group(proc, grace_s=20.0)
            node.destroy_subscription(sub)
    result = summarise(periods, nominal_s)
    result.update({'composed': composed, 'sched_fifo_priority': fifo_priority,
                   'load_average_start': load0, 'load_average_end': os.getloadavg()[0],
                   'graph_cpu_pct': 100.0 * sum(cpu1[p] - cpu0[p] for p in pids) / seconds_s,
                   'expected_steps': int(round(seconds_s / nominal_s))})
    return result


def main(argv=None):
    """Run the pinned graph in each configuration, print and write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measurement window in s (default 60, --quick 10)')
    parser.add_argument('--core', type=int, default=0, help='the core (default 0)')
    parser.add_argument('--configs', default=None,
                        help='comma-separated, of ' + ', '.join(CONFIGS) + ' (default all; '
                        '--quick composed,composed-fifo)')
    parser.add_argument('--fifo', type=int, default=20, metavar='PRIORITY',
                        help='SCHED_FIFO priority of the -fifo configurations (default 20)')
    parser.add_argument('--quick', action='store_true',
                        help='the short run of make bench: composed and composed-fifo, 10 s')
    parser.add_argument('--json', default=DEFAULT_JSON)
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 10.0, 60.0)
    args.configs = perf_output.quick_default(args, 'configs', 'composed,composed-fifo',
                                             ','.join(CONFIGS))
    if not 1 <= args.fifo <= 99:
        parser.error(f'--fifo must be 1..99, got {args.fifo}')
    names = [n.strip() for n in args.configs.split(',') if n.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        parser.error(f'unknown configuration(s) {unknown}; known: {", ".join(CONFIGS)}')
    nominal_s = _nominal_period_s()
    print(f'bench_one_core: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; graph on core {args.core}, '
          f'{args.seconds} s per configuration')
    others = sorted(os.sched_getaffinity(0) - {args.core})
    if others:
        # The observer stays off the graph's core.
        os.sched_setaffinity(0, others)
    rclpy.init()
    node = rclpy.create_node('bench_one_core')
    spinner = SingleThreadedExecutor()
    spinner.add_node(node)
    results = {}
    try:
        for name in names:
            composed, fifo = CONFIGS[name]
            res = run_config(node, spinner, composed, args.fifo if fifo else 0, args.core,
                             args.seconds, nominal_s)
            results[name] = res
            line = (f'  {name}: steps {res["steps"]} of {res["expected_steps"]}, graph CPU '
                    f'{res["graph_cpu_pct"]:.1f} % of the core, load '
                    f'{res["load_average_start"]:.1f}')
            if res['steps']:
                line += (f'; jitter p50 {1e3 * res["jitter_p50_s"]:.3f} ms, p99 '
                         f'{1e3 * res["jitter_p99_s"]:.3f} ms, max '
                         f'{1e3 * res["jitter_max_s"]:.3f} ms; missed deadlines '
                         f'{res["missed_deadlines"]}')
            print(line)
    finally:
        spinner.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    figures = perf_output.Figures('bench_one_core', {'seconds': args.seconds,
                                                     'core': args.core, 'fifo': args.fifo})
    for name, res in results.items():
        for cut in ('p50', 'p99', 'max'):
            value = res.get(f'jitter_{cut}_s')
            figures.add(f'loop period jitter {cut}', None if value is None else 1e3 * value,
                        'ms', name)
        figures.add('missed deadlines', res.get('missed_deadlines'), 'periods', name)
        figures.add('graph CPU', res['graph_cpu_pct'], '% of one core', name)
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w') as out:
        json.dump({'bench': 'one_core', 'core': args.core, 'window_s': args.seconds,
                   'settings': figures.settings, 'figures': figures.rows,
                   'cpu_count': os.cpu_count(), 'commit': provenance.commit(ROOT) or 'unknown',
                   'command': 'bench/perf/bench_one_core.py ' + ' '.join(argv or sys.argv[1:]),
                   'results': results}, out, indent=2)
        out.write('\n')
    print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
