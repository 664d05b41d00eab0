"""
The main job: the full node graph against the simulator on the paper's scenarios.

`twowheel_report` (`make demo`) runs, for each scenario and controller, the real
executables through `twowheel_bringup --sim --lockstep` as separate processes on a
private DDS domain, records the graph's topics with `RunRecorder` into an MCAP bag
and a `RunLog`, scores the run with the same `metrics.compute_metrics` as the
headless runner, runs the headless runner for the same seed for comparison, and
writes `<out>/index.md` and `<out>/index.html` with the tables and one plot per run,
plus per run: `metrics.json`, `graph.csv`, `headless_metrics.json`, `run.mcap`.
"""

import argparse
import datetime
import html
import json
import math
import os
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
from twowheel_ros.ros.recording.run_recorder import RunRecorder
from twowheel_ros.scenarios import catalogue
from twowheel_ros.scenarios import metrics
from twowheel_ros.scenarios.plots import plot_run
import yaml

PAPER_SCENARIOS = ('step', 'staged', 'sine')
# lqr first: the default controller of the graph (doc/control.md).
CONTROLLERS = ('lqr', 'paper_pd')
# The control targets for the better controller, realistic sensors (doc/control.md):
# (key, limit, text).
TARGETS = {
    'step': (('settling_time_s', 2.0, 'settles < 2 s'), ('overshoot_pct', 5.0, 'overshoot < 5 %'),
             ('max_tilt_deg', 3.0, 'max tilt < 3 deg')),
    'staged': (('overshoot_pct', 5.0, 'overshoot < 5 %'),
               ('max_tilt_deg', 3.0, 'max tilt < 3 deg')),
    'sine': (('tracking_rms_deg', 0.5, 'tracking RMS < 0.5 deg'),
             ('max_tilt_deg', 3.0, 'max tilt < 3 deg'),
             ('estimator_rms_deg', 0.3, 'estimator RMS < 0.3 deg')),
    'payload': (('max_tilt_deg', 2.0, 'max tilt < 2 deg'),),
    'combined': (('max_tilt_deg', 3.0, 'max tilt < 3 deg'),
                 ('estimator_rms_deg', 0.3, 'estimator RMS < 0.3 deg')),
    'drive': (('max_tilt_deg', 3.0, 'max tilt < 3 deg'),),
}
TABLE_KEYS = ('fell', 'settling_time_s', 'overshoot_pct', 'tracking_rms_deg', 'max_tilt_deg',
              'rms_tilt_deg', 'roller_contact_s', 'estimator_rms_deg', 'payload_max_error_mm',
              'lost_steps', 'energy_j')


def _bringup_command():
    """Return the argv prefix that runs twowheel_bringup from this environment."""
    return [sys.executable, '-m', 'twowheel_ros.ros.bringup']


def _trajectory_command(scenario_name, overrides_path):
    """Return the argv of the graph's wheel_trajectory node for one scenario."""
    spec = next(s for s in graph.nodes('sim') if s.name == graph.SCENARIO_NODE)
    files = [graph.default_params_file('sim'), overrides_path]
    return bringup.resolve_command(spec) + graph.ros_args(spec, files, scenario=scenario_name)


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


def run_graph(scenario, controller, seed, out_dir, env, wall_timeout_s):
    """
    Run one scenario on the ROS graph in lockstep and return its record.

    Returns a dict with the RunLog (`log`), held-over values (`gaps`), messages per
    topic, supervisor trip, the bringup exit code, wall time and the bag path.
    """
    bag_path = os.path.join(out_dir, 'run.mcap')
    bag = McapBag(bag_path)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    # The nodes' executor (node_main): the recorder must keep up with the lockstep graph.
    executor = make_executor(context=context)
    sim_time = Parameter('use_sim_time', Parameter.Type.BOOL, True)
    recorder = RunRecorder(bag=bag, context=context, parameter_overrides=[sim_time])
    executor.add_node(recorder)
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
            start = time.monotonic()
            procs = [subprocess.Popen(cmd, env=env, stdout=log_stream,
                                      stderr=subprocess.STDOUT, start_new_session=True)]
            try:
                while ((recorder.received['sim/state'] == 0 or recorder.unmatched())
                       and procs[0].poll() is None
                       and time.monotonic() - start < wall_timeout_s):
                    executor.spin_once(timeout_sec=0.05)
                missing = recorder.unmatched()
                if missing or recorder.received['sim/state'] == 0:
                    print(f'[report] {scenario.name} / {controller}: the recorder is not '
                          f'matched to {missing or ["sim/state"]} after '
                          f'{time.monotonic() - start:.1f} s; starting anyway, the run '
                          'may miss its first samples', file=sys.stderr, flush=True)
                procs.append(subprocess.Popen(
                    _trajectory_command(scenario.name, overrides), env=env, stdout=log_stream,
                    stderr=subprocess.STDOUT, start_new_session=True))
                while (recorder.last_truth_s < scenario.duration_s
                       and time.monotonic() - start < wall_timeout_s
                       and all(proc.poll() is None for proc in procs)):
                    executor.spin_once(timeout_sec=0.05)
                wall_s = time.monotonic() - start
                # Let messages of the last samples arrive before stopping the graph.
                settle_end = time.monotonic() + 0.5
                while time.monotonic() < settle_end:
                    executor.spin_once(timeout_sec=0.05)
            finally:
                for proc in reversed(procs):
                    _stop(proc)
    log, gaps = recorder.run_log(t_end_s=scenario.duration_s)
    record = {
        'log': log, 'gaps': gaps, 'received': dict(recorder.received),
        'bad_messages': recorder.bad_messages, 'tripped': recorder.supervisor_tripped(),
        'bringup_rc': procs[0].returncode, 'wall_s': wall_s, 'bag': bag_path,
        'sim_s': recorder.last_truth_s, 'rtf': recorder.real_time_factor(),
    }
    executor.remove_node(recorder)
    recorder.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=context)
    bag.close()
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


def _target_lines(name, result):
    lines = []
    for key, limit, text in TARGETS.get(name, ()):
        value = result.get(key)
        if value is None and key == 'settling_time_s' and result.get('settled') is False:
            verdict = 'MISSED (never settled)'
        elif value is None:
            verdict = 'not scored'
        else:
            # A NaN (e.g. tracking after a fall reset the references) is not a pass.
            verdict = 'met' if value < limit else 'MISSED'
        lines.append((text, _fmt(value), verdict))
    return lines


def write_documents(out, runs, started, command):
    """Write index.md and index.html from the list of run results."""
    md = ['# twowheel_ros: the node graph against the simulator', '',
          f'Generated {started} by `{command}`.', '',
          'Every run starts the real executables (`sim`, `balance_controller`, '
          '`wheel_trajectory`) through `twowheel_bringup --sim --lockstep` on a private '
          'DDS domain, records the topics into an MCAP bag, and scores the ground truth '
          'of `sim/state` with `twowheel_ros.scenarios.metrics`. Sensors are the realistic models '
          '(MD25 ramp and byte quantisation, '
          f'{default_vehicle_params().wheel_encoder_counts_per_rev}-count encoders, noisy 13-bit '
          'accelerometer, Coulomb friction). The headless runner '
          '(`twowheel_scenario`, same seed) is shown beside each graph run.', '']
    header = '| scenario | controller | source | ' + ' | '.join(TABLE_KEYS) + ' |'
    md += ['## Metrics', '', header, '|' + ' --- |' * (3 + len(TABLE_KEYS))]
    for run in runs:
        for source, result in (('graph', run['metrics']), ('headless', run['headless'])):
            if result is None:
                continue
            md.append(f'| {run["scenario"]} | {run["controller"]} | {source} | '
                      + ' | '.join(_fmt(result.get(k)) for k in TABLE_KEYS) + ' |')
    md += ['', '## Control targets (graph runs)', '',
           '| scenario | controller | target | value | verdict |',
           '| --- | --- | --- | --- | --- |']
    for run in runs:
        for text, value, verdict in _target_lines(run['scenario'], run['metrics']):
            md.append(f'| {run["scenario"]} | {run["controller"]} | {text} | {value} | '
                      f'{verdict} |')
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
    body = ['<!DOCTYPE html><html><head><meta charset="utf-8">',
            '<title>twowheel_ros report</title>',
            '<style>body{font-family:sans-serif;max-width:1100px;margin:auto}'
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
            body.append(f'<img src="{html.escape(src)}" width="800">')
        elif line:
            body.append(f'<p>{html.escape(line)}</p>')
    if in_table:
        body.append('</table>')
    body.append('</body></html>')
    with open(os.path.join(out, 'index.html'), 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(body) + '\n')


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


def main(argv=None):
    """Run `twowheel_report`."""
    args = parse_args(argv)
    started = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    command = 'twowheel_report ' + ' '.join(argv if argv is not None else sys.argv[1:])
    env = _graph_env()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    params = default_vehicle_params()
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    runs = []
    failures = []
    for name in args.scenarios:
        scenario = catalogue.build_scenario(name, params, duration_s=args.duration)
        for controller in args.controllers:
            rel = f'{name}_{controller}'
            run_dir = os.path.join(out, rel)
            os.makedirs(run_dir, exist_ok=True)
            print(f'[report] {name} / {controller}: graph run ...', flush=True)
            record = run_graph(scenario, controller, args.seed, run_dir, env,
                               args.wall_timeout)
            log = record['log']
            if len(log) == 0:
                failures.append(f'{rel}: the graph produced no samples (see '
                                f'{rel}/bringup.log)')
                continue
            result = metrics.compute_metrics(log, scenario, controller, 'realistic', args.seed,
                                             supervisor_tripped=record['tripped'])
            metrics.write_metrics_json(os.path.join(run_dir, 'metrics.json'), result)
            log.write_csv(os.path.join(run_dir, 'graph.csv'))
            plot_run(log.arrays(), f'{name} / {controller} (ROS graph, realistic sensors, '
                     f'seed {args.seed})', os.path.join(run_dir, 'plot.png'))
            headless = None
            if not args.no_headless:
                print(f'[report] {name} / {controller}: headless run ...', flush=True)
                headless_dir = os.path.join(run_dir, 'headless')
                headless = run_headless(scenario, controller, args.seed, headless_dir)
            covered = record['sim_s'] + 1e-6 >= scenario.duration_s
            if not covered:
                failures.append(f'{rel}: graph stopped at {record["sim_s"]:.2f} s of '
                                f'{scenario.duration_s:.1f} s')
            lost = lost_samples(scenario.duration_s, len(log)) if covered else 0
            if lost:
                failures.append(f'{rel}: the recorder lost {lost} sim/state samples; its '
                                f'metrics cover the rest only (a loaded machine: rerun when '
                                f'it is quieter)')
            runs.append({
                'scenario': name, 'controller': controller, 'dir': rel, 'metrics': result,
                'headless': headless, 'gaps': record['gaps'], 'samples': len(log),
                'sim_s': max(record['sim_s'], 0.0), 'wall_s': record['wall_s'],
                'rtf': record['rtf'],
                'bringup_rc': record['bringup_rc'],
            })
            print(f'[report] {name} / {controller}: fell={result["fell"]} '
                  f'max_tilt={_fmt(result["max_tilt_deg"])} deg, '
                  f'{record["sim_s"]:.1f} s simulated in {record["wall_s"]:.1f} s', flush=True)
    write_documents(out, runs, started, command)
    print(f'[report] wrote {os.path.join(out, "index.md")} and index.html', flush=True)
    for failure in failures:
        print(f'[report] FAILED: {failure}', file=sys.stderr, flush=True)
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
