"""
The options and the output every speed bench in bench/perf/ shares.

Each bench takes `--quick` (the short run `make bench` uses: a few seconds to tens of
seconds each, the same measurement with fewer samples) and `--json FILE`, where it
writes its figures for `run_perf.py` to gather into `bench/results/perf.json`. A
figure is one measured number with its unit: a time (with its percentiles as
separate figures), a rate, or a ratio (a real-time factor, one executor against
another, a cost against its floor).
"""

import json
import math


def add_options(parser, quick_help):
    """Add --quick (described by `quick_help`) and --json to an argparse parser."""
    parser.add_argument('--quick', action='store_true',
                        help=f'the short run of make bench: {quick_help}')
    parser.add_argument('--json', default=None, metavar='FILE',
                        help='also write the figures to this JSON file')


def quick_default(args, name, quick_value, full_value):
    """Return `args.<name>` if given, else `quick_value` with --quick, else `full_value`."""
    value = getattr(args, name)
    if value is not None:
        return value
    return quick_value if args.quick else full_value


class Figures:
    """The figures of one bench run, in the order they were measured."""

    def __init__(self, bench, settings):
        """Start an empty list for `bench` run with `settings` (a JSON-able dict)."""
        self.bench = bench
        self.settings = dict(settings)
        self.rows = []

    def add(self, name, value, unit, group=''):
        """Record one figure: `name` in `group` (for example an executor), `value` in `unit`."""
        value = float(value) if value is not None else None
        if value is not None and not math.isfinite(value):
            value = None
        self.rows.append({'group': group, 'name': name, 'value': value, 'unit': unit})
        return value

    def add_percentiles(self, name, values, unit, group='', scale=1.0, cuts=(50, 99)):
        """Record p50, p99 (or `cuts`) and max of `values` times `scale`; return them."""
        ordered = sorted(float(v) * scale for v in values)
        out = []
        for cut in cuts:
            out.append(self.add(f'{name} p{cut}', _percentile(ordered, cut), unit, group))
        out.append(self.add(f'{name} max', ordered[-1] if ordered else None, unit, group))
        return out

    def write(self, path):
        """Write {'bench', 'settings', 'figures'} to `path` (nothing if path is None)."""
        if path is None:
            return
        with open(path, 'w', encoding='utf-8') as stream:
            json.dump({'bench': self.bench, 'settings': self.settings, 'figures': self.rows},
                      stream, indent=1)
            stream.write('\n')


def _percentile(ordered, cut):
    """Linear-interpolated percentile of sorted values (numpy's default rule)."""
    if not ordered:
        return None
    position = (len(ordered) - 1) * cut / 100.0
    low = int(math.floor(position))
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)
