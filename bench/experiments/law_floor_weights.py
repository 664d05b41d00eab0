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

Then the same for the floor's own laws (`sensing_limit`, the tick law of each wheel
weight of its scan, its other weights fixed): the common and tilt RMS, whether the
volts step keeps 3 sigma inside the MD25 ramp, and the worst radius per tick interval
of the law on the true state (`sensing_limit.tick_law_radius`) over the payload mass
x0.5-1.5 and 0 to 7 periods by which the state it is given is older than it assumes.
"""

import argparse
import math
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
    print_floor_laws(params, args.payload, setting)
    return 0


def print_floor_laws(params, payload_q_m, setting, period_s=gain_design.CONTROL_PERIOD_S):
    """Print the floor's tick law of each wheel weight with its worst radius."""
    ticks = sensing_limit.tick_periods(period_s)
    plants = [sensing_limit._filtered_plant(
        params.replace(payload_mass=params.payload_mass * scale), payload_q_m, period_s)[:2]
        for scale in gain_design.MASS_SCALES]
    delays = range(gain_design.delay_margin_steps(period_s) + 1)
    print("the floor's laws: wheel weight (rad), common / tilt deg, ramp kept, worst radius, "
          'first delay (periods) without margin at mass x' + ' / x'.join(
              f'{scale:g}' for scale in gain_design.MASS_SCALES))
    for law in sensing_limit.tick_laws(params, payload_q_m, setting, period_s):
        radii = [[sensing_limit.tick_law_radius(plant_phi, plant_gam, law.gain_k, ticks, d)
                  for d in delays] for plant_phi, plant_gam in plants]
        first = [next((str(d) for d, r in zip(delays, row) if r >= 1.0), '-') for row in radii]
        print(f'  {law.wheel_weight_rad:.4f}  {math.degrees(math.sqrt(law.cov[0, 0])):.3f} / '
              f'{math.degrees(math.sqrt(law.cov[1, 1])):.3f}  '
              f'ramp {"kept" if law.ramp_kept else "exceeded"}  '
              f'worst radius {max(max(row) for row in radii):.4f}  first {"/".join(first)}',
              flush=True)


if __name__ == '__main__':
    sys.exit(main())
