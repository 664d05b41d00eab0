"""
Regenerate the result tables of doc/results.md and doc/performance.md from JSON (`make tables`).

    .venv/bin/python tools/results_tables.py [--collect] [--check]

The tables are rendered from the JSON files in `doc/data/`, which are committed:

- `demo.json`: the summary of the `make demo` report (`report/summary.json`): every
  graph run's metrics with the headless runner's beside them;
- `bench_<study>.json`: a control study of bench/experiments/ (`bench/results/`);
- `perf.json`: the speed benches of `make bench` (`bench/results/perf.json`).

`--collect` first copies those of the fresh results that exist (`report/summary.json`,
`bench/results/*.json`) into `doc/data/`. Every table is stamped with the command that
produced its figures, the commit, the date and the machine. Each table sits between
`<!-- generated: NAME -->` and `<!-- end generated: NAME -->` markers: only the text
between them is replaced, so prose written around them stays. `--check` writes
nothing and exits 1 if a document differs from what the JSON gives.
"""

import argparse
import glob
import json
import math
import os
import re
import shutil
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join('doc', 'data')
RESULTS_DOC = os.path.join('doc', 'results.md')
PERFORMANCE_DOC = os.path.join('doc', 'performance.md')
COMMAND = 'make tables'
# The headline metrics of the demo table (metrics.json keys, with their units).
DEMO_KEYS = (('fell', 'fell'), ('settling_time_s', 'settling (s)'),
             ('overshoot_pct', 'overshoot (%)'), ('tracking_rms_deg', 'tracking RMS (deg)'),
             ('max_tilt_deg', 'max tilt (deg)'), ('rms_tilt_deg', 'RMS tilt (deg)'),
             ('estimator_rms_deg', 'estimator RMS (deg)'), ('energy_j', 'energy (J)'))
RESULTS_HEAD = """# Results

The figures of the scenarios and the control studies, each table generated from the
JSON in `doc/data/` by `make tables` (`tools/results_tables.py`); the line above each
table names the command that measured it, the commit and the machine. To bring a
table up to date, rerun that command, then `make tables` (it collects the fresh JSON
into `doc/data/` and rewrites the tables).
"""
PERFORMANCE_HEAD = """# Performance

The speed benches of `make bench` (`bench/perf/`), generated from
`doc/data/perf.json` by `make tables` (`tools/results_tables.py`). Times are
percentiles over many samples; ratios compare a figure with another measured in
the same run, or with its floor.
"""


def fmt(value):
    """Return a table cell: 3 significant digits, 'yes'/'no', '-' for None."""
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, (int, float)):
        value = float(value)
        if not math.isfinite(value):
            return 'nan'
        if value == int(value) and abs(value) < 1e6:
            return str(int(value))
        return f'{value:.3g}' if abs(value) < 1000 else f'{value:.0f}'
    return str(value).replace('|', '/')


def table(header, rows):
    """Return the lines of a markdown table."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + ' --- |' * len(header)]
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return lines


def stamp(source, prov):
    """Return the line that says where a table's figures came from."""
    machine = prov.get('machine') or {}
    where = ', '.join(str(part) for part in (
        machine.get('cpu'), f'{machine.get("cores")} cores' if machine.get('cores') else None,
        f'load {machine["load_average_1min"]}' if 'load_average_1min' in machine else None)
        if part)
    return (f'_Measured by `{prov.get("command")}` at commit `{prov.get("commit")}` on '
            f'{prov.get("date")} ({where}); table by `{COMMAND}` from `{source}`._')


def _cell(value, spec):
    if value is None:
        return '-'
    if isinstance(value, float) and not math.isfinite(value):
        return 'nan'
    try:
        return spec.format(value).replace('|', '/')
    except (ValueError, TypeError):
        return fmt(value)


def demo_tables(data, source):
    """Return {name: (heading, lines)} of the tables from the demo report's summary."""
    runs = data['runs']
    head = [stamp(source, data['provenance']), '']
    paper = [(r['scenario'], r['claim'], r['measure'], r['controller'], fmt(r['value']),
              r['verdict']) for r in data.get('paper_claims', [])]
    out = {
        'demo-paper': ("The paper's scenarios on the ROS graph: the paper's claims beside "
                       'the measured figures',
                       head + table(('scenario', 'the paper reports', 'measured here',
                                     'controller', 'value', 'verdict'), paper)),
    }
    rows = []
    for run in runs:
        for label, result in (('graph', run['metrics']), ('headless', run.get('headless'))):
            if result:
                rows.append([run['scenario'], run['controller'], label]
                            + [fmt(result.get(key)) for key, _ in DEMO_KEYS])
    out['demo-metrics'] = ('The metrics of the graph runs and of the headless runner',
                           head + table(['scenario', 'controller', 'run']
                                        + [label for _, label in DEMO_KEYS], rows))
    target_rows = [(r['scenario'], r['controller'], r['target'], fmt(r['value']),
                    r['verdict']) for r in data.get('targets', [])]
    out['demo-targets'] = ('The control targets (realistic sensors, graph runs)',
                           head + table(('scenario', 'controller', 'target', 'value',
                                         'verdict'), target_rows))
    speed = [(run['scenario'], run['controller'], fmt(run['sim_s']), fmt(run['wall_s']),
              fmt(run['rtf'])) for run in runs]
    out['demo-speed'] = ('How long the report takes', head + [
        f'{fmt(data["wall_s"])} s wall for the whole report, {data["jobs"]} graph runs at '
        'a time with the headless runs beside them.', ''] + table(
        ('scenario', 'controller', 'simulated (s)', 'wall (s)', 'lockstep real-time factor'),
        speed))
    return out


def study_tables(data, source):
    """Return {name: (heading, lines)} of a control study's tables (bench/experiments/)."""
    name = data['study']
    lines = [stamp(source, data['provenance']), '', data['title'], '']
    columns = data['columns']
    lines += table([c['header'] for c in columns],
                   [[_cell(row.get(c['key']), c['format']) for c in columns]
                    for row in data['rows']])
    for note in data.get('notes', []):
        lines += ['', note]
    heading = f'Control study `bench/experiments/{name}.py`'
    out = {name: (heading, lines)}
    for i, extra in enumerate(data.get('tables', [])):
        columns = extra['columns']
        out[f'{name}-{i + 1}'] = (f'{heading}: {extra["title"]}', [
            stamp(source, data['provenance']), ''] + table(
            [c['header'] for c in columns],
            [[_cell(row.get(c['key']), c['format']) for c in columns]
             for row in extra['rows']]))
    return out


def perf_tables(data, source):
    """Return {name: (heading, lines)} of the speed benches' tables and the ratios."""
    out = {}
    for bench in data['benches']:
        status = '' if bench['rc'] == 0 else f' (exit {bench["rc"]})'
        settings = ', '.join(f'{k} {v}' for k, v in sorted(bench['settings'].items()))
        lines = [stamp(source, data), '',
                 f'`bench/perf/{bench["name"]}.py`{status}: {bench["wall_s"]} s wall; '
                 f'{settings or "defaults"}.', '']
        lines += table(('part', 'figure', 'value', 'unit'),
                       [(row['group'] or '-', row['name'], fmt(row['value']), row['unit'])
                        for row in bench['figures']])
        out[bench['name']] = (f'`bench/perf/{bench["name"]}.py`', lines)
    out['perf-ratios'] = ('Ratios across the benches', [stamp(source, data), ''] + table(
        ('between', 'figure', 'value', 'unit'),
        [(row['group'], row['name'], fmt(row['value']), row['unit'])
         for row in data.get('ratios', [])]))
    return out


# The CPU benchmark's graphs, in table order, with the CPU target of each (% of a core).
CPU_GRAPHS = (('robot', 'robot, separate processes', 30),
              ('robot-composed', 'robot, composed', 20),
              ('sim', 'sim, separate processes', 40),
              ('sim-composed', 'sim, composed', None))


def _bench_stamp(data, source):
    load = ''
    if data.get('load_average_start') is not None:
        load = (f', load {fmt(data["load_average_start"])} to '
                f'{fmt(data.get("load_average_end"))}')
    return (f'_Measured by `{data.get("command")}` at commit `{data.get("commit")}` '
            f'({data.get("cpu_count")} cores{load}); table by `{COMMAND}` from `{source}`._')


def cpu_graph_tables(data, source):
    """Return the table of `bench_cpu_graph.py`: each graph beside its baseline run."""
    results = data['results']
    rows = []
    for key, label, target in CPU_GRAPHS:
        now = results.get(key)
        if now is None:
            continue
        base = results.get(f'baseline-{key}') or {}
        own_pct = sum(proc['own_pct'] for proc in now['processes'].values())
        ratios = data.get('floor_ratios') or {}
        floor = ratios.get(key) or {}
        base_floor = ratios.get(f'baseline-{key}') or {}
        rows.append((label, fmt(base.get('total_cpu_pct_at_rate')),
                     fmt(now.get('total_cpu_pct_at_rate')), fmt(now['total_ms_per_period']),
                     fmt(own_pct), fmt(floor.get('floor_cpu_pct_at_rate')),
                     fmt(floor.get('floor_ms_per_period')),
                     fmt(base_floor.get('ratio_at_rate')), fmt(floor.get('ratio_at_rate')),
                     fmt(now['control_steps_per_s']), fmt(target)))
    header = ('graph', f'baseline {data.get("baseline") or "-"}', 'now', 'ms per step now',
              "nodes' own code now", 'ROS floor', 'floor ms per step', 'baseline / floor',
              'now / floor', 'steps/s', 'target')
    lines = [_bench_stamp(data, source), '',
             'CPU of the whole graph in % of one core at the nominal rate (ms of CPU per '
             'control step times the rate), median of the runs; the ROS floor is the same '
             "graph's nodes with their topics, rates, QoS and message bytes and none of "
             'their own work (`bench/perf/ros_floor_graph.py`).', ''] + table(header, rows)
    return {'cpu-graph': ('`bench/perf/bench_cpu_graph.py`', lines)}


def one_core_tables(data, source):
    """Return the tables of `bench_one_core.py`: period jitter, missed deadlines, causes."""
    rows = []
    for key, run in sorted(data['results'].items()):
        # The loop's own trace where there is one; else what the observer received.
        timed = run.get('trace_jitter') or run
        if 'jitter_p50_s' not in timed:
            # The probe alone: no loop to time.
            continue
        rows.append((key, fmt(1e3 * timed['jitter_p50_s']), fmt(1e3 * timed['jitter_p99_s']),
                     fmt(1e3 * timed['jitter_max_s']), fmt(timed['missed_deadlines']),
                     f'{timed["steps"]} of {run["expected_steps"]}',
                     fmt(run.get('graph_cpu_pct')),
                     f'{fmt(run.get("load_average_start"))} to '
                     f'{fmt(run.get("load_average_end"))}'))
    lines = [_bench_stamp(data, source), ''] + table(
        ('configuration', 'jitter p50 (ms)', 'p99 (ms)', 'max (ms)', 'missed deadlines',
         'periods', 'graph CPU (% of the core)', 'load average'), rows)
    tables = {'one-core': ('`bench/perf/bench_one_core.py`', lines)}
    causes = one_core_cause_lines(data, source)
    if causes:
        tables['one-core-causes'] = ('`bench/perf/bench_one_core.py`', causes)
    return tables


def one_core_cause_lines(data, source):
    """Return the table of the missed deadlines by cause, with the probe's and the core's."""
    runs = [(key, run) for key, run in sorted(data['results'].items()) if run.get('probe')]
    traced = [run['missed_by_cause'] for _, run in runs if run.get('missed_by_cause')]
    if not runs:
        return []
    # Every cause that any run met, in the bench's order.
    names = [name for name in (traced[0] if traced else {})
             if any(causes.get(name) for causes in traced)]
    rows = []
    for key, run in runs:
        probe = run['probe']
        causes = run.get('missed_by_cause')
        rows.append((key, fmt(run.get('trace_missed_deadlines')))
                    + tuple(fmt(causes.get(name, 0)) if causes else '-' for name in names)
                    + (fmt(probe.get('late_over_2_5_ms')), fmt(probe.get('late_total_s')),
                       fmt(run.get('core_steal_s'))))
    header = (('configuration', 'missed (loop trace)') + tuple(names)
              + ('probe late > 2.5 ms', 'probe late in all (s)', 'core steal (s)'))
    return [_bench_stamp(data, source), '',
            'Each missed deadline of the loop trace by its cause (`bench/perf/late_periods.py`), '
            'beside the do-nothing probe one priority above the graph on the same core and '
            "the core's steal time in /proc/stat over the same window.", ''] + table(header, rows)


def _load(path):
    with open(path, 'r', encoding='utf-8') as stream:
        return json.load(stream)


def collect(repo):
    """Copy the fresh results that exist into doc/data/; return the copied names."""
    pairs = [(os.path.join(repo, 'report', 'summary.json'), 'demo.json')]
    pairs += [(path, os.path.basename(path))
              for path in sorted(glob.glob(os.path.join(repo, 'bench', 'results', '*.json')))]
    os.makedirs(os.path.join(repo, DATA), exist_ok=True)
    copied = []
    for src, name in pairs:
        if os.path.exists(src):
            shutil.copyfile(src, os.path.join(repo, DATA, name))
            copied.append(name)
    return copied


def all_tables(repo):
    """Return the tables ({name: (heading, lines)}) of results.md and of performance.md."""
    results, performance = {}, {}
    data_dir = os.path.join(repo, DATA)
    demo = os.path.join(data_dir, 'demo.json')
    if os.path.exists(demo):
        results.update(demo_tables(_load(demo), f'{DATA}/demo.json'))
    for path in sorted(glob.glob(os.path.join(data_dir, 'bench_*.json'))):
        results.update(study_tables(_load(path), f'{DATA}/{os.path.basename(path)}'))
    perf = os.path.join(data_dir, 'perf.json')
    if os.path.exists(perf):
        performance.update(perf_tables(_load(perf), f'{DATA}/perf.json'))
    for name, tables in (('cpu_graph.json', cpu_graph_tables),
                         ('one_core.json', one_core_tables)):
        path = os.path.join(data_dir, name)
        if os.path.exists(path):
            performance.update(tables(_load(path), f'{DATA}/{name}'))
    return results, performance


_BLOCK = re.compile(r'<!-- generated: (?P<name>[\w-]+) -->\n.*?<!-- end generated: (?P=name) -->',
                    re.DOTALL)


def render(text, tables, head):
    """
    Return `text` with each generated block replaced by its table.

    Tables without a block in `text` are appended, each under its heading; blocks
    whose table is gone are left as they are.
    """
    if not text:
        text = head
    seen = set()

    def replace(match):
        name = match.group('name')
        if name not in tables:
            return match.group(0)
        seen.add(name)
        return _block(name, tables[name][1])

    text = _BLOCK.sub(replace, text)
    for name, (heading, lines) in tables.items():
        if name not in seen:
            text = text.rstrip('\n') + f'\n\n## {heading}\n\n' + _block(name, lines) + '\n'
    return text if text.endswith('\n') else text + '\n'


def _block(name, lines):
    return f'<!-- generated: {name} -->\n' + '\n'.join(lines) + f'\n<!-- end generated: {name} -->'


def documents(repo):
    """Return {relative path: new text} of the generated documents."""
    results, performance = all_tables(repo)
    out = {}
    for rel, tables, head in ((RESULTS_DOC, results, RESULTS_HEAD),
                              (PERFORMANCE_DOC, performance, PERFORMANCE_HEAD)):
        path = os.path.join(repo, rel)
        old = ''
        if os.path.exists(path):
            with open(path, 'r', encoding='utf-8') as stream:
                old = stream.read()
        out[rel] = render(old, tables, head)
    return out


def main(argv=None):
    """Collect (optionally), render, and write or check the documents."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--collect', action='store_true',
                        help='first copy report/summary.json and bench/results/*.json '
                             'into doc/data/')
    parser.add_argument('--check', action='store_true',
                        help='write nothing; exit 1 if a document is not up to date')
    parser.add_argument('--repo', default=REPO, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.collect and not args.check:
        copied = collect(args.repo)
        print(f'collected {", ".join(copied) if copied else "nothing"} into {DATA}/')
    stale = []
    for rel, text in documents(args.repo).items():
        path = os.path.join(args.repo, rel)
        old = None
        if os.path.exists(path):
            with open(path, 'r', encoding='utf-8') as stream:
                old = stream.read()
        if old == text:
            continue
        stale.append(rel)
        if not args.check:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, 'w', encoding='utf-8') as stream:
                stream.write(text)
            print(f'wrote {rel}')
    if args.check and stale:
        print(f'not up to date with {DATA}/: {", ".join(stale)} (run {COMMAND})')
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
