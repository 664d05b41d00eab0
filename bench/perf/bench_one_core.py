"""
Benchmark: the whole robot graph on one core: the control loop's period jitter.

    .venv/bin/python bench/perf/bench_one_core.py [--seconds S] [--core N]
        [--configs separate,composed,separate-fifo,composed-fifo,separate-rt,composed-rt]
        [--fifo PRIORITY] [--quick] [--json PATH] [--keep-traces DIR]

Runs `twowheel_bringup --no-trajectory` (or `--composed`) with the three hardware
nodes on their in-process emulators (`transport: emulator`), every process pinned
to one core by `taskset -c N` (default core 0; the children inherit it), for S
seconds (default 60) after 8 s of start-up. This process observes from the other
cores: it takes `balance_controller/state` (here at the loop's rate), whose
`step_period_wall_s` is the controller's own wall-clock time between two steps (its
timer), and reports the period jitter |period - nominal| at p50, p99 and max, and
the missed deadlines: a period of k nominal periods (rounded) misses k - 1. It also
reads the pinned processes' CPU time (/proc/<pid>/stat) over the window.

Jitter is a wall-clock figure: other work on the same core disturbs it. The load
average is printed and written with the figures. Each configuration runs in turn:
the graph as separate processes or `--composed`; `-fifo` under `chrt -f P` (every
thread of the graph at SCHED_FIFO `--fifo P`, default 20), `-rt` with
`twowheel_bringup --realtime P` (each executor thread alone at P, memory locked).
Both need the privilege.

Why a period was late: the graph runs with `TWOWHEEL_LOOP_TRACE` (every wake-up of
each executor thread), a sampler in this process reads every graph thread's CPU time
and the core's steal time every 2 ms, and `core_probe.py`, a do-nothing task waking
every 1 ms one priority above the graph on the same core, records when the core
itself was gone. `late_periods.py` gives each missed deadline of the controller's
trace its cause; the counts, each late period's record and the trace's own figures
(callback times, collections, page faults) go in the JSON, with the jitter and the
missed deadlines of the trace's own periods (`trace_jitter`, what `make tables`
shows; the observer's figures can lose messages). The probe preempts the graph
about once per control period for some microseconds. The bench holds the test
suite's lock on its DDS domain, so that no test session shares it meanwhile.

Writes bench/results/one_core.json (or --json; with the `figures` that `make bench`
gathers). `--quick` (make bench): composed, composed-fifo and composed-rt, 10 s each.
DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 72).
"""

import argparse
import fcntl
import glob
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import graph_process  # bench/perf/graph_process.py, next to this script
import late_periods  # bench/perf/late_periods.py, next to this script
import numpy as np
import perf_output  # bench/perf/perf_output.py, next to this script

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '72')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from twowheel_ros.ros import graph  # noqa: E402
from twowheel_ros.ros.balance_controller_node import state_fields  # noqa: E402
from twowheel_ros.ros.infra import loop_trace  # noqa: E402
from twowheel_ros.ros.infra.qos import qos_for  # noqa: E402
from twowheel_ros.scenarios import provenance  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DEFAULT_JSON = os.path.join(ROOT, 'bench', 'results', 'one_core.json')
WARMUP_S = 8.0
# The lock files by which test sessions share the DDS domains (test/conftest.py).
DOMAIN_LOCK_DIR = '/tmp/twowheel_ros_domains'
# No balance_controller/state for this long in the window: the graph is stalled.
STALL_S = 2.0
CLOCK_TICKS_S = os.sysconf('SC_CLK_TCK')
EMULATOR_PARAMS = graph_process.EMULATOR_PARAMS + """/**/balance_controller:
  ros__parameters:
    state_rate: @RATE@
"""


class CoreSampler:
    """
    From another core, every `interval_s`: each graph thread's CPU time and the core's steal.

    Reads `/proc/<pid>/task/<tid>/schedstat` (CPU ns) of every thread of `pids` as they
    were when it started, and the core's steal ticks in /proc/stat; every
    `scan_every_s` it also lists the real-time threads outside the graph.
    """

    def __init__(self, pids, core, interval_s=0.002, scan_every_s=5.0, ignore=()):
        """Open the graph's threads' counters; nothing is sampled until start()."""
        self.core = core
        self.interval_s = interval_s
        self.scan_every_s = scan_every_s
        self.tasks = []
        self.policies = []
        self._fds = []
        for pid in pids:
            for path in glob.glob(f'/proc/{pid}/task/*'):
                try:
                    with open(f'{path}/comm') as src:
                        comm = src.read().strip()
                    fd = os.open(f'{path}/schedstat', os.O_RDONLY)
                except OSError:
                    continue
                self.tasks.append(f'{pid}/{os.path.basename(path)}:{comm}')
                self._fds.append(fd)
                try:
                    self.policies.append(os.sched_getscheduler(int(os.path.basename(path))))
                except OSError:
                    self.policies.append(None)
        self._pids = set(pids) | set(ignore)
        self.t_ns = []
        self.rows = []
        self.foreign_rt = {}
        self._scan_rt()
        self.foreign_rt_cpu_start = self.foreign_rt_cpu_ns()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _steal_ticks(self):
        return self.core_ticks()['steal']

    def core_ticks(self):
        """Return the core's irq, softirq and steal time so far, in clock ticks."""
        with open('/proc/stat') as src:
            for line in src:
                if line.startswith(f'cpu{self.core} '):
                    fields = line.split()
                    return {'irq': int(fields[6]), 'softirq': int(fields[7]),
                            'steal': int(fields[8])}
        return {'irq': 0, 'softirq': 0, 'steal': 0}

    def foreign_rt_cpu_ns(self):
        """Return {thread: CPU ns so far} of the real-time threads outside the graph."""
        out = {}
        for key in self.foreign_rt:
            pid = key.split('(pid ', 1)[1].split(',', 1)[0]
            total = 0
            for path in glob.glob(f'/proc/{pid}/task/*/schedstat'):
                try:
                    with open(path) as src:
                        total += int(src.read().split()[0])
                except (OSError, ValueError, IndexError):
                    continue
            out[key] = total
        return out

    def _cpu_ns(self):
        values = []
        for fd in self._fds:
            try:
                values.append(int(os.pread(fd, 64, 0).split()[0]))
            except (OSError, ValueError, IndexError):
                values.append(0)
        return tuple(values)

    def _scan_rt(self):
        """Note every real-time thread outside the graph (name, policy, priority, core)."""
        for path in glob.glob('/proc/[0-9]*/task/[0-9]*/stat'):
            try:
                with open(path) as src:
                    head, tail = src.read().rsplit(')', 1)
            except OSError:
                continue
            fields = tail.split()
            pid = int(path.split('/')[2])
            policy, rtprio, cpu = int(fields[38]), int(fields[37]), int(fields[36])
            if policy in (1, 2) and pid not in self._pids:
                name = head.split('(', 1)[1]
                key = f'{name} (pid {pid}, {"FIFO" if policy == 1 else "RR"} {rtprio})'
                self.foreign_rt.setdefault(key, set()).add(cpu)

    def _run(self):
        next_scan = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_scan:
                self._scan_rt()
                next_scan = now + self.scan_every_s
            t_ns = time.perf_counter_ns()
            self.t_ns.append(t_ns)
            self.rows.append((t_ns, self._steal_ticks(), self._cpu_ns()))
            time.sleep(self.interval_s)

    def start(self):
        """Start sampling on a thread of this (observer) process."""
        self._thread.start()

    def stop(self):
        """Stop sampling and close the counters."""
        self._stop.set()
        self._thread.join()
        for fd in self._fds:
            os.close(fd)
        self._fds = []

    def series(self):
        """Return the samples in the form late_periods.classify takes."""
        return {'tasks': self.tasks, 't_ns': self.t_ns, 'rows': self.rows}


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


# name: (composed, the whole process under chrt -f, the executor thread alone by
# twowheel_bringup --realtime).
CONFIGS = {
    'separate': (False, False, False),
    'composed': (True, False, False),
    'separate-fifo': (False, True, False),
    'composed-fifo': (True, True, False),
    'separate-rt': (False, False, True),
    'composed-rt': (True, False, True),
}
QUICK_CONFIGS = 'composed,composed-fifo,composed-rt'
# The probe alone on the core, no graph: what the machine does by itself.
PROBE_ONLY = 'probe'


def run_config(node, spinner, composed, fifo_priority, core, seconds_s, nominal_s,
               probe_priority, extra_args=(), env=None, keep_traces=None):
    """Run the pinned graph once; return its figures and its late periods' causes."""
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    periods = []
    window = {'open': False}

    def on_state(msg):
        window['heard_s'] = time.monotonic()
        if window['open']:
            periods.append(state_fields(msg)['step_period_wall_s'])

    sub = node.create_subscription(Float64MultiArray, 'balance_controller/state', on_state,
                                   qos_for('balance_controller/state'))
    with tempfile.TemporaryDirectory() as folder:
        params = os.path.join(folder, 'emulators.yaml')
        with open(params, 'w') as out:
            # Every step's period goes out on balance_controller/state.
            out.write(EMULATOR_PARAMS.replace('@RATE@', repr(1.0 / nominal_s)))
        traces = os.path.join(folder, 'traces')
        os.makedirs(traces)
        child_env = dict(os.environ if env is None else env)
        child_env[loop_trace.TRACE_ENV] = traces
        fifo = ['chrt', '-f', str(fifo_priority)] if fifo_priority else []
        argv_ = fifo + ['taskset', '-c', str(core), bringup, '--no-trajectory',
                        '--params', params] + (['--composed'] if composed else [])
        proc = subprocess.Popen(argv_ + list(extra_args), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True,
                                env=child_env)
        sampler = None
        # Started with the graph: its own start-up, at a priority above the graph's,
        # would otherwise fall in the window.
        probe_file = os.path.join(folder, 'probe.json')
        probe = _start_probe(probe_file, core, probe_priority, WARMUP_S + seconds_s + 2.0)
        try:
            end = time.monotonic() + WARMUP_S
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
            pids = _graph_pids(proc.pid)
            # Held from here, so that a kill can never reach a pid the system reused.
            handles = _pid_handles(pids)
            cpu0 = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
            sampler = CoreSampler(pids, core, ignore=[probe.pid])
            sampler.start()
            ticks0 = sampler.core_ticks()
            window['open'] = True
            open_ns = time.perf_counter_ns()
            load0 = os.getloadavg()[0]
            end = time.monotonic() + seconds_s
            window['heard_s'] = time.monotonic()
            stalled_s = None
            while time.monotonic() < end:
                spinner.spin_once(timeout_sec=0.05)
                if time.monotonic() - window['heard_s'] > STALL_S:
                    # A thread spinning at the graph's priority starves the rest of the
                    # core: stop the graph now, not after the window.
                    stalled_s = time.monotonic() - window['heard_s']
                    cpu_stalled = {pid: graph_process.proc_cpu_s(pid) for pid in pids}
                    spinning = _busiest_threads(pids)
                    _kill_all(handles)
                    break
            window['open'] = False
            close_ns = time.perf_counter_ns()
            cpu1 = cpu_stalled if stalled_s else {
                pid: graph_process.proc_cpu_s(pid) for pid in pids}
            ticks1 = sampler.core_ticks()
            probe.wait(timeout=30.0 + seconds_s)
            with open(probe_file) as src:
                probe_out = json.load(src)
        finally:
            if sampler is not None:
                sampler.stop()
            if probe.poll() is None:
                graph_process.stop_group(probe)
            graph_process.stop_group(proc, grace_s=20.0)
            # The nodes run in their own process groups: none may outlive the run.
            if sampler is not None:
                _kill_all(handles)
                for handle in handles:
                    os.close(handle)
            node.destroy_subscription(sub)
        loaded = [_load_trace(path) for path in sorted(glob.glob(f'{traces}/*.trace.json'))]
        if keep_traces:
            shutil.copytree(traces, keep_traces, dirs_exist_ok=True)
    result = summarise(periods, nominal_s)
    result.update({'composed': composed, 'sched_fifo_priority': fifo_priority,
                   'load_average_start': load0, 'load_average_end': os.getloadavg()[0],
                   'graph_cpu_pct': 100.0 * sum(cpu1[p] - cpu0[p] for p in pids) / seconds_s,
                   'expected_steps': int(round(seconds_s / nominal_s)),
                   'options': list(extra_args)})
    if stalled_s:
        result['stalled'] = {'after_s': 1e-9 * (close_ns - open_ns), 'silent_s': stalled_s,
                             'busiest_threads': spinning}
    probe_late = _core_figures(result, probe_out, probe_priority, sampler, (ticks0, ticks1),
                               open_ns, close_ns)
    result.update(_late_periods(loaded, sampler, open_ns, close_ns, nominal_s, probe_late))
    return result


def _busiest_threads(pids, top=3):
    """Return the `top` threads of `pids` by CPU time so far, with their policy."""
    rows = []
    for pid in pids:
        for path in glob.glob(f'/proc/{pid}/task/*'):
            try:
                with open(f'{path}/stat') as src:
                    head, tail = src.read().rsplit(')', 1)
            except OSError:
                continue
            fields = tail.split()
            cpu_s = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_S
            policy = {0: 'OTHER', 1: 'FIFO', 2: 'RR'}.get(int(fields[38]), fields[38])
            rows.append({'thread': f'{pid}/{os.path.basename(path)}:{head.split("(", 1)[1]}',
                         'cpu_s': cpu_s, 'policy': policy})
    return sorted(rows, key=lambda row: -row['cpu_s'])[:top]


def _pid_handles(pids):
    """Return pidfds of the processes of `pids` still alive (`os.pidfd_open`)."""
    handles = []
    for pid in pids:
        try:
            handles.append(os.pidfd_open(pid))
        except ProcessLookupError:
            pass
    return handles


def _kill_all(handles):
    """SIGKILL every process still alive of `handles` (pidfds of `os.pidfd_open`)."""
    for handle in handles:
        try:
            signal.pidfd_send_signal(handle, signal.SIGKILL)
        except ProcessLookupError:
            pass


def fifo_allowed():
    """Return whether this user may start a SCHED_FIFO task (chrt needs CAP_SYS_NICE)."""
    try:
        return subprocess.run(['chrt', '-f', '1', 'true'], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL).returncode == 0
    except OSError:
        return False


def _start_probe(path, core, priority, seconds_s):
    """
    Start core_probe.py on `core` at SCHED_FIFO `priority`, writing to `path`.

    Where real-time scheduling is refused the probe runs at the ordinary policy, so
    that its lateness also counts ordinary work on the core; its figures say so.
    """
    fifo = ['chrt', '-f', str(priority)] if priority is not None else []
    return subprocess.Popen(
        fifo + ['taskset', '-c', str(core), sys.executable,
                os.path.join(HERE, 'core_probe.py'), '--seconds', repr(seconds_s),
                '--out', path],
        stdout=subprocess.DEVNULL, start_new_session=True)


def _core_figures(result, probe_out, priority, sampler, ticks, open_ns, close_ns):
    """
    Add the probe's, the core's and the foreign real-time threads' figures to `result`.

    Return the probe's late wake-ups in the window.
    """
    probe_late = [(due, woken) for due, woken in probe_out['late']
                  if open_ns <= woken and due <= close_ns]
    for name in ('steal', 'irq', 'softirq'):
        result[f'core_{name}_s'] = (ticks[1][name] - ticks[0][name]) / CLOCK_TICKS_S
    foreign = sampler.foreign_rt_cpu_ns()
    result['foreign_realtime_cpu_s'] = {
        key: 1e-9 * (ns - sampler.foreign_rt_cpu_start.get(key, ns))
        for key, ns in foreign.items()}
    result['foreign_realtime_threads'] = {name: sorted(cpus) for name, cpus
                                          in sampler.foreign_rt.items()}
    result['probe'] = {'priority': priority, 'wakes': probe_out['wakes'],
                       'interval_ms': probe_out['interval_ms'],
                       'late_over_0_5_ms': len(probe_late),
                       'late_over_2_5_ms': sum(1 for due, woken in probe_late
                                               if woken - due > 2.5e6),
                       'late_total_s': 1e-9 * sum(woken - due for due, woken in probe_late),
                       'latest_ms': max((1e-6 * (woken - due) for due, woken in probe_late),
                                        default=0.0)}
    return probe_late


def run_probe_only(core, seconds_s, priority):
    """Run the probe alone on the core, no graph: the machine's own late wake-ups."""
    with tempfile.TemporaryDirectory() as folder:
        probe_file = os.path.join(folder, 'probe.json')
        probe = _start_probe(probe_file, core, priority, seconds_s + 3.0)
        sampler = None
        try:
            # Past the probe's own start-up.
            time.sleep(1.0)
            sampler = CoreSampler([], core, ignore=[probe.pid])
            ticks0 = sampler.core_ticks()
            open_ns = time.perf_counter_ns()
            load0 = os.getloadavg()[0]
            time.sleep(seconds_s)
            close_ns = time.perf_counter_ns()
            ticks1 = sampler.core_ticks()
            probe.wait(timeout=30.0 + seconds_s)
            with open(probe_file) as src:
                probe_out = json.load(src)
        finally:
            if probe.poll() is None:
                graph_process.stop_group(probe)
    result = {'steps': 0, 'graph': False, 'load_average_start': load0,
              'load_average_end': os.getloadavg()[0]}
    _core_figures(result, probe_out, priority, sampler, (ticks0, ticks1), open_ns, close_ns)
    return result


def _load_trace(path):
    with open(path) as src:
        trace = json.load(src)
    trace['file'] = os.path.basename(path)
    return trace


def _late_periods(traces, sampler, open_ns, close_ns, nominal_s, probe_late):
    """Return the controller trace's late periods in the window, each with its cause."""
    loop = [t for t in traces if late_periods.CONTROLLER_TIMER in t['timer_names']]
    fifo = [task for task, policy in zip(sampler.tasks, sampler.policies)
            if policy == os.SCHED_FIFO]
    out = {'traces': [t['file'] for t in traces],
           'graph_threads': len(sampler.tasks), 'graph_threads_fifo': fifo}
    if not loop:
        out['late_periods'] = None
        return out
    trace = loop[0]
    nominal_ns = round(nominal_s * 1e9)
    steps = [(prev, row, missed) for prev, row, missed
             in late_periods.late_steps(trace, nominal_ns)
             if open_ns <= row['start_ns'] <= close_ns]
    loop_task = next((task for task in sampler.tasks
                      if task.startswith(f'{trace["pid"]}/{trace["thread"]}:')), None)
    records = late_periods.classify(trace, steps, sampler.series(), loop_task=loop_task,
                                    probe_late=probe_late)
    in_window = late_periods.trace_periods_s(trace, open_ns, close_ns)
    out.update({'late_periods': records,
                'missed_by_cause': late_periods.count_causes(records),
                'trace_missed_deadlines': sum(r['missed'] for r in records),
                'trace_steps': len(in_window),
                'trace_jitter': summarise(in_window, nominal_s),
                'loop_trace': late_periods.trace_summary(trace, open_ns, close_ns),
                'loop_sched_policy': trace['sched_policy'],
                'loop_sched_priority': trace['sched_priority'],
                'trace_dropped_rows': trace['wakes']['dropped'] + trace['timers']['dropped']})
    return out


def _lock_domain(domain_id):
    """
    Take the test suite's lock on `domain_id` (test/conftest.py); None if it is held.

    A test session then keeps off the domain, whose balance_controller/state this
    bench would otherwise take for the graph's. Held until this process exits.
    """
    os.makedirs(DOMAIN_LOCK_DIR, exist_ok=True)
    fd = os.open(os.path.join(DOMAIN_LOCK_DIR, f'{domain_id}.lock'), os.O_RDWR | os.O_CREAT,
                 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _print_core(lead, res):
    probe = res['probe']
    print(f'{lead}  probe (FIFO {probe["priority"]}, every {probe["interval_ms"]} ms, '
          f'no work): {probe["late_over_0_5_ms"]} wake-ups > 0.5 ms late, '
          f'{probe["late_over_2_5_ms"]} > 2.5 ms, latest {probe["latest_ms"]:.2f} ms; '
          f'{probe["late_total_s"]:.3f} s late in all; core steal {res["core_steal_s"]} s, '
          f'irq {res["core_irq_s"]} s, softirq {res["core_softirq_s"]} s')
    if res.get('foreign_realtime_threads'):
        print(f'{lead}  real-time threads outside the graph: '
              + ', '.join(sorted(res['foreign_realtime_threads'])))


def main(argv=None):
    """Run the pinned graph in each configuration, print and write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measurement window in s (default 60, --quick 10)')
    parser.add_argument('--core', type=int, default=0, help='the core (default 0)')
    parser.add_argument('--configs', default=None,
                        help='comma-separated, of ' + ', '.join(CONFIGS) + f', {PROBE_ONLY} '
                        '(the probe alone) (default all; '
                        f'--quick {QUICK_CONFIGS})')
    parser.add_argument('--fifo', type=int, default=20, metavar='PRIORITY',
                        help='SCHED_FIFO priority of the -fifo and -rt configurations '
                             '(default 20)')
    parser.add_argument('--quick', action='store_true',
                        help=f'the short run of make bench: {QUICK_CONFIGS}, 10 s each')
    parser.add_argument('--json', default=DEFAULT_JSON)
    parser.add_argument('--keep-traces', default=None, metavar='DIR',
                        help='copy the loop traces of each configuration to DIR/<name>/')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 10.0, 60.0)
    args.configs = perf_output.quick_default(args, 'configs', QUICK_CONFIGS,
                                             ','.join(list(CONFIGS) + [PROBE_ONLY]))
    if not 1 <= args.fifo <= 99:
        parser.error(f'--fifo must be 1..99, got {args.fifo}')
    names = [n.strip() for n in args.configs.split(',') if n.strip()]
    unknown = [n for n in names if n not in CONFIGS and n != PROBE_ONLY]
    if unknown:
        parser.error(f'unknown configuration(s) {unknown}; known: {", ".join(CONFIGS)}')
    probe_priority = min(99, args.fifo + 1)
    if not fifo_allowed():
        skipped = [n for n in names if n != PROBE_ONLY and CONFIGS[n][1]]
        print('bench_one_core: SCHED_FIFO is refused here (chrt needs CAP_SYS_NICE or an '
              f'rtprio limit): skipping {skipped or "no configuration"}, the probe runs at '
              'the ordinary policy', file=sys.stderr)
        names = [n for n in names if n not in skipped]
        probe_priority = None
    nominal_s = _nominal_period_s()
    domain_lock = _lock_domain(int(os.environ['ROS_DOMAIN_ID']))
    if domain_lock is None:
        print(f'bench_one_core: ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]} is locked by '
              f'another run ({DOMAIN_LOCK_DIR}); choose another', file=sys.stderr)
        return 2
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
            if name == PROBE_ONLY:
                res = results[name] = run_probe_only(args.core, args.seconds, probe_priority)
                print(f'  {name}: the probe alone on the core, no graph, load '
                      f'{res["load_average_start"]:.1f}')
                _print_core('  ', res)
                continue
            composed, fifo, thread_rt = CONFIGS[name]
            extra = ['--realtime', str(args.fifo)] if thread_rt else []
            keep = os.path.join(args.keep_traces, name) if args.keep_traces else None
            res = run_config(node, spinner, composed, args.fifo if fifo else 0, args.core,
                             args.seconds, nominal_s, probe_priority, extra_args=extra,
                             keep_traces=keep)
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
            if res.get('stalled'):
                print(f'    STALLED after {res["stalled"]["after_s"]:.1f} s (no state for '
                      f'{res["stalled"]["silent_s"]:.1f} s), graph killed; busiest threads: '
                      + ', '.join(f'{t["thread"]} {t["policy"]} {t["cpu_s"]:.1f} s'
                                  for t in res['stalled']['busiest_threads']))
            causes = {k: v for k, v in (res.get('missed_by_cause') or {}).items() if v}
            if res.get('late_periods') is not None:
                print(f'    trace: {res["trace_missed_deadlines"]} missed in '
                      f'{res["trace_steps"]} periods; by cause: {causes or "none"}')
            _print_core('  ', res)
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
        figures.add('graph CPU', res.get('graph_cpu_pct'), '% of one core', name)
        figures.add('probe wake-ups over 2.5 ms late', res['probe']['late_over_2_5_ms'],
                    'wake-ups', name)
        figures.add('core steal time', res['core_steal_s'], 's', name)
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
