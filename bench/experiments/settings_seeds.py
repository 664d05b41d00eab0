"""
Experiment: balance-loop settings compared on the same seeds, median and worst.

    .venv/bin/python bench/experiments/settings_seeds.py [--scenario sine]
        [--seeds 0-7] [--duration S] [--keys common_rms_deg,rms_tilt_deg]
        [--variant 'NAME=VALUE NAME=VALUE' ...] [--command-delay-periods N]
        [--motion-over sine]

Runs the scenario on the rig path (realistic sensors, `lqr`) once per seed for the
defaults and for each `--variant` (space-separated loop settings, as the runner's
`--set`), one job at a time, and prints for each variant and key the value per seed,
the median and the worst (largest), plus how many runs fell. `--command-delay-periods`
holds every command of every run back N extra control periods (the runner's delay
stage). `--motion-over sine` also runs that scenario on the same seeds and prints what
the motion adds to its common-mode wander, sqrt(max(0, common^2 - common_sine^2)) per
seed.
"""

import argparse
import math
import statistics
import sys

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario


def parse_seeds(text):
    """Return the seeds of '0-7' or '0,3,5'."""
    if '-' in text:
        low, high = (int(part) for part in text.split('-', 1))
        return list(range(low, high + 1))
    return [int(part) for part in text.split(',') if part.strip()]


def parse_variants(texts):
    """
    Return [(label, loop overrides)]: the defaults, then each space-separated variant.

    Raises ValueError with the reason for a setting the loop does not have.
    """
    return [('defaults', {})] + [(text, parse_loop_settings(text.split())) for text in texts]


def main(argv=None):
    """Run every variant on every seed and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine')
    parser.add_argument('--controller', default='lqr', choices=('lqr', 'paper_pd'))
    parser.add_argument('--seeds', default='0-7')
    parser.add_argument('--duration', type=float, default=None, help='run length, s')
    parser.add_argument('--keys', default='common_rms_deg,diff_rms_deg,rms_tilt_deg,'
                                          'estimator_rms_deg')
    parser.add_argument('--variant', action='append', default=[],
                        help='space-separated NAME=VALUE loop settings; repeatable')
    parser.add_argument('--command-delay-periods', type=int, default=0, metavar='N',
                        help='extra control periods every command is held back (default 0)')
    parser.add_argument('--motion-over', default=None, metavar='SCENARIO',
                        help='also print the common_rms_deg added over this scenario '
                        '(in quadrature, same seed)')
    args = parser.parse_args(argv)
    params = default_vehicle_params()
    keys = [k for k in args.keys.split(',') if k]
    seeds = parse_seeds(args.seeds)
    try:
        variants = parse_variants(args.variant)
    except ValueError as err:
        parser.error(str(err))
    scenario = build_scenario(args.scenario, params, duration_s=args.duration)
    print(f'{args.scenario}, {args.controller}, realistic, rig path, seeds {seeds}, '
          f'command delay {args.command_delay_periods} periods')

    def run_all(scene, settings):
        return [run_scenario(scene, params, controller=args.controller, io='rig',
                             seed=seed, loop_config=settings,
                             command_delay_periods=args.command_delay_periods).metrics
                for seed in seeds]

    for label, settings in variants:
        results = run_all(scenario, settings)
        fell = sum(1 for m in results if m['fell'])
        print(f'{label}: fell {fell}/{len(seeds)}')
        rows = [(key, [m[key] for m in results]) for key in keys]
        if args.motion_over:
            base = run_all(build_scenario(args.motion_over, params), settings)
            rows.append((f'added over {args.motion_over}',
                         [math.sqrt(max(0.0, m['common_rms_deg'] ** 2
                                        - b['common_rms_deg'] ** 2))
                          for m, b in zip(results, base)]))
        for key, values in rows:
            shown = ' '.join('   nan' if v is None else f'{v:6.3f}' for v in values)
            finite = [v for v in values if v is not None]
            median = statistics.median(finite) if finite else float('nan')
            worst = max(finite) if finite else float('nan')
            print(f'  {key:26s} median {median:7.3f} worst {worst:7.3f} | {shown}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
