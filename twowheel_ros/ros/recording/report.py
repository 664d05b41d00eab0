"""
The main job: the full node graph against the simulator on the paper's scenarios.

`twowheel_report` (`make demo`) runs, for each scenario and controller, the real
executables through `twowheel_bringup --sim --lockstep` as separate processes,
records the graph's topics with `RunRecorder` into an MCAP bag and a `RunLog`,
scores the run with the same `metrics.compute_metrics` as the headless runner, runs
the headless runner for the same seed for comparison, and writes `<out>/index.md`
and `<out>/index.html`: the paper's claim beside each scenario's figures, the metric
and target tables, a figure comparing the controllers and one plot per run (wheels,
tilt, volts, heading, energy, payload, X-Y path); `<out>/summary.json` holds every
figure of the report with the commit that made it. Per run: `metrics.json`,
`graph.csv`, `headless/metrics.json`, `run.mcap`, `plot.png`.

Graph runs go `--jobs` at a time (default 2), each robot in a namespace of its own
on the one DDS domain (its bag keeps the graph's topic names), while the headless
runs go one at a time beside them. A progress line per run
shows the simulated time and the real-time factor (plain lines when stdout is not a
terminal).
"""

import argparse
import atexit
import concurrent.futures
import html
import json
import math
import multiprocessing
import os
import queue
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.parameter import Parameter

from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros import bringup
from twowheel_ros.ros import graph
from twowheel_ros.ros.infra.node_main import make_executor
from twowheel_ros.ros.recording.mcap_bag import McapBag
from twowheel_ros.ros.recording.progress import ProgressBoard
from twowheel_ros.ros.recording.run_recorder import RunRecorder
from twowheel_ros.scenarios import catalogue
from twowheel_ros.scenarios import metrics
from twowheel_ros.scenarios import targets
from twowheel_ros.scenarios.plots import plot_comparison
from twowheel_ros.scenarios.plots import plot_run
from twowheel_ros.scenarios.provenance import provenance
from twowheel_ros.scenarios.run_log import read_run_log_csv
import yaml

PAPER_SCENARIOS = ('step', 'staged', 'sine')
# lqr first: the default controller of the graph.
CONTROLLERS = ('lqr', 'paper_pd')
TABLE_KEYS = ('fell', 'settling_time_s', 'overshoot_pct', 'tracking_rms_deg', 'max_tilt_deg',
              'rms_tilt_deg', 'roller_contact_s', 'estimator_rms_deg', 'payload_max_error_mm',
              'lost_steps', 'energy_j')
PROGRESS_EVERY_S = 0.5


def _bringup_command():
    """Return the argv prefix that runs twowheel_bringup from this environment."""
    return [sys.executable, '-m', 'twowheel_ros.ros.bringup']


def _trajectory_command(scenario_name, overrides_path, namespace=''):
    """Return the argv of the graph's wheel_trajectory node for one scenario."""
    spec = next(s for s in graph.nodes('sim') if s.name == graph.SCENARIO_NODE)
    files = [graph.default_params_file('sim'), overrides_path]
    return bringup.resolve_command(spec) + graph.ros_args(spec, files, namespace=namespace,
                                                          scenario=scenario_name)


def _stop(proc):
    """Stop a child (and its process group) with SIGINT, then SIGKILL after 20 s."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _overrides_file(directory, controller, seed):
    """Write the parameter overrides of one run and return the file's path."""
    data = {
        '/**/sim': {'ros__parameters': {'seed': int(seed)}},
        '/**/balance_controller': {'ros__parameters': {
            'controller': controller, 'wait_for_trajectory': True}},
        # Scenario time 0 is sim time 0, and smooth references (sine) are sampled at the
        # control period as the headless runner samples them (the node's default, 20
        # ms, changes the linearly interpolated reference and so the run), so that the
        # graph run lines up with the headless one.
        '/**/wheel_trajectory': {'ros__parameters': {
            'start_time': 0.0, 'sample_period': CONTROL_PERIOD_S}},
    }
    path = os.path.join(directory, f'overrides_{controller}_{seed}.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(data, stream)
    return path


class _BagWithoutNamespace:
    """An McapBag front that records a namespaced robot under the graph's own names."""

    def __init__(self, bag, namespace):
        self._bag = bag
        self._prefix = namespace

    def _name(self, topic):
        if self._prefix and topic.startswith(self._prefix + '/'):
            return topic[len(self._prefix):]
        return topic

    def add_topic(self, topic, type_name):
        return self._bag.add_topic(self._name(topic), type_name)

    def write(self, topic, cdr_bytes, log_time_ns, publish_time_ns=None):
        return self._bag.write(self._name(topic), cdr_bytes, log_time_ns, publish_time_ns)


def run_graph(scenario, controller, seed, out_dir, env, wall_timeout_s, namespace='',
              progress=None, teardown=True):
    """
    Run one scenario on the ROS graph in lockstep and return its record.

    The robot runs in `namespace` ('' for none); `progress(sim_s, rtf)` is called about
    every PROGRESS_EVERY_S of wall time. Without `teardown` the recorder's node and
    context are left as they are, for a process that ends right after. Returns a dict
    with the RunLog (`log`), held-over values (`gaps`), messages per topic, supervisor
    trip, the bringup exit code, wall time and the bag path.
    """
    namespace = graph.normalise_namespace(namespace)
    bag_path = os.path.join(out_dir, 'run.mcap')
    bag = McapBag(bag_path)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    # The nodes' executor (node_main): the recorder must keep up with the lockstep graph.
    executor = make_executor(context=context)
    sim_time = Parameter('use_sim_time', Parameter.Type.BOOL, True)
    cli_args = ['--ros-args', '-r', f'/clock:={namespace}/clock'] if namespace else None
    # Deferred: the messages are read after the run, so the recorder keeps up with the
    # lockstep graph however loaded the machine is.
    recorder = RunRecorder(bag=_BagWithoutNamespace(bag, namespace), context=context,
                           parameter_overrides=[sim_time], namespace=namespace or None,
                           cli_args=cli_args, deferred=True)
    executor.add_node(recorder)
    last_report = [-math.inf]

    def spin():
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if progress is not None and now - last_report[0] >= PROGRESS_EVERY_S:
            last_report[0] = now
            progress(max(recorder.last_truth_s, 0.0), recorder.real_time_factor())

    with tempfile.TemporaryDirectory() as tmp:
        overrides = _overrides_file(tmp, controller, seed)
        log_path = os.path.join(out_dir, 'bringup.log')
        with open(log_path, 'w', encoding='utf-8') as log_stream:
            # The trajectory publisher starts only once the recorder hears the sim and is
            # matched to every publisher it scores: the controller holds sim time at 0
            # until a trajectory arrives, so the record starts at t = 0 however long
            # discovery takes (a state message sent before the match would be lost).
            cmd = _bringup_command() + ['--sim', '--lockstep', '--no-trajectory',
                                        '--params', overrides]
            if namespace:
                cmd += ['--namespace', namespace]
            start = time.monotonic()
            procs = [subprocess.Popen(cmd, env=env, stdout=log_stream,
                                      stderr=subprocess.STDOUT, start_new_session=True)]
            try:
                while ((recorder.received['sim/state'] == 0 or recorder.unmatched())
                       and procs[0].poll() is None
                       and time.monotonic() - start < wall_timeout_s):
                    spin()
                missing = recorder.unmatched()
                if missing or recorder.received['sim/state'] == 0:
                    print(f'[report] {scenario.name} / {controller}: the recorder is not '
                          f'matched to {missing or ["sim/state"]} after '
                          f'{time.monotonic() - start:.1f} s; starting anyway, the run '
                          'may miss its first samples', file=sys.stderr, flush=True)
                procs.append(subprocess.Popen(
                    _trajectory_command(scenario.name, overrides, namespace), env=env,
                    stdout=log_stream, stderr=subprocess.STDOUT, start_new_session=True))
                while (recorder.last_truth_s < scenario.duration_s
                       and time.monotonic() - start < wall_timeout_s
                       and all(proc.poll() is None for proc in procs)):
                    spin()
                wall_s = time.monotonic() - start
                # Let messages of the last samples arrive before stopping the graph.
                settle_end = time.monotonic() + 0.5
                while time.monotonic() < settle_end:
                    executor.spin_once(timeout_sec=0.05)
            finally:
                for proc in reversed(procs):
                    _stop(proc)
    recorder.finish()
    log, gaps = recorder.run_log(t_end_s=scenario.duration_s)
    record = {
        'log': log, 'gaps': gaps, 'received': dict(recorder.received),
        'bad_messages': recorder.bad_messages, 'tripped': recorder.supervisor_tripped(),
        'bringup_rc': procs[0].returncode, 'wall_s': wall_s, 'bag': bag_path,
        'sim_s': recorder.last_truth_s, 'rtf': recorder.real_time_factor(),
    }
    bag.close()
    if teardown:
        executor.remove_node(recorder)
        recorder.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    else:
        _KEPT.append((executor, recorder, context))
    return record


def run_headless(scenario, controller, seed, out_dir):
    """Run the headless runner for the same scenario and seed; return its metrics dict."""
    cmd = [sys.executable, '-m', 'twowheel_ros.scenarios.runner', '--scenario', scenario.name,
           '--controller', controller, '--seed', str(seed), '--out', out_dir,
           '--duration', repr(scenario.duration_s)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    with open(os.path.join(out_dir, 'metrics.json'), 'r', encoding='utf-8') as stream:
        return json.load(stream)


def _fmt(value):
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f'{value:.3g}' if abs(value) < 1000 else f'{value:.0f}'
    return str(value)


def _paper_lines(runs):
    """Return the markdown table of the paper's claims beside the graph's figures."""
    lines = ['| scenario | the paper reports | measured here | controller | value | '
             'verdict |', '| --- | --- | --- | --- | --- | --- |']
    for scenario, claim, measure, controller, value, verdict in targets.paper_claim_rows(runs):
        lines.append(f'| {scenario} | {claim} | {measure} | {controller} | {_fmt(value)} | '
                     f'{verdict} |')
    return lines


def write_documents(out, summary):
    """Write index.md and index.html from the summary of the runs."""
    runs = summary['runs']
    stamp = summary['provenance']
    md = ['# twowheel_ros: the node graph against the simulator', '',
          f'Generated {stamp["date"]} by `{stamp["command"]}` at commit '
          f'`{stamp["commit"]}`; {summary["wall_s"]:.0f} s wall in all, '
          f'{summary["jobs"]} graph runs at a time.', '',
          'Every run starts the real executables (`sim`, `balance_controller`, '
          '`wheel_trajectory`) through `twowheel_bringup --sim --lockstep`, records the '
          'topics into an MCAP bag, and scores the ground truth of `sim/state` with '
          '`twowheel_ros.scenarios.metrics`. Sensors are the realistic models (MD25 ramp '
          'and byte quantisation, '
          f'{default_vehicle_params().wheel_encoder_counts_per_rev}-count encoders, noisy '
          '13-bit accelerometer, Coulomb friction). The headless runner '
          '(`twowheel_scenario`, same seed) is shown beside each graph run.', '',
          '## What the paper reports, and what the graph measures', '',
          "The paper's three wheel-trajectory scenarios turn the vehicle on the spot "
          '(the wheels move in opposite directions). Its claims are qualitative; the '
          'column "measured here" names the metric that answers each one.', '']
    md += _paper_lines(runs)
    header = '| scenario | controller | source | ' + ' | '.join(TABLE_KEYS) + ' |'
    md += ['', '## Metrics', '', header, '|' + ' --- |' * (3 + len(TABLE_KEYS))]
    for run in runs:
        for source, result in (('graph', run['metrics']), ('headless', run['headless'])):
            if result is None:
                continue
            md.append(f'| {run["scenario"]} | {run["controller"]} | {source} | '
                      + ' | '.join(_fmt(result.get(k)) for k in TABLE_KEYS) + ' |')
    md += ['', '## Control targets (realistic sensors, graph runs)', '',
           '| scenario | controller | target | value | verdict |',
           '| --- | --- | --- | --- | --- |']
    for scenario, controller, text, value, verdict in targets.target_rows(runs):
        md.append(f'| {scenario} | {controller} | {text} | {_fmt(value)} | {verdict} |')
    if summary.get('comparison'):
        md += ['', '## The two controllers', '',
               'The left wheel against its reference, the true tilt and the energy drawn, '
               'per scenario, for each controller (graph runs).', '',
               f'![controllers compared]({summary["comparison"]})']
    md += ['', '## Runs', '']
    for run in runs:
        md += [f'### {run["scenario"]} / {run["controller"]}', '',
               f'Simulated {run["sim_s"]:.1f} s; {run["wall_s"]:.1f} s wall from bringup '
               f'to the last sample; lockstep real-time factor {run["rtf"]:.2f} (from the '
               f'first sample to the last); {run["samples"]} samples; '
               f'{run["gaps"]} values held over from dropped messages; bringup exit '
               f'{run["bringup_rc"]}. Files: `{run["dir"]}/`.', '',
               f'![{run["scenario"]} {run["controller"]}]({run["dir"]}/plot.png)', '']
    with open(os.path.join(out, 'index.md'), 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(md) + '\n')
    with open(os.path.join(out, 'index.html'), 'w', encoding='utf-8') as stream:
        stream.write(markdown_to_html(md))


def markdown_to_html(md):
    """Return the HTML page of the report's markdown lines (headings, tables, images)."""
    body = ['<!DOCTYPE html><html><head><meta charset="utf-8">',
            '<title>twowheel_ros report</title>',
            '<style>body{font-family:sans-serif;max-width:1200px;margin:auto}'
            'table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}'
            '</style></head><body>']
    in_table = False
    for line in md:
        if line.startswith('|'):
            cells = [html.escape(c.strip()) for c in line.strip('|').split('|')]
            if set(''.join(cells)) <= set('- '):
                continue
            if not in_table:
                body.append('<table>')
                in_table = True
            body.append('<tr>' + ''.join(f'<td>{c}</td>' for c in cells) + '</tr>')
            continue
        if in_table:
            body.append('</table>')
            in_table = False
        if line.startswith('#'):
            level = len(line) - len(line.lstrip('#'))
            body.append(f'<h{level}>{html.escape(line.lstrip("# "))}</h{level}>')
        elif line.startswith('!['):
            src = line[line.index('(') + 1:-1]
            body.append(f'<img src="{html.escape(src)}" width="900">')
        elif line:
            body.append(f'<p>{html.escape(line)}</p>')
    if in_table:
        body.append('</table>')
    body.append('</body></html>')
    return '\n'.join(body) + '\n'


def parse_args(argv=None):
    """Parse the command line of twowheel_report."""
    parser = argparse.ArgumentParser(
        prog='twowheel_report',
        description='Run the node graph against the simulator on the scenarios and write '
                    'a report with plots.')
    parser.add_argument('--out', default='report', help='output directory (default report)')
    parser.add_argument('--scenarios', default=','.join(PAPER_SCENARIOS),
                        help="comma-separated scenarios (default: the paper's: "
                             f'{",".join(PAPER_SCENARIOS)})')
    parser.add_argument('--controllers', default=','.join(CONTROLLERS),
                        help='comma-separated controllers (default lqr,paper_pd)')
    parser.add_argument('--seed', type=int, default=0, help='simulator seed (default 0)')
    parser.add_argument('--duration', type=float, default=None,
                        help='shorten every scenario to this many seconds (for smoke runs)')
    parser.add_argument('--no-headless', action='store_true',
                        help='skip the headless comparison runs')
    parser.add_argument('--jobs', type=int, default=2,
                        help='graph runs at a time, each robot in its own namespace '
                             '(default 2)')
    parser.add_argument('--wall-timeout', type=float, default=600.0,
                        help='wall seconds a single graph run may take (default 600)')
    args = parser.parse_args(argv)
    args.scenarios = [s for s in args.scenarios.split(',') if s]
    args.controllers = [c for c in args.controllers.split(',') if c]
    for name in args.scenarios:
        if name not in catalogue.SCENARIO_NAMES:
            parser.error(f'unknown scenario {name!r}: expected one of '
                         f'{", ".join(catalogue.SCENARIO_NAMES)}')
    for name in args.controllers:
        if name not in CONTROLLERS:
            parser.error(f'unknown controller {name!r}: expected one of {", ".join(CONTROLLERS)}')
    if args.jobs < 1:
        parser.error(f'--jobs must be at least 1, got {args.jobs}')
    return args


def _graph_env():
    env = dict(os.environ)
    # DDS must stay on this machine; a domain of its own unless the caller chose one.
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 90 + 1))
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def lost_samples(duration_s, rows):
    """
    Return how many truth samples a recorded run of `duration_s` (s) lacks.

    A full run has one sample per control period from t = 0 to the end, as the
    headless runner logs them; a recorder that fell too far behind has fewer.
    """
    expected = int(round(duration_s / CONTROL_PERIOD_S)) + 1
    return max(expected - int(rows), 0)


_PROGRESS = {'queue': None}
# A worker process runs one graph run and ends without tearing its DDS participant
# down: Fast DDS 2.14 can deadlock destroying a participant while it processes the
# removal of another (its graph's, just stopped), and the process end frees it anyway.
_KEPT = []


def _init_worker(progress_queue):
    _PROGRESS['queue'] = progress_queue
    # Registered after rclpy's own handlers, so it runs first: no teardown at exit.
    atexit.register(os._exit, 0)


def _post(*values):
    if _PROGRESS['queue'] is not None:
        _PROGRESS['queue'].put(values)


def graph_task(task):
    """
    Run, score, record and plot one graph run (in a worker process); return its run.

    The run is a dict of plain values (for summary.json), or {'failure': text}.
    """
    name, controller, seed = task['scenario'], task['controller'], task['seed']
    rel, run_dir = task['rel'], task['run_dir']
    params = default_vehicle_params()
    scenario = catalogue.build_scenario(name, params, duration_s=task['duration'])
    total_s = scenario.duration_s
    os.makedirs(run_dir, exist_ok=True)
    start = time.monotonic()
    _post(rel, 'starting', math.nan, total_s, None, 0.0)
    record = run_graph(
        scenario, controller, seed, run_dir, task['env'], task['wall_timeout'],
        namespace=task['namespace'],
        progress=lambda sim_s, rtf: _post(rel, 'running', sim_s, total_s, rtf,
                                          time.monotonic() - start), teardown=False)
    log = record['log']
    if len(log) == 0:
        _post(rel, 'FAILED', math.nan, total_s, None, time.monotonic() - start)
        return {'failure': f'{rel}: the graph produced no samples (see {rel}/bringup.log)'}
    result = metrics.compute_metrics(log, scenario, controller, 'realistic', seed,
                                     supervisor_tripped=record['tripped'])
    metrics.write_metrics_json(os.path.join(run_dir, 'metrics.json'), result)
    log.write_csv(os.path.join(run_dir, 'graph.csv'))
    plot_run(log.arrays(), f'{name} / {controller} (ROS graph, realistic sensors, '
             f'seed {seed})', os.path.join(run_dir, 'plot.png'), params)
    covered = record['sim_s'] + 1e-6 >= scenario.duration_s
    problems = []
    if not covered:
        problems.append(f'{rel}: graph stopped at {record["sim_s"]:.2f} s of '
                        f'{scenario.duration_s:.1f} s')
    lost = lost_samples(scenario.duration_s, len(log)) if covered else 0
    if lost:
        problems.append(f'{rel}: the recorder lost {lost} sim/state samples; its metrics '
                        'cover the rest only (a loaded machine: rerun when it is quieter)')
    _post(rel, 'done', record['sim_s'], total_s, record['rtf'], time.monotonic() - start)
    with open(os.path.join(run_dir, 'metrics.json'), 'r', encoding='utf-8') as stream:
        scored = json.load(stream)
    return {
        'scenario': name, 'controller': controller, 'seed': seed, 'dir': rel,
        'metrics': scored, 'gaps': record['gaps'], 'samples': len(log),
        'sim_s': max(record['sim_s'], 0.0), 'wall_s': record['wall_s'], 'rtf': record['rtf'],
        'bringup_rc': record['bringup_rc'], 'problems': problems,
    }


def _headless_task(task, progress_queue):
    label = task['rel'] + ' (headless)'
    start = time.monotonic()
    progress_queue.put((label, 'running', math.nan, None, None, 0.0))
    params = default_vehicle_params()
    scenario = catalogue.build_scenario(task['scenario'], params, duration_s=task['duration'])
    result = run_headless(scenario, task['controller'], task['seed'],
                          os.path.join(task['run_dir'], 'headless'))
    progress_queue.put((label, 'done', scenario.duration_s, scenario.duration_s,
                        result.get('real_time_factor'), time.monotonic() - start))
    return result


def _tasks(args, out, env):
    """Return the graph run tasks, the longest first so that the lanes finish together."""
    tasks = []
    for name in args.scenarios:
        duration = catalogue.build_scenario(name, default_vehicle_params(),
                                            duration_s=args.duration).duration_s
        for controller in args.controllers:
            rel = f'{name}_{controller}'
            tasks.append({
                'scenario': name, 'controller': controller, 'seed': args.seed,
                'duration': args.duration, 'rel': rel, 'run_dir': os.path.join(out, rel),
                'env': env, 'wall_timeout': args.wall_timeout, 'length_s': duration,
                # One robot per namespace when several share the domain at once.
                'namespace': f'/report_{rel}' if args.jobs > 1 else '',
            })
    return sorted(tasks, key=lambda t: -t['length_s'])


def _drain(progress_queue, board):
    while True:
        try:
            values = progress_queue.get_nowait()
        except queue.Empty:
            return
        board.update(*values)


def _comparison(out, runs, controllers):
    """Plot the controllers side by side per scenario; return the file name or None."""
    by_scenario = {}
    for run in runs:
        path = os.path.join(out, run['dir'], 'graph.csv')
        by_scenario.setdefault(run['scenario'], {})[run['controller']] = \
            read_run_log_csv(path).arrays()
    shown = {name: cols for name, cols in by_scenario.items() if len(cols) > 1}
    if not shown:
        return None
    plot_comparison(shown, f'{" vs ".join(controllers)}: ROS graph, realistic sensors',
                    os.path.join(out, 'controllers.png'))
    return 'controllers.png'


def main(argv=None):
    """Run `twowheel_report`."""
    args = parse_args(argv)
    command = 'twowheel_report ' + ' '.join(argv if argv is not None else sys.argv[1:])
    env = _graph_env()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    started = time.monotonic()
    tasks = _tasks(args, out, env)
    board = ProgressBoard()
    # Spawned workers: each graph run gets a fresh interpreter with no rclpy state.
    context = multiprocessing.get_context('spawn')
    progress_queue = context.Queue()
    with concurrent.futures.ProcessPoolExecutor(
            max_workers=min(args.jobs, len(tasks)) or 1, mp_context=context,
            initializer=_init_worker, initargs=(progress_queue,),
            max_tasks_per_child=1) as graph_pool, \
            concurrent.futures.ThreadPoolExecutor(max_workers=1) as headless_pool:
        graph_futures = {t['rel']: graph_pool.submit(graph_task, t) for t in tasks}
        headless_futures = {} if args.no_headless else {
            t['rel']: headless_pool.submit(_headless_task, t, progress_queue) for t in tasks}
        pending = set(graph_futures.values()) | set(headless_futures.values())
        while pending:
            pending = concurrent.futures.wait(pending, timeout=0.2).not_done
            _drain(progress_queue, board)
        _drain(progress_queue, board)
    board.close()
    runs = []
    failures = []
    for task in sorted(tasks, key=lambda t: (args.scenarios.index(t['scenario']),
                                             args.controllers.index(t['controller']))):
        try:
            run = graph_futures[task['rel']].result()
        except Exception as exc:  # noqa: B902 - a failed run must not lose the others
            run = {'failure': f'{task["rel"]}: the graph run failed: {exc!r}'}
        if 'failure' in run:
            failures.append(run['failure'])
            continue
        failures += run.pop('problems')
        future = headless_futures.get(task['rel'])
        try:
            run['headless'] = future.result() if future is not None else None
        except (OSError, subprocess.CalledProcessError) as exc:
            run['headless'] = None
            failures.append(f'{task["rel"]}: the headless run failed: {exc}')
        runs.append(run)
        print(f'[report] {run["scenario"]} / {run["controller"]}: '
              f'fell={run["metrics"]["fell"]} max_tilt={_fmt(run["metrics"]["max_tilt_deg"])} '
              f'deg, {run["sim_s"]:.1f} s simulated in {run["wall_s"]:.1f} s', flush=True)
    summary = provenance(command)
    summary = {
        'provenance': summary, 'jobs': args.jobs, 'seed': args.seed,
        'comparison': _comparison(out, runs, args.controllers), 'runs': runs,
        'paper_claims': [dict(zip(('scenario', 'claim', 'measure', 'controller', 'value',
                                   'verdict'), row)) for row in targets.paper_claim_rows(runs)],
        'targets': [dict(zip(('scenario', 'controller', 'target', 'value', 'verdict'), row))
                    for row in targets.target_rows(runs)],
        'failures': failures, 'wall_s': time.monotonic() - started}
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as stream:
        json.dump(json_safe(summary), stream, indent=1, allow_nan=False)
        stream.write('\n')
    write_documents(out, summary)
    print(f'[report] wrote {os.path.join(out, "index.md")}, index.html and summary.json '
          f'in {summary["wall_s"]:.0f} s', flush=True)
    for failure in failures:
        print(f'[report] FAILED: {failure}', file=sys.stderr, flush=True)
    return 1 if failures else 0


def json_safe(value):
    """Return `value` with every non-finite float (NaN, inf) replaced by None."""
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


if __name__ == '__main__':
    sys.exit(main())
