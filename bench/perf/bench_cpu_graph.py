"""
Benchmark: CPU per node of the robot graph (emulators) and of the sim graph.

    .venv/bin/python bench/perf/bench_cpu_graph.py [--seconds S] [--warmup S]
        [--configs robot,robot-composed,sim,sim-composed,floor-robot,...] [--baseline REV]
        [--repeat N] [--no-split] [--quick] [--json PATH]

Each configuration is one `twowheel_bringup` run without wheel_trajectory: `robot`
with the three hardware nodes on their in-process emulators (`transport: emulator`),
`sim` with the simulator; `-composed` runs `twowheel_bringup --composed` (every node
in one process). `floor-robot` and `floor-robot-composed` run the robot graph's ROS
floor (`ros_floor_graph.py`, next to this script): the same nodes, topics, rates, QoS
and message bytes with none of the nodes' own work; each robot configuration (and its
baseline) is reported over its floor (the ratio of their CPU at the nominal rate).
`--baseline REV` also runs `baseline-<configuration>` for each graph: the same command
on the package as it was at git revision REV (exported with `git archive` to a
temporary folder put first on PYTHONPATH, with its own config files), interleaved
with the others, so that before and after stand side by side in one run. `--repeat N`
runs every configuration N times, in turn, and reports each process's median.

CPU of a process = utime + stime of /proc/<pid>/stat (all its threads) over the
window that starts `--warmup` s after start-up; it is the process's own CPU time,
which other load on the machine changes little. Reported per process as % of one
core and as ms per control step: divided by the steps the controller made in the
window (its wheel_cmd publishes, counted by the split's wrappers; without the split,
by the nominal rate), since a loaded machine can make a timer skip periods; and
the graph's total at the nominal rate (ms per step times the rate), the figure to
compare when a run skipped periods.

The split (off with `--no-split`): a `sitecustomize` put first on PYTHONPATH wraps,
in every process of the graph, each timer and subscription callback the nodes create
and `Publisher.publish`, and adds up their thread CPU time (time.thread_time, about
1 us a call) per node. `own` = the callbacks' CPU less their publishes: the project's
code. `ros` = the rest of the process: the executor's waits, takes and dispatch,
publishing, serialisation, DDS threads and the parameter services.

Writes bench/results/cpu_graph.json (or --json; with the `figures` that `make bench`
gathers) and prints a Markdown table. `--quick` (make bench): 6 s windows after 6 s. DDS
stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 71).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import graph_process  # bench/perf/graph_process.py, next to this script
import perf_output  # bench/perf/perf_output.py, next to this script

from twowheel_ros.scenarios import provenance

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '71')

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEFAULT_JSON = os.path.join(ROOT, 'bench', 'results', 'cpu_graph.json')

CONFIGS = {
    'robot': ('robot', False),
    'robot-composed': ('robot', True),
    'sim': ('sim', False),
    'sim-composed': ('sim', True),
    # The robot graph's ROS floor (ros_floor_graph.py): its nodes without their work.
    'floor-robot': ('floor', False),
    'floor-robot-composed': ('floor', True),
}
DEFAULT_CONFIGS = tuple(CONFIGS)
# The floor runs no project code: it has no baseline of its own.
BASELINE_CONFIGS = {f'baseline-{name}': config for name, config in CONFIGS.items()
                    if config[0] != 'floor'}
FLOOR_SCRIPT = os.path.join(HERE, 'ros_floor_graph.py')


SITECUSTOMIZE = """
import json
import os
import threading
import time

import rclpy.node
import rclpy.publisher

_SUMS = {}
_PUBLISH = {}
_NODE = threading.local()


def _sums(name):
    return _SUMS.setdefault(name, [0, 0.0])


def _timed(node_name, callback):
    sums = _sums(node_name)

    def timed(*args):
        outer = getattr(_NODE, 'name', None)
        if outer is not None:
            # A callback run from another one (an input taken at a tick): counted once,
            # by the outer callback.
            sums[0] += 1
            return callback(*args)
        _NODE.name = node_name
        cpu0 = time.thread_time()
        try:
            return callback(*args)
        finally:
            sums[0] += 1
            sums[1] += time.thread_time() - cpu0
            _NODE.name = None
    return timed


_create_timer = rclpy.node.Node.create_timer
_create_subscription = rclpy.node.Node.create_subscription
_publish = rclpy.publisher.Publisher.publish


def create_timer(self, period, callback, *args, **kwargs):
    return _create_timer(self, period, _timed(self.get_name(), callback), *args, **kwargs)


def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
    return _create_subscription(self, msg_type, topic, _timed(self.get_name(), callback),
                                *args, **kwargs)


_TOPICS = {}


def publish(self, msg):
    cpu0 = time.thread_time()
    try:
        return _publish(self, msg)
    finally:
        name = getattr(_NODE, 'name', None)
        if name is not None:
            _PUBLISH[name] = _PUBLISH.get(name, 0.0) + time.thread_time() - cpu0
        topic = self.topic_name
        _TOPICS[topic] = _TOPICS.get(topic, 0) + 1


rclpy.node.Node.create_timer = create_timer
rclpy.node.Node.create_subscription = create_subscription
rclpy.publisher.Publisher.publish = publish


def _proc_cpu_s():
    with open('/proc/self/stat') as src:
        fields = src.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / @TICKS@


def _snapshots():
    out = []
    for when in (@T0@, @T1@):
        time.sleep(max(0.0, when - time.monotonic()))
        out.append({'t': time.monotonic(), 'process_cpu_s': _proc_cpu_s(),
                     'callbacks': {k: list(v) for k, v in _SUMS.items()},
                     'publish_s': dict(_PUBLISH), 'topics': dict(_TOPICS)})
    with open(os.path.join(@FOLDER@, '%d.json' % os.getpid()), 'w') as dst:
        json.dump(out, dst)


threading.Thread(target=_snapshots, daemon=True).start()
"""


def _node_name(pid):
    with open(f'/proc/{pid}/cmdline', 'rb') as src:
        args = src.read().decode(errors='replace').split('\0')
    for i, arg in enumerate(args):
        if arg.startswith('__node:='):
            return arg.split(':=', 1)[1]
        if arg == '--node' and i + 1 < len(args):
            # A separate process of the floor graph.
            return args[i + 1]
    return None


def _control_rate_hz(variant, tree):
    """Return the controller's rate in a configuration (costs are given per its period)."""
    import yaml
    with open(os.path.join(tree, 'config', f'{variant}.yaml')) as src:
        params = yaml.safe_load(src)
    return float(params['/**/balance_controller']['ros__parameters']['rate'])


def export_revision(rev, folder):
    """Write the package as it was at git revision `rev` into `folder`; return the folder."""
    archive = subprocess.run(['git', 'archive', '--format=tar', rev, 'twowheel_ros', 'config'],
                             cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(['tar', '-x', '-C', folder], input=archive, check=True)
    return folder


def run_config(name, seconds_s, warmup_s, split, baseline_tree=None):
    """Run one configuration; return its result dict."""
    if name in BASELINE_CONFIGS:
        (variant, composed), tree = BASELINE_CONFIGS[name], baseline_tree
    else:
        (variant, composed), tree = CONFIGS[name], ROOT
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    with tempfile.TemporaryDirectory() as folder:
        argv = [bringup, '--no-trajectory']
        if variant == 'floor':
            argv = [sys.executable, FLOOR_SCRIPT]
        if variant == 'sim':
            argv.append('--sim')
        else:
            path = os.path.join(folder, 'emulators.yaml')
            with open(path, 'w') as out:
                out.write(graph_process.EMULATOR_PARAMS)
            argv += ['--params', path]
        if composed:
            argv.append('--composed')
        env = dict(os.environ)
        t0 = time.monotonic() + warmup_s
        t1 = t0 + seconds_s
        paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
        if tree != ROOT:
            # The exported revision's package shadows the installed one in every child.
            paths.insert(0, tree)
        if split:
            with open(os.path.join(folder, 'sitecustomize.py'), 'w') as out:
                out.write(SITECUSTOMIZE.replace('@T0@', repr(t0)).replace('@T1@', repr(t1))
                          .replace('@FOLDER@', repr(folder))
                          .replace('@TICKS@', repr(graph_process.CLOCK_TICKS_S)))
            paths.insert(0, folder)
        if paths:
            env['PYTHONPATH'] = os.pathsep.join(paths)
        proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            time.sleep(max(0.0, t0 - time.monotonic()))
            pids = graph_process.children(proc.pid) or [proc.pid]
            names = {pid: (_node_name(pid) or 'composed') for pid in pids}
            cpu0 = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
            time.sleep(max(0.0, t1 - time.monotonic()))
            cpu1 = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
            wall_s = seconds_s
            time.sleep(1.0)
        finally:
            graph_process.stop_group(proc, grace_s=20.0)
        rate_hz = _control_rate_hz('robot' if variant == 'floor' else variant, tree)
        result = {'variant': variant, 'composed': composed, 'tree': tree,
                  'control_rate_hz': rate_hz, 'window_s': wall_s, 'processes': {},
                  'nodes': {}}
        steps = 0
        for pid in pids:
            cpu_s = cpu1[pid] - cpu0[pid]
            result['processes'][names[pid]] = {'cpu_pct': 100.0 * cpu_s / wall_s}
            path = os.path.join(folder, f'{pid}.json')
            if not split or not os.path.exists(path):
                continue
            with open(path) as src:
                snap0, snap1 = json.load(src)
            own_total = 0.0
            for node, (calls1, cb1) in snap1['callbacks'].items():
                calls0, cb0 = snap0['callbacks'].get(node, (0, 0.0))
                pub_s = (snap1['publish_s'].get(node, 0.0)
                         - snap0['publish_s'].get(node, 0.0))
                own_s = (cb1 - cb0) - pub_s
                own_total += own_s
                result['nodes'][node] = {
                    'process': names[pid], 'callbacks_per_s': (calls1 - calls0) / wall_s,
                    'own_pct': 100.0 * own_s / wall_s,
                    'own_ms_per_period': 1e3 * own_s / wall_s / rate_hz,
                    'publish_pct': 100.0 * pub_s / wall_s}
            published = {topic: (count - snap0['topics'].get(topic, 0)) / wall_s
                         for topic, count in snap1['topics'].items()}
            for topic, per_s in published.items():
                if topic.endswith('/wheel_cmd'):
                    steps += per_s * wall_s
            proc_s = snap1['process_cpu_s'] - snap0['process_cpu_s']
            result['processes'][names[pid]].update({
                'own_pct': 100.0 * own_total / wall_s,
                'ros_pct': 100.0 * (proc_s - own_total) / wall_s,
                'published_per_s': published})
        # The steps the loop made (wheel_cmd published) in the window: under load a
        # timer may skip periods, and the cost per period is per step taken.
        result['control_steps_per_s'] = steps / wall_s if split else None
        per_s = result['control_steps_per_s'] or rate_hz
        for entry in result['processes'].values():
            entry['ms_per_period'] = 10.0 * entry['cpu_pct'] / per_s
        result['total_cpu_pct'] = sum(p['cpu_pct'] for p in result['processes'].values())
        result['total_ms_per_period'] = 10.0 * result['total_cpu_pct'] / per_s
        # What the graph would take holding the full rate (a loaded run skips periods).
        result['total_cpu_pct_at_rate'] = result['total_ms_per_period'] * rate_hz / 10.0
        return result


def floor_of(name):
    """Return the floor configuration of a configuration (None for the sim graph)."""
    base = name[len('baseline-'):] if name.startswith('baseline-') else name
    if CONFIGS.get(base, ('',))[0] != 'robot':
        return None
    return 'floor-' + base


def floor_ratios(results):
    """Return {configuration: its CPU over its ROS floor's} for those run with their floor."""
    out = {}
    for name, res in results.items():
        floor = results.get(floor_of(name) or '')
        if floor is None:
            continue
        out[name] = {'floor': floor_of(name),
                     'floor_cpu_pct_at_rate': floor['total_cpu_pct_at_rate'],
                     'floor_ms_per_period': floor['total_ms_per_period'],
                     'ratio_at_rate': (res['total_cpu_pct_at_rate']
                                       / floor['total_cpu_pct_at_rate'])}
    return out


def table(results):
    """Return the Markdown table of the results."""
    lines = ['| configuration | process | CPU % of one core | ms per control period '
             '| own % | ROS layer % |', '|---|---|---|---|---|---|']
    for name, res in results.items():
        for proc, entry in sorted(res['processes'].items()):
            own = entry.get('own_pct')
            ros = entry.get('ros_pct')
            lines.append(
                f'| {name} ({res["control_rate_hz"]:.0f} Hz) | {proc} | {entry["cpu_pct"]:.1f} '
                f'| {entry["ms_per_period"]:.3f} | '
                f'{"" if own is None else f"{own:.1f}"} | '
                f'{"" if ros is None else f"{ros:.1f}"} |')
        steps = res.get('control_steps_per_s')
        held = '' if steps is None else f' ({steps:.0f} steps/s)'
        lines.append(f'| {name}{held} | **graph** | **{res["total_cpu_pct"]:.1f}** '
                     f'| {res["total_ms_per_period"]:.3f} | | |')
        lines.append(f'| {name} | graph at {res["control_rate_hz"]:.0f} steps/s '
                     f'| {res["total_cpu_pct_at_rate"]:.1f} | | | |')
    return '\n'.join(lines)


def main(argv=None):
    """Run the configurations, print the table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measurement window in s (default 20, --quick 6)')
    parser.add_argument('--warmup', type=float, default=None,
                        help='s after start-up before the window (default 8, --quick 6)')
    parser.add_argument('--configs', default=','.join(DEFAULT_CONFIGS),
                        help='comma-separated, of ' + ', '.join(CONFIGS))
    parser.add_argument('--baseline', default=None, metavar='REV',
                        help='also run the package as it was at this git revision')
    parser.add_argument('--repeat', type=int, default=1,
                        help='runs of every configuration, in turn (default 1)')
    parser.add_argument('--no-split', action='store_true',
                        help='process totals only (no callback wrappers)')
    parser.add_argument('--quick', action='store_true',
                        help='the short run of make bench: 6 s windows after 6 s')
    parser.add_argument('--json', default=DEFAULT_JSON, help='output JSON path')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 6.0, 20.0)
    args.warmup = perf_output.quick_default(args, 'warmup', 6.0, 8.0)
    names = [n.strip() for n in args.configs.split(',') if n.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        parser.error(f'unknown configuration(s) {unknown}; known: {", ".join(CONFIGS)}')
    if args.repeat < 1:
        parser.error('--repeat must be >= 1')
    order = []
    for name in names:
        if args.baseline and f'baseline-{name}' in BASELINE_CONFIGS:
            order.append(f'baseline-{name}')
        order.append(name)
    load0 = os.getloadavg()[0]
    print(f'bench_cpu_graph: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{load0:.2f} on {os.cpu_count()} cores, window {args.seconds} s'
          + (f', baseline {args.baseline}' if args.baseline else ''))
    runs = {name: [] for name in order}
    with tempfile.TemporaryDirectory() as tree:
        if args.baseline:
            export_revision(args.baseline, tree)
        for _ in range(args.repeat):
            for name in order:
                res = run_config(name, args.seconds, args.warmup, not args.no_split, tree)
                runs[name].append(res)
                print(f'  {name}: graph {res["total_cpu_pct"]:.1f} % of one core')
    results = {}
    for name, done in runs.items():
        # The run with the median graph total at the nominal rate stands for the
        # configuration.
        done = sorted(done, key=lambda res: res['total_cpu_pct_at_rate'])
        results[name] = dict(done[(len(done) - 1) // 2])
        results[name]['runs_total_cpu_pct'] = [res['total_cpu_pct'] for res in done]
        results[name]['runs_total_cpu_pct_at_rate'] = [res['total_cpu_pct_at_rate']
                                                       for res in done]
        results[name].pop('tree')
    print(table(results))
    floors = floor_ratios(results)
    for name, entry in floors.items():
        print(f'  {name}: {entry["ratio_at_rate"]:.2f} times its ROS floor ({entry["floor"]})')
    figures = perf_output.Figures('bench_cpu_graph', {
        'seconds': args.seconds, 'repeat': args.repeat, 'baseline': args.baseline})
    for name, res in results.items():
        figures.add('graph CPU', res['total_cpu_pct'], '% of one core', name)
        figures.add('graph CPU at the nominal rate', res['total_cpu_pct_at_rate'],
                    '% of one core', name)
        figures.add('graph CPU per control step', res['total_ms_per_period'], 'ms', name)
        if res['control_steps_per_s'] is not None:
            figures.add('control steps', res['control_steps_per_s'], 'per s', name)
        if name in floors:
            figures.add('graph CPU over its ROS floor', floors[name]['ratio_at_rate'], 'x',
                        name)
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    # Before the output is opened: a committed output file being rewritten is no change
    # to the code measured.
    commit = provenance.commit(ROOT) or 'unknown'
    with open(args.json, 'w') as out:
        json.dump({'bench': 'cpu_graph', 'commit': commit,
                   'settings': figures.settings, 'figures': figures.rows,
                   'baseline': args.baseline,
                   'command': 'bench/perf/bench_cpu_graph.py ' + ' '.join(argv or sys.argv[1:]),
                   'load_average_start': load0, 'load_average_end': os.getloadavg()[0],
                   'cpu_count': os.cpu_count(), 'results': results,
                   'floor_ratios': floors}, out, indent=2)
        out.write('\n')
    print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
