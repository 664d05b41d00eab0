"""
Benchmark: every scenario x controller x sensor model, scored, against the issue's targets.

    .venv/bin/python bench/experiments/bench_scenarios.py [--scenarios step,sine] [--controllers lqr]
        [--sensors realistic] [--duration S] [--seed N] [--io rig|direct] [--jobs N]
        [--true-tilt] [--set NAME=VALUE ...] [--weight NAME=VALUE ...]
        [--initial-tilt DEG]

Runs `scenario_runner.run_scenario` (the push scenario: `search_push`) for each
combination, prints one row of headline numbers per run and the runner's real-time
factor (simulated s per wall s), then the targets of issue 5 (realistic sensors, the
better controller; paper_pd must balance through the paper scenarios) with the
measured number and PASS or MISS. `--duration` shortens every run (a quick look; the
targets are only judged on full-length runs).
"""

import argparse
import math
import multiprocessing
import sys
import time

from twowheel_ros.control import gain_design
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import run_smallest_push
from twowheel_ros.scenarios.runner import search_push

COLUMNS = (
    ('fell', 'fell', '{}'),
    ('settle_s', 'settling_time_s', '{:.2f}'),
    ('over_%', 'overshoot_pct', '{:.1f}'),
    ('track_deg', 'tracking_rms_deg', '{:.3f}'),
    ('tilt_max', 'max_tilt_deg', '{:.2f}'),
    ('tilt_rms', 'rms_tilt_deg', '{:.2f}'),
    ('roller_s', 'roller_contact_s', '{:.2f}'),
    ('est_deg', 'estimator_rms_deg', '{:.3f}'),
    ('naive_deg', 'naive_tilt_rms_deg', '{:.2f}'),
    ('pay_mm', 'payload_max_error_mm', '{:.2f}'),
    ('lost', 'lost_steps', '{}'),
    ('energy_J', 'energy_j', '{:.1f}'),
    ('imp_Ns', 'max_impulse_ns', '{:.2f}'),
    ('recov_s', 'recovery_time_s', '{:.2f}'),
    ('rtf', 'real_time_factor', '{:.2f}'),
)
PAPER_SCENARIOS = ('step', 'staged', 'sine')
PUSH_MIN_DURATION_S = 5.0


def _run_one(job):
    name, controller, sensors, duration, seed, io, true_tilt, loop_config, tilt0_rad = job
    params = default_vehicle_params()
    path = 'ideal' if sensors == 'ideal' else io
    wall0 = time.perf_counter()
    if name == 'push':
        # A shortened push run must still contain the push and some recovery.
        duration = None if duration is None else max(duration, PUSH_MIN_DURATION_S)
        result, tried = search_push(params, controller, path, seed, loop_config=loop_config,
                                    duration_s=duration, true_tilt=true_tilt)
        if result is None:
            result = run_smallest_push(params, controller, path, seed, tried,
                                       duration_s=duration, true_tilt=true_tilt,
                                       loop_config=loop_config)
    else:
        scenario = build_scenario(name, params, duration_s=duration)
        result = run_scenario(scenario, params, controller, path, seed,
                              loop_config=loop_config, true_tilt=true_tilt,
                              initial_tilt_rad=tilt0_rad)
    metrics = dict(result.metrics)
    # For push: the factor of the best run; the search's total is bench_wall_s.
    metrics['real_time_factor'] = result.real_time_factor
    metrics['bench_wall_s'] = time.perf_counter() - wall0
    return job, metrics


def _cell(metrics, key, fmt):
    value = metrics.get(key)
    if value is None:
        return '-'
    if isinstance(value, float) and not math.isfinite(value):
        return 'nan'
    return fmt.format(value)


def _targets(results):
    """Return (description, measured text, verdict) rows for the issue's targets."""
    rows = []

    def get(name, controller, key):
        m = results.get((name, controller, 'realistic'))
        return None if m is None else m.get(key)

    def check(text, name, controller, key, limit, below=True):
        value = get(name, controller, key)
        if (name, controller, 'realistic') not in results:
            return
        if value is None:
            rows.append((text, 'null', 'MISS'))
            return
        ok = value < limit if below else value > limit
        rows.append((text, f'{value:.3f}', 'PASS' if ok else 'MISS'))

    for ctl in ('lqr', 'paper_pd'):
        check(f'{ctl} step settling < 2 s', 'step', ctl, 'settling_time_s', 2.0)
        check(f'{ctl} step overshoot < 5 %', 'step', ctl, 'overshoot_pct', 5.0)
        check(f'{ctl} staged overshoot < 5 %', 'staged', ctl, 'overshoot_pct', 5.0)
        check(f'{ctl} sine tracking RMS < 0.5 deg', 'sine', ctl, 'tracking_rms_deg', 0.5)
        check(f'{ctl} payload max tilt < 2 deg', 'payload', ctl, 'max_tilt_deg', 2.0)
        for name in ('sine', 'combined'):
            check(f'{ctl} {name} estimator RMS < 0.3 deg', name, ctl, 'estimator_rms_deg', 0.3)
        for name in SCENARIO_NAMES:
            key = (name, ctl, 'realistic')
            # The largest push survived tilts the body close to the trip limit by
            # construction: push is scored by its impulse, not by this tilt bound.
            if key not in results or name == 'push':
                continue
            m = results[key]
            ok = (not m['fell'] and m['max_tilt_deg'] is not None and m['max_tilt_deg'] < 3.0
                  and (m['roller_contact_s'] or 0.0) == 0.0)
            rows.append((f'{ctl} {name}: max tilt < 3 deg, no roller contact',
                         f'{m["max_tilt_deg"]:.2f} deg, {m["roller_contact_s"]:.2f} s, '
                         f'fell={m["fell"]}', 'PASS' if ok else 'MISS'))
    for ctl in ('lqr', 'paper_pd'):
        key = ('push', ctl, 'realistic')
        if key in results:
            m = results[key]
            rows.append((f'{ctl} push: largest impulse survived (no target)',
                         f'{m["max_impulse_ns"]:.3f} N s, recovery {m["recovery_time_s"]} s',
                         'INFO'))
    for name in PAPER_SCENARIOS:
        key = (name, 'paper_pd', 'realistic')
        if key in results:
            fell = results[key]['fell']
            rows.append((f'paper_pd balances through {name}', f'fell={fell}',
                         'MISS' if fell else 'PASS'))
    return rows


def main(argv=None):
    """Run the benchmark and print the table; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--scenarios', default=','.join(SCENARIO_NAMES))
    parser.add_argument('--controllers', default='lqr,paper_pd')
    parser.add_argument('--sensors', default='realistic,ideal')
    parser.add_argument('--duration', type=float, default=None)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--io', choices=('rig', 'direct'), default='rig')
    parser.add_argument('--jobs', type=int, default=1)
    parser.add_argument('--true-tilt', action='store_true',
                        help='diagnosis: the controller gets the true tilt (not a score)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter in every run; repeatable')
    parser.add_argument('--weight', action='append', default=[], metavar='NAME=VALUE',
                        help='design the lqr gains with this LQR weight changed '
                             '(gain_design.DesignWeights, as twowheel_gains --weight); '
                             'repeatable')
    parser.add_argument('--initial-tilt', type=float, default=0.0, metavar='DEG',
                        help='start every run but push with the body tilted, at rest')
    args = parser.parse_args(argv)
    try:
        loop_config = parse_loop_settings(args.set)
        shown = dict(loop_config)
        if args.weight:
            loop_config.update(gain_design.weight_loop_params(default_vehicle_params(),
                                                              args.weight))
            shown['design weights'] = args.weight
        BalanceLoop(default_vehicle_params(), loop_config)
    except ValueError as err:
        parser.error(str(err))
    jobs = [(name, ctl, sensors, args.duration, args.seed, args.io, args.true_tilt,
             loop_config, math.radians(args.initial_tilt))
            for name in args.scenarios.split(',')
            for ctl in args.controllers.split(',')
            for sensors in args.sensors.split(',')]
    for name, ctl, sensors, *_ in jobs:
        if name not in SCENARIO_NAMES or ctl not in ('lqr', 'paper_pd') or \
                sensors not in ('ideal', 'realistic'):
            parser.error(f'bad combination {name}/{ctl}/{sensors}')
    wall0 = time.perf_counter()
    header = ['scenario', 'controller', 'sensors'] + [c[0] for c in COLUMNS]
    print(' '.join(f'{h:>10}' for h in header), flush=True)
    results = {}
    if args.jobs > 1:
        with multiprocessing.Pool(args.jobs) as pool:
            outcomes = pool.imap(_run_one, jobs)
            for job, metrics in outcomes:
                results[job[:3]] = metrics
                _print_row(job, metrics)
    else:
        for job in jobs:
            job, metrics = _run_one(job)
            results[job[:3]] = metrics
            _print_row(job, metrics)
    print(f'\ntotal wall time {time.perf_counter() - wall0:.0f} s, seed {args.seed}, '
          f'realistic path {args.io}, duration '
          f'{"scenario default" if args.duration is None else args.duration}'
          f'{", TRUE TILT given to the controller (diagnosis)" if args.true_tilt else ""}'
          f'{f", overrides {shown}" if shown else ""}'
          f'{f", initial tilt {args.initial_tilt:g} deg" if args.initial_tilt else ""}')
    if args.duration is not None:
        print('(shortened runs: the targets below are indicative only)')
    print('\nissue 5 targets (realistic sensors):')
    for text, measured, verdict in _targets(results):
        print(f'  {verdict:4}  {text:55} {measured}')
    return 0


def _print_row(job, metrics):
    cells = list(job[:3]) + [_cell(metrics, key, fmt) for _, key, fmt in COLUMNS]
    print(' '.join(f'{c:>10}' for c in cells), flush=True)


if __name__ == '__main__':
    sys.exit(main())
