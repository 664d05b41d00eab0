"""
Diagnosis: how large the md25_ticks filter's input noise is in a run.

    .venv/bin/python bench/experiments/input_spread.py [--scenario sine] [--seed 0]
        [--duration S] [--set NAME=VALUE ...]

Runs the scenario on the rig path (realistic sensors, `lqr`) with
`estimator_input_model=md25_ticks` and the given settings, records the rms over the
unknown tick phase of every period's expected common and differential volts (what
the filter takes as input noise, before `estimator_input_spread_scale`), and prints
its rms over the run, its median, 90th and 99th percentiles and the share of periods
in which it is zero: beside the fixed `estimator_input_noise_v` it stands in for.
"""

import argparse
import math
import sys

import numpy as np

from twowheel_ros.control import md25_input_model
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario


def main(argv=None):
    """Run once with the model's period recorded and print the spread's figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--duration', type=float, default=None, help='run length, s')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    args = parser.parse_args(argv)
    try:
        settings = parse_loop_settings(['estimator_input_model=md25_ticks'] + args.set)
    except ValueError as err:
        parser.error(str(err))
    recorded = {}
    period = md25_input_model.Md25InputModel.period

    def recording_period(model, volts_l, volts_r):
        out = period(model, volts_l, volts_r)
        # One model per filter (the loop's, the motor side's): each its own record.
        record = recorded.setdefault(id(model), ([], []))
        record[0].append(model.common_var_v2)
        record[1].append(model.diff_var_v2)
        return out

    md25_input_model.Md25InputModel.period = recording_period
    try:
        params = default_vehicle_params()
        result = run_scenario(build_scenario(args.scenario, params, duration_s=args.duration),
                              params, controller='lqr', io='rig', seed=args.seed,
                              loop_config=settings)
    finally:
        md25_input_model.Md25InputModel.period = period
    print(f'{args.scenario}, seed {args.seed}, lqr, rig, settings {settings}: '
          f"common_rms_deg {result.metrics['common_rms_deg']:.3f}, "
          f"rms_tilt_deg {result.metrics['rms_tilt_deg']:.3f}")
    for i, (common, diff) in enumerate(recorded.values()):
        for mode, variances in (('common', common), ('differential', diff)):
            rms_v = np.sqrt(np.asarray(variances))
            print(f'  filter {i} {mode:12s} periods {rms_v.size}: rms '
                  f'{math.sqrt(float(np.mean(rms_v ** 2))):.3f} V, median '
                  f'{np.median(rms_v):.3f}, p90 {np.percentile(rms_v, 90):.3f}, p99 '
                  f'{np.percentile(rms_v, 99):.3f} V, zero in '
                  f'{100.0 * np.mean(rms_v < 1e-9):.0f} % of periods')
    return 0


if __name__ == '__main__':
    sys.exit(main())
