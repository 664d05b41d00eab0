"""
Experiment: the standing wander with finer sensors, with and without the friction.

    .venv/bin/python bench/experiments/friction_sensing.py [--scenario sine]
        [--seeds 0,1] [--duration 30] [--jobs 2] [--variant 'NAME=VALUE ...' ...]
        [--out FILE]

Runs a scenario (default the sine, `lqr`, direct sensor path, every realism of the
simulator on) on
vehicles that differ from the vehicle file only in their sensors (encoder counts per
revolution, accelerometer noise in counts) and in the motors' Coulomb friction (the
file's, or none), for the loop's defaults and each `--variant` (space-separated loop
settings, as the runner's `--set`). The filter and the gains are built for each
vehicle, so a finer sensor is also known to the loop. It prints, per vehicle and
setting, the mean over the seeds of the common-mode RMS, the tilt RMS and the
estimator RMS (deg), and writes them with the command and the commit to `--out`
(default `bench/results/friction_sensing.json`).

The direct path, because the SCA3000 driver takes ten identical samples in a row for a
stuck data path, which an accelerometer far quieter than a count gives.
"""

import argparse
import dataclasses
import json
import multiprocessing
import os
import statistics
import sys

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES
from twowheel_ros.scenarios.provenance import provenance
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario

RESULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       'results', 'friction_sensing.json')
# (label, encoder counts per wheel revolution, accelerometer noise in counts rms)
SENSORS = (
    ('vehicle file', None, None),
    ('encoders 3600/rev', 3600, None),
    ('accelerometer 1 count', None, 1.0),
    ('both', 3600, 1.0),
    ('encoders 360000/rev, accelerometer 0.3 count', 360000, 0.3),
)
KEYS = ('common_rms_deg', 'rms_tilt_deg', 'estimator_rms_deg')


def vehicle(counts, noise, friction):
    """Return the vehicle file's parameters with these sensors, with or without friction."""
    params = default_vehicle_params()
    change = {}
    if counts is not None:
        change['wheel_encoder_counts_per_rev'] = counts
    if noise is not None:
        change['imu_noise_counts'] = noise
    if not friction:
        change['motor_coulomb_friction'] = 0.0
    return dataclasses.replace(params, **change)


def run_one(job):
    """Run one (sensor row, friction, setting, seed) job; return (job, metrics)."""
    (label, counts, noise), friction, setting, seed, name, duration = job
    params = vehicle(counts, noise, friction)
    scenario = build_scenario(name, params, duration_s=duration)
    metrics = run_scenario(scenario, params, controller='lqr', io='direct', seed=seed,
                           loop_config=parse_loop_settings(setting.split())).metrics
    return job, {key: float(metrics[key]) for key in KEYS} | {'fell': bool(metrics['fell'])}


def main(argv=None):
    """Run every vehicle, setting and seed; print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine', choices=SCENARIO_NAMES)
    parser.add_argument('--seeds', default='0,1')
    parser.add_argument('--duration', type=float, default=30.0,
                        help='run length, s; 0: the scenario in full')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--variant', action='append', default=[])
    parser.add_argument('--out', default=RESULTS)
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(',')]
    settings = [''] + args.variant
    for setting in settings:
        try:
            parse_loop_settings(setting.split())
        except ValueError as err:
            parser.error(str(err))
    duration = args.duration if args.duration > 0.0 else None
    made_by = provenance(' '.join(['.venv/bin/python bench/experiments/friction_sensing.py']
                                  + (sys.argv[1:] if argv is None else list(argv))))
    jobs = [(row, friction, setting, seed, args.scenario, duration)
            for row in SENSORS for friction in (True, False)
            for setting in settings for seed in seeds]
    with multiprocessing.Pool(args.jobs) as pool:
        results = pool.map(run_one, jobs)
    table = []
    length = f'{duration:g} s' if duration else 'in full'
    print(f'{args.scenario}, lqr, {length}, direct path, seeds {seeds}; means over the '
          'seeds (deg): common / tilt / estimator')
    for row in SENSORS:
        for friction in (True, False):
            cells = []
            for setting in settings:
                got = [m for (r, f, s, _, _, _), m in results
                       if r == row and f == friction and s == setting]
                means = {key: statistics.mean(m[key] for m in got) for key in KEYS}
                fell = sum(m['fell'] for m in got)
                table.append({'sensors': row[0], 'coulomb': friction,
                              'setting': setting or 'defaults', 'fell': fell, **means})
                cells.append(' / '.join(f'{means[k]:.3f}' for k in KEYS)
                             + (f' ({fell} fell)' if fell else ''))
            print(f"{row[0]:46s} {'on ' if friction else 'off'} " + ' | '.join(cells))
    print('settings: ' + '; '.join(f'[{i}] {s or "defaults"}' for i, s in enumerate(settings)))
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, 'w', encoding='utf-8') as stream:
        json.dump({'provenance': made_by, 'scenario': args.scenario, 'seeds': seeds,
                   'duration_s': duration, 'rows': table}, stream, indent=1)
        stream.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
