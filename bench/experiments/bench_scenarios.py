"""
Benchmark: every scenario x controller x sensor model, scored, against the control targets.

    .venv/bin/python bench/experiments/bench_scenarios.py [--scenarios step,sine]
        [--controllers lqr] [--sensors realistic] [--duration S] [--seed N]
        [--io rig|direct] [--jobs N] [--true-tilt] [--set NAME=VALUE ...]
        [--weight NAME=VALUE ...] [--vehicle FILE] [--initial-tilt DEG] [--out FILE]

Runs `scenario_runner.run_scenario` (the push scenario: `search_push`) for each
combination, prints one row of headline numbers per run and the runner's real-time
factor (simulated s per wall s), then the control targets (`scenarios.targets`:
realistic sensors; paper_pd must balance through the paper scenarios) with the
measured number and PASS or MISS, and writes both to
`bench/results/bench_scenarios.json` (the options are those of `study_options`).
`--duration` shortens every run (a quick look; the targets are only judged on
full-length runs).
"""

import math
import sys
import time

import study_options  # bench/experiments/study_options.py, next to this script
import study_runs
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import run_smallest_push
from twowheel_ros.scenarios.runner import search_push
from twowheel_ros.scenarios.targets import target_verdicts

COLUMNS = (
    ('scenario', 'scenario', '{}'),
    ('controller', 'controller', '{}'),
    ('sensors', 'sensors', '{}'),
    ('fell', 'fell', '{}'),
    ('settling_time_s', 'settle_s', '{:.2f}'),
    ('overshoot_pct', 'over_%', '{:.1f}'),
    ('tracking_rms_deg', 'track_deg', '{:.3f}'),
    ('max_tilt_deg', 'tilt_max', '{:.2f}'),
    ('rms_tilt_deg', 'tilt_rms', '{:.2f}'),
    ('roller_contact_s', 'roller_s', '{:.2f}'),
    ('estimator_rms_deg', 'est_deg', '{:.3f}'),
    ('naive_tilt_rms_deg', 'naive_deg', '{:.2f}'),
    ('payload_max_error_mm', 'pay_mm', '{:.2f}'),
    ('lost_steps', 'lost', '{}'),
    ('energy_j', 'energy_J', '{:.1f}'),
    ('max_impulse_ns', 'imp_Ns', '{:.2f}'),
    ('recovery_time_s', 'recov_s', '{:.2f}'),
    ('real_time_factor', 'rtf', '{:.2f}'),
)
TARGET_COLUMNS = (
    ('verdict', 'verdict', '{}'),
    ('target', 'target', '{}'),
    ('measured', 'measured', '{}'),
)
PAPER_SCENARIOS = ('step', 'staged', 'sine')
PUSH_MIN_DURATION_S = 5.0


def _run_one(job):
    study, name, controller, sensors, true_tilt, tilt0_rad = job
    params = study.vehicle_params()
    path = study.path(sensors)
    seed = study.seeds[0]
    duration = study.duration_s
    wall0 = time.perf_counter()
    if name == 'push':
        # A shortened push run must still contain the push and some recovery.
        duration = None if duration is None else max(duration, PUSH_MIN_DURATION_S)
        result, tried = search_push(params, controller, path, seed,
                                    loop_config=study.loop_config, duration_s=duration,
                                    true_tilt=true_tilt)
        if result is None:
            result = run_smallest_push(params, controller, path, seed, tried,
                                       duration_s=duration, true_tilt=true_tilt,
                                       loop_config=study.loop_config)
    else:
        scenario = build_scenario(name, params, duration_s=duration)
        result = run_scenario(scenario, params, controller, path, seed,
                              loop_config=study.loop_config, true_tilt=true_tilt,
                              initial_tilt_rad=tilt0_rad)
    row = {'scenario': name, 'controller': controller, 'sensors': sensors}
    row.update({key: result.metrics.get(key) for key, _, _ in COLUMNS[3:]})
    row['settled'] = result.metrics.get('settled')
    # For push: the factor of the best run; the search's total is bench_wall_s.
    row['real_time_factor'] = result.real_time_factor
    row['bench_wall_s'] = time.perf_counter() - wall0
    return row


def _measured(value):
    if value is None:
        return 'null'
    if isinstance(value, float) and not math.isfinite(value):
        return 'nan'
    return f'{value:.3f}'


def target_rows(rows):
    """Return the control-target rows (verdict, target, measured) of the realistic runs."""
    out = []
    realistic = [row for row in rows if row['sensors'] == 'realistic']
    for row in realistic:
        for target, value, verdict in target_verdicts(row['scenario'], row):
            out.append({'verdict': 'PASS' if verdict == 'met' else 'MISS',
                        'target': f'{row["controller"]} {row["scenario"]}: {target.text}',
                        'measured': _measured(value)})
    for row in realistic:
        if row['scenario'] == 'push':
            out.append({'verdict': 'INFO',
                        'target': f'{row["controller"]} push: largest impulse survived',
                        'measured': f'{_measured(row["max_impulse_ns"])} N s, recovery '
                                    f'{_measured(row["recovery_time_s"])} s'})
        elif row['controller'] == 'paper_pd' and row['scenario'] in PAPER_SCENARIOS:
            out.append({'verdict': 'MISS' if row['fell'] else 'PASS',
                        'target': f'paper_pd balances through {row["scenario"]}',
                        'measured': f'fell={row["fell"]}'})
    return out


def main(argv=None):
    """Run the benchmark, print the tables and write the JSON; return the exit code."""
    parser = study_options.study_parser(
        'bench_scenarios', __doc__.split('\n\n')[0].strip(),
        scenarios=','.join(study_options.SCENARIO_NAMES), controllers='lqr,paper_pd',
        sensors='realistic,ideal', seeds='0', io='rig')
    parser.add_argument('--true-tilt', action='store_true',
                        help='diagnosis: the controller gets the true tilt (not a score)')
    parser.add_argument('--initial-tilt', type=float, default=0.0, metavar='DEG',
                        help='start every run but push with the body tilted, at rest')
    args, study = study_options.resolve(parser, argv)
    if len(study.seeds) != 1:
        parser.error('--seed: this study takes one seed')
    jobs = [(study, name, ctl, sensors, args.true_tilt, math.radians(args.initial_tilt))
            for name in study.scenarios for ctl in study.controllers
            for sensors in study.sensors]
    started = time.perf_counter()
    rows = study_runs.run_jobs(_run_one, jobs, study.jobs)
    changed = ', '.join(study.changes)
    title = (f'seed {study.seeds[0]}, realistic path {study.io}, duration '
             f'{"scenario default" if study.duration_s is None else study.duration_s}'
             f'{", TRUE TILT given to the controller (diagnosis)" if args.true_tilt else ""}'
             f'{f", with {changed}" if changed else ""}'
             f'{f", initial tilt {args.initial_tilt:g} deg" if args.initial_tilt else ""}')
    notes = ['(shortened runs: the targets are indicative only)'] if study.duration_s else []
    targets = target_rows(rows)
    return study_runs.report(
        study, COLUMNS, rows, title, notes=notes, argv=argv, started=started,
        tables=[('control targets (realistic sensors)', TARGET_COLUMNS, targets)])


if __name__ == '__main__':
    sys.exit(main())
