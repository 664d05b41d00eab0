"""
Experiment: what the LQR design weights give with the best filter, and their margin.

    .venv/bin/python bench/experiments/law_floor_weights.py
        [--weight 'NAME=VALUE ...' ...] [--payload Q_M]

For the defaults and each `--weight` change (space-separated `DesignWeights` fields,
as `twowheel_gains --weight`), prints the common wheel RMS and the tilt RMS of the
pitch law designed with them and run with the best filter on the vehicle file's
sensors (`sensing_limit.law_floor`, MD25 ticks), beside the worst spectral radius of
the pitch mode over the stroke (three points), the payload mass x0.5-1.5, the ticks
and 0 to 7 periods of pure delay (`gain_design.worst_radii`; 1 or more: the law does
not keep the delay margin). With no `--weight`, a one-at-a-time scan of the pitch
weights at half and twice their default.
"""

import argparse
import sys

from twowheel_ros.control import gain_design
from twowheel_ros.control import sensing_limit
from twowheel_ros.model.vehicle import default_vehicle_params

PITCH_WEIGHTS = ('wheel_rad', 'tilt_rad', 'wheel_rate', 'tilt_rate', 'common_volts',
                 'common_rate_v_per_s')


def default_scan():
    """Return the one-at-a-time changes of the pitch weights."""
    base = gain_design.DesignWeights()
    scan = []
    for name in PITCH_WEIGHTS:
        for factor in (0.5, 2.0):
            scan.append(f'{name}={getattr(base, name) * factor:g}')
    return scan


def main(argv=None):
    """Print one line per weight change."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--weight', action='append', default=None)
    parser.add_argument('--payload', type=float, default=0.0, metavar='Q_M')
    args = parser.parse_args(argv)
    params = default_vehicle_params()
    setting = sensing_limit.vehicle_setting(params)
    floor = sensing_limit.sensing_floor(params, args.payload, setting)
    print(f'Q = {args.payload * 1000:.1f} mm; floor (its own law) common '
          f'{floor.common_rms_deg:.3f} deg, tilt {floor.tilt_rms_deg:.3f} deg')
    for change in [''] + (args.weight if args.weight is not None else default_scan()):
        try:
            weights = gain_design.parse_weight_settings(change.split())
            gains = gain_design.design_gains(params, args.payload, weights)[0]
            common_deg, tilt_deg = sensing_limit.law_floor(params, args.payload, setting,
                                                           gains)
        except ValueError as err:
            print(f'{change or "defaults":28s} {err}')
            continue
        schedule = gain_design.design_schedule(params, weights=weights)
        radius = gain_design.worst_radii(params, schedule, q_points=3)['common'][0]
        margin = 'keeps the margin' if radius < 1.0 else 'no margin'
        print(f'{change or "defaults":28s} common {common_deg:.3f} tilt {tilt_deg:.3f} '
              f'worst radius {radius:.4f} ({margin})', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
