"""
Run every speed bench of bench/perf/ and gather their figures (`make bench`).

    .venv/bin/python bench/perf/run_perf.py [--full] [--only NAME,...] [--out FILE]

Each `bench_*.py` next to this script (but the control-rate study, `ON_THEIR_OWN`)
runs as its own process with `--quick` (unless
`--full`) and `--json`, one after the other (they measure time: running them side by
side would measure each other). The figures go into one JSON file (default
`bench/results/perf.json`) with the command, the commit, the date and the machine,
each bench's wall time and exit code, and a few ratios across benches (the lockstep
graph against the headless runner and against the DDS round-trip floor); a table of
every figure is printed at the end. A bench that fails or writes no figures is
listed as such and makes the exit code 1.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

from twowheel_ros.scenarios.provenance import provenance

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(os.path.dirname(HERE), 'results', 'perf.json')
BENCH_TIMEOUT_S = 300.0


# Run on their own: the control-rate study runs every tracking scenario at three rates
# (tens of minutes), and its figures are the rate decision (doc/performance.md).
ON_THEIR_OWN = ('bench_control_rate',)


def bench_names():
    """Return the names of the benches (bench_*.py next to this script), sorted."""
    return sorted(name for name in (os.path.splitext(os.path.basename(p))[0]
                                    for p in glob.glob(os.path.join(HERE, 'bench_*.py')))
                  if name not in ON_THEIR_OWN)


def run_bench(name, full, folder):
    """Run one bench; return its record {name, rc, wall_s, settings, figures}."""
    out = os.path.join(folder, name + '.json')
    argv = [sys.executable, os.path.join(HERE, name + '.py'), '--json', out]
    if not full:
        argv.append('--quick')
    print(f'== {name} ({" ".join(argv[2:])})', flush=True)
    start = time.monotonic()
    try:
        rc = subprocess.run(argv, timeout=BENCH_TIMEOUT_S, check=False).returncode
    except subprocess.TimeoutExpired:
        rc = 'timeout'
    record = {'name': name, 'rc': rc, 'wall_s': round(time.monotonic() - start, 1),
              'settings': {}, 'figures': []}
    if os.path.exists(out):
        with open(out, 'r', encoding='utf-8') as stream:
            data = json.load(stream)
        record['settings'] = data.get('settings', {})
        record['figures'] = data.get('figures', [])
    return record


def _figure(benches, bench, name, group=''):
    for record in benches:
        if record['name'] != bench:
            continue
        for row in record['figures']:
            if row['name'] == name and row['group'] == group:
                return row['value']
    return None


def cross_ratios(benches):
    """Return ratio figures that compare one bench's figure with another's."""
    rows = []
    headless = _figure(benches, 'bench_graph', 'headless runner real-time factor (step)')
    for executor in ('lean', 'single'):
        graph = _figure(benches, 'bench_graph', 'lockstep sim graph real-time factor',
                        executor)
        ceiling = _figure(benches, 'bench_dds_floor', 'lockstep ceiling with zero work (p50)',
                          executor)
        if graph and headless:
            rows.append({'group': executor, 'name': 'lockstep graph / headless runner',
                         'value': graph / headless, 'unit': 'ratio'})
        if graph and ceiling:
            rows.append({'group': executor, 'name': 'lockstep graph / DDS zero-work ceiling',
                         'value': graph / ceiling, 'unit': 'ratio'})
    lean = _figure(benches, 'bench_dds_floor', 'round trip p50', 'lean')
    single = _figure(benches, 'bench_dds_floor', 'round trip p50', 'single')
    if lean and single:
        rows.append({'group': 'lean / single', 'name': 'DDS round trip p50',
                     'value': lean / single, 'unit': 'ratio'})
    return rows


def format_value(value):
    """Return a figure's value as table text (3 significant digits, '-' for none)."""
    if value is None:
        return '-'
    return f'{value:.3g}' if abs(value) < 1000 else f'{value:.0f}'


def print_table(data, stream=None):
    """Print every figure of a perf.json dict as an aligned table."""
    stream = stream or sys.stdout
    lines = [('bench', 'group', 'figure', 'value', 'unit')]
    for record in data['benches']:
        for row in record['figures']:
            lines.append((record['name'], row['group'], row['name'],
                          format_value(row['value']), row['unit']))
    for row in data['ratios']:
        lines.append(('(across)', row['group'], row['name'], format_value(row['value']),
                      row['unit']))
    widths = [max(len(line[i]) for line in lines) for i in range(5)]
    for line in lines:
        stream.write('  '.join(text.rjust(w) if i == 3 else text.ljust(w)
                               for i, (text, w) in enumerate(zip(line, widths))).rstrip()
                     + '\n')
    for record in data['benches']:
        status = 'ok' if record['rc'] == 0 and record['figures'] else (
            f'FAILED (exit {record["rc"]}, {len(record["figures"])} figures)')
        stream.write(f'{record["name"]}: {record["wall_s"]:.0f} s, {status}\n')
    stream.flush()


def main(argv=None):
    """Run the benches, write perf.json, print the table; return 0 if all gave figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--full', action='store_true',
                        help='each bench with its own (longer) defaults instead of --quick')
    parser.add_argument('--only', default='', help='comma-separated bench names')
    parser.add_argument('--out', default=RESULTS, help='JSON file (default %(default)s)')
    args = parser.parse_args(argv)
    names = bench_names()
    if args.only:
        wanted = [n.strip() for n in args.only.split(',') if n.strip()]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            parser.error(f'unknown bench {", ".join(unknown)}; expected {", ".join(names)}')
        names = [n for n in names if n in wanted]
    command = '.venv/bin/python bench/perf/run_perf.py' + (
        ' ' + ' '.join(argv if argv is not None else sys.argv[1:])).rstrip()
    data = provenance(command)
    start = time.monotonic()
    with tempfile.TemporaryDirectory() as folder:
        data['benches'] = [run_bench(name, args.full, folder) for name in names]
    data['wall_s'] = round(time.monotonic() - start, 1)
    data['ratios'] = cross_ratios(data['benches'])
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1)
        stream.write('\n')
    print()
    print_table(data)
    print(f'all benches {data["wall_s"]:.0f} s; wrote {args.out}')
    failed = [r for r in data['benches'] if r['rc'] != 0 or not r['figures']]
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
