"""
Experiment: the largest push survived on the same seeds, median and worst.

    .venv/bin/python bench/experiments/bench_push.py [--seeds 0-7]
        [--controller lqr] [--tolerance 0.002] [--true-tilt]
        [--variant 'NAME=VALUE NAME=VALUE' ...]

Runs the runner's push search (doubling from 0.5 N s, then bisection) on the rig path,
realistic sensors, once per seed for the defaults and for each `--variant` (loop
settings, as the runner's `--set`), and prints the largest impulse survived per seed,
the median and the worst (smallest). The search's own tolerance (0.02 N s) is coarse
next to pushes of a few hundredths of a newton second, so this one bisects to
`--tolerance`. `--true-tilt` gives the loop the simulator's true tilt: what the push
costs the estimate, not a score.
"""

import argparse
import statistics
import sys

# The seed list is read as settings_seeds.py reads it (this folder is on the path).
from settings_seeds import parse_seeds
from settings_seeds import parse_variants
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.runner import search_push


def main(argv=None):
    """Run the push search for every variant on every seed and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--controller', default='lqr', choices=('lqr', 'paper_pd'))
    parser.add_argument('--seeds', default='0-7')
    parser.add_argument('--tolerance', type=float, default=0.002,
                        help='bisection tolerance, N s (default 0.002)')
    parser.add_argument('--true-tilt', action='store_true',
                        help='diagnosis: the loop gets the true tilt')
    parser.add_argument('--variant', action='append', default=[],
                        help='space-separated NAME=VALUE loop settings; repeatable')
    args = parser.parse_args(argv)
    if not args.tolerance > 0.0:
        parser.error(f'--tolerance must be positive, got {args.tolerance}')
    params = default_vehicle_params()
    seeds = parse_seeds(args.seeds)
    try:
        variants = parse_variants(args.variant)
    except ValueError as err:
        parser.error(str(err))
    tilt = 'true tilt' if args.true_tilt else 'estimated tilt'
    print(f'push, {args.controller}, realistic, rig path, {tilt}, seeds {seeds}, '
          f'tolerance {args.tolerance} N s')
    for label, settings in variants:
        impulses = []
        for seed in seeds:
            best, tried = search_push(params, args.controller, 'rig', seed,
                                      loop_config=settings, tolerance_ns=args.tolerance,
                                      true_tilt=args.true_tilt)
            impulses.append(0.0 if best is None else best.metrics['max_impulse_ns'])
        shown = ' '.join(f'{v:6.3f}' for v in impulses)
        print(f'{label}: max_impulse_ns median {statistics.median(impulses):6.3f} '
              f'worst {min(impulses):6.3f} | {shown}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
