"""
Experiment: candidate loop settings against the defaults on every scenario, seeds 0-7.

    .venv/bin/python bench/experiments/candidates_seeds.py --json PATH
        [--variant 'NAME=VALUE NAME=VALUE' ...] [--cases sine,step,...]
        [--seeds 0-7] [--jobs 2] [--variants-only] [--report-only [--markdown NAMES]]

Runs each case for the defaults and for each `--variant` (space-separated loop
settings, as the runner's `--set`) on every seed, rig path, realistic sensors, `lqr`,
as `settings_seeds.py` and `bench_push.py` do: the scenarios in full, `sine_delay2`
the sine with every command held back two extra periods, `sine_lifted` the sine with
the payload raised as `drive` raises it, `push` the push search bisected to 0.002 N s.
The runs go to a pool of `--jobs` processes, and each run's metrics are written to the
JSON as it ends, so a rerun with the same file skips the runs it already holds (and a
new variant adds only its own).

Then it prints, per case and key, the median and the worst of each setting (for the
push the worst is the smallest impulse), the same for what `sweep` and `drive` add to
the sine's common RMS (in quadrature, same seed; for `drive` also over `sine_lifted`,
the standing wander at its own stroke) and for the delayed sine's ratio to
the undelayed one, and for each variant the rule for a new default: on every key that
bears a target, the median and the worst are no worse than the defaults' beyond the
seeds' spread (the standard error of the per-seed differences, standard deviation
over sqrt(seeds); for the push at least the bisection's tolerance), and every target
the defaults meet is still met.
"""

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import statistics
import sys

# Seeds and variants are read as settings_seeds.py reads them (this folder is on the path).
from settings_seeds import parse_seeds
from settings_seeds import parse_variants
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.provenance import provenance
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import search_push

PUSH_TOLERANCE_NS = 0.002
TILT_KEYS = ('rms_tilt_deg', 'max_tilt_deg')
# case -> (scenario, extra command delay periods, keys shown).
CASES = {
    'sine': ('sine', 0, ('common_rms_deg', 'diff_rms_deg', 'rms_tilt_deg',
                         'estimator_rms_deg', 'max_tilt_deg')),
    'step': ('step', 0, ('heading_settling_time_s', 'heading_overshoot_pct',
                         'common_rms_deg', 'diff_rms_deg', 'max_tilt_deg')),
    'staged': ('staged', 0, ('heading_overshoot_pct', 'heading_settling_time_s',
                             'common_rms_deg', 'rms_tilt_deg', 'estimator_rms_deg',
                             'max_tilt_deg')),
    'payload': ('payload', 0, ('common_rms_deg', 'diff_rms_deg', 'rms_tilt_deg',
                               'estimator_rms_deg', 'max_tilt_deg')),
    'drive': ('drive', 0, ('common_rms_deg', 'diff_rms_deg', 'rms_tilt_deg', 'max_tilt_deg')),
    'sweep': ('sweep', 0, ('common_rms_deg', 'diff_rms_deg', 'rms_tilt_deg', 'max_tilt_deg')),
    'combined': ('combined', 0, ('common_rms_deg', 'diff_rms_deg', 'heading_rms_deg',
                                 'rms_tilt_deg', 'max_tilt_deg')),
    'sine_delay2': ('sine', 2, ('common_rms_deg', 'rms_tilt_deg', 'max_tilt_deg')),
    'sine_lifted': ('sine', 0, ('common_rms_deg', 'rms_tilt_deg', 'max_tilt_deg')),
    'push': ('push', 0, ('max_impulse_ns',)),
}
# A case run with another scenario's payload profile: `sine_lifted` is the sine with
# the payload raised as `drive` raises it, the standing wander at drive's stroke.
PAYLOAD_FROM = {'sine_lifted': 'drive'}
# Derived keys: (case, key) -> how it is computed from a setting's runs of one seed.
ADDED_OVER_SINE = 'added_over_sine_deg'
ADDED_OVER_LIFTED = 'added_over_lifted_sine_deg'
DELAY_RATIO = 'common_ratio_to_undelayed'
# (case, key) -> (target, sense): the targets a new default is judged on. 'max': the
# value must stay at or below the target, 'below': strictly below it, 'min': at or
# above it (the push, judged on its median only).
TARGETS = {
    ('sine', 'common_rms_deg'): (1.5, 'max'),
    ('sine', 'rms_tilt_deg'): (0.2, 'max'),
    ('sine', 'diff_rms_deg'): (0.5, 'max'),
    ('sine', 'estimator_rms_deg'): (0.15, 'max'),
    ('step', 'heading_settling_time_s'): (2.0, 'below'),
    ('step', 'heading_overshoot_pct'): (5.0, 'below'),
    ('staged', 'heading_overshoot_pct'): (5.0, 'below'),
    ('sweep', ADDED_OVER_SINE): (0.5, 'max'),
    ('sweep', 'max_tilt_deg'): (3.0, 'below'),
    ('drive', ADDED_OVER_SINE): (0.5, 'max'),
    ('drive', 'max_tilt_deg'): (3.0, 'below'),
    ('sine_delay2', DELAY_RATIO): (1.5, 'max'),
    ('push', 'max_impulse_ns'): (0.032, 'min'),
}


def _run_key(case, label, seed):
    return f'{case}|{label}|{seed}'


def _scalar_metrics(metrics):
    """Return the numbers, flags and Nones of a run's metrics (what JSON keeps)."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, bool) or value is None:
            out[key] = value
        elif isinstance(value, (int, float)) or hasattr(value, 'item'):
            value = float(value)
            out[key] = value if math.isfinite(value) else None
    return out


def run_one(job):
    """Run one (case, label, settings, seed) job; return (key, metrics)."""
    case, label, settings, seed = job
    params = default_vehicle_params()
    scenario_name, delay, _ = CASES[case]
    if case == 'push':
        best, tried = search_push(params, 'lqr', 'rig', seed, loop_config=settings,
                                  tolerance_ns=PUSH_TOLERANCE_NS)
        metrics = {'max_impulse_ns': 0.0 if best is None else best.metrics['max_impulse_ns'],
                   'tries': len(tried)}
    else:
        scenario = build_scenario(scenario_name, params)
        if case in PAYLOAD_FROM:
            lifted = build_scenario(PAYLOAD_FROM[case], params)
            scenario = dataclasses.replace(scenario, payload_setpoint=lifted.payload_setpoint)
        metrics = _scalar_metrics(run_scenario(
            scenario, params, controller='lqr', io='rig', seed=seed, loop_config=settings,
            command_delay_periods=delay).metrics)
    return _run_key(case, label, seed), metrics


def _load(path):
    if os.path.exists(path):
        with open(path, 'r', encoding='utf-8') as stream:
            return json.load(stream)
    return {'runs': {}}


def _save(path, data):
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1, sort_keys=True, allow_nan=False)
        stream.write('\n')
    os.replace(tmp, path)


def setting_values(runs, case, key, label, seeds):
    """Return the per-seed values of `key` in `case` for setting `label` (None if missing)."""
    def one(seed):
        if key in (ADDED_OVER_SINE, ADDED_OVER_LIFTED):
            moved = runs.get(_run_key(case, label, seed))
            still = runs.get(_run_key('sine' if key == ADDED_OVER_SINE else 'sine_lifted',
                                      label, seed))
            if moved is None or still is None:
                return None
            return math.sqrt(max(0.0, moved['common_rms_deg'] ** 2
                                 - still['common_rms_deg'] ** 2))
        if key == DELAY_RATIO:
            late = runs.get(_run_key(case, label, seed))
            still = runs.get(_run_key('sine', label, seed))
            if late is None or still is None:
                return None
            return late['common_rms_deg'] / still['common_rms_deg']
        run = runs.get(_run_key(case, label, seed))
        return None if run is None else run.get(key)
    return [one(seed) for seed in seeds]


def summary(values, higher_better):
    """Return (median, worst) of the finite values, or None when one is missing."""
    if any(v is None for v in values) or not values:
        return None
    return statistics.median(values), (min(values) if higher_better else max(values))


def meets(value, target):
    """Return whether `value` meets the target (threshold, sense)."""
    threshold, sense = target
    if sense == 'max':
        return value <= threshold
    if sense == 'below':
        return value < threshold
    return value >= threshold


def judge(runs, seeds, label):
    """
    Return the rule's findings for variant `label`: [(case, key, text)] of every miss.

    Missing runs are reported as misses, so an unfinished comparison never passes.
    """
    misses = []
    for (case, key), target in TARGETS.items():
        higher = target[1] == 'min'
        base_values = setting_values(runs, case, key, 'defaults', seeds)
        values = setting_values(runs, case, key, label, seeds)
        base, mine = summary(base_values, higher), summary(values, higher)
        if base is None or mine is None:
            misses.append((case, key, 'runs missing'))
            continue
        sign = -1.0 if higher else 1.0
        diffs = [sign * (v - b) for v, b in zip(values, base_values)]
        spread = statistics.stdev(diffs) / math.sqrt(len(diffs)) if len(diffs) > 1 else 0.0
        if case == 'push':
            # The search cannot tell impulses closer than its bisection's tolerance.
            spread = max(spread, PUSH_TOLERANCE_NS)
        # The push's target is on its median; the others on every seed, so the worst.
        judged = (0,) if higher else (0, 1)
        for i, what in ((0, 'median'), (1, 'worst')):
            worse = sign * (mine[i] - base[i])
            if worse > spread:
                misses.append((case, key, f'{what} {mine[i]:.3f} against {base[i]:.3f} '
                               f'(worse by {worse:.3f}, spread {spread:.3f})'))
        for i in judged:
            if meets(base[i], target) and not meets(mine[i], target):
                misses.append((case, key, f'target {target[0]} met by the defaults '
                               f'({base[i]:.3f}), missed ({mine[i]:.3f})'))
    for case in CASES:
        fell = sum(1 for seed in seeds
                   if (runs.get(_run_key(case, label, seed)) or {}).get('fell'))
        if fell and case != 'push':
            misses.append((case, 'fell', f'{fell} of {len(seeds)} runs fell'))
    return misses


def _case_keys(case):
    keys = list(CASES[case][2])
    if case in ('sweep', 'drive'):
        keys.append(ADDED_OVER_SINE)
    if case == 'drive':
        keys.append(ADDED_OVER_LIFTED)
    if case == 'sine_delay2':
        keys.append(DELAY_RATIO)
    return keys


def _cells(runs, case, key, labels, seeds):
    cells = []
    for label in labels:
        got = summary(setting_values(runs, case, key, label, seeds), key == 'max_impulse_ns')
        cells.append('-' if got is None else f'{got[0]:.3f} / {got[1]:.3f}')
    return cells


def _fell(runs, case, labels, seeds):
    return [sum(1 for seed in seeds if (runs.get(_run_key(case, label, seed)) or {}).get('fell'))
            for label in labels]


def _commits(data):
    return ', '.join(sorted({inv['commit'] for inv in data.get('invocations', [])}))


def markdown(data, labels, names, seeds, cases, stream=None):
    """Print one markdown table: a row per case and key, median / worst per setting."""
    stream = stream or sys.stdout
    runs = data['runs']
    stream.write(f'Seeds {seeds[0]}-{seeds[-1]}, median / worst, at {_commits(data)}:\n\n')
    stream.write('| case, key | ' + ' | '.join(names) + ' |\n')
    stream.write('| --- |' + ' --- |' * len(names) + '\n')
    for case in cases:
        for key in _case_keys(case):
            target = TARGETS.get((case, key))
            mark = '' if target is None else f' (target {target[0]})'
            stream.write(f'| {case} {key}{mark} | '
                         + ' | '.join(_cells(runs, case, key, labels, seeds)) + ' |\n')
        if case != 'push':
            stream.write(f'| {case} runs fell | '
                         + ' | '.join(str(f) for f in _fell(runs, case, labels, seeds)) + ' |\n')


def report(data, labels, seeds, cases, stream=None):
    """Print the median / worst tables of every case and each variant's verdict."""
    stream = stream or sys.stdout
    runs = data['runs']
    stream.write(f'commits {_commits(data)}, seeds {seeds}\n')
    for case in cases:
        stream.write(f'\n{case}\n')
        for key in _case_keys(case):
            cells = _cells(runs, case, key, labels, seeds)
            stream.write(f'  {key:28s} ' + ' | '.join(f'{c:>15s}' for c in cells) + '\n')
        if case != 'push':
            stream.write(f"  {'fell':28s} "
                         + ' | '.join(f'{f:>15d}' for f in _fell(runs, case, labels, seeds))
                         + '\n')
    stream.write('\nsettings: ' + '; '.join(f'[{i}] {label}' for i, label in enumerate(labels))
                 + '\n')
    for label in labels[1:]:
        misses = judge(runs, seeds, label)
        stream.write(f"\n{label}: {'qualifies' if not misses else 'does not qualify'}\n")
        for case, key, text in misses:
            stream.write(f'  {case} {key}: {text}\n')


def main(argv=None):
    """Run the missing runs, then print the tables and the verdicts."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--json', required=True, help='the runs file (read, then extended)')
    parser.add_argument('--variant', action='append', default=[],
                        help='space-separated NAME=VALUE loop settings; repeatable')
    parser.add_argument('--cases', default=','.join(CASES))
    parser.add_argument('--seeds', default='0-7')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--variants-only', action='store_true',
                        help='run only the variants (the defaults as far as the JSON has them)')
    parser.add_argument('--report-only', action='store_true',
                        help='print the tables from the JSON without running')
    parser.add_argument('--markdown', default=None, metavar='NAMES',
                        help='with --report-only: one markdown table, its columns named by '
                        'these comma-separated names (defaults first)')
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    cases = [c for c in args.cases.split(',') if c]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
    try:
        variants = parse_variants(args.variant)
    except ValueError as err:
        parser.error(str(err))
    data = _load(args.json)
    labels = [label for label, _ in variants]
    if not args.report_only:
        runs = data['runs']
        # The delayed sine and the motion's share need the undelayed sine of each setting
        # (drive also the sine at its stroke).
        needed = set(cases)
        if needed & {'sweep', 'drive', 'sine_delay2'}:
            needed.add('sine')
        if 'drive' in needed:
            needed.add('sine_lifted')
        jobs = [(case, label, settings, seed) for case in CASES if case in needed
                for label, settings in variants[1 if args.variants_only else 0:]
                for seed in seeds if _run_key(case, label, seed) not in runs]
        # The push searches are the longest jobs: they go first, for an even pool.
        jobs.sort(key=lambda job: job[0] != 'push')
        data.setdefault('invocations', []).append(provenance(
            ' '.join(['.venv/bin/python bench/experiments/candidates_seeds.py']
                     + (sys.argv[1:] if argv is None else list(argv)))))
        print(f'{len(jobs)} runs to do', flush=True)
        with multiprocessing.Pool(max(1, args.jobs)) as pool:
            for done, (key, metrics) in enumerate(pool.imap_unordered(run_one, jobs), 1):
                runs[key] = metrics
                _save(args.json, data)
                print(f'{done}/{len(jobs)} {key}', flush=True)
    shown = [c for c in CASES if c in cases]
    if args.markdown is not None:
        names = [n.strip() for n in args.markdown.split(',')]
        if len(names) != len(labels):
            parser.error(f'--markdown needs {len(labels)} names, got {len(names)}')
        markdown(data, labels, names, seeds, shown)
        return 0
    report(data, labels, seeds, shown)
    return 0


if __name__ == '__main__':
    sys.exit(main())
