"""
Experiment: the floor ladder, each realism's measured common-mode wander beside its floor.

    .venv/bin/python bench/experiments/floor_ladder.py [--scenario sine] [--duration S]
        [--seeds 0] [--controller lqr] [--set NAME=VALUE ...] [--rows NAME,...]
        [--loop-only]

For each realism of the simulator on its own (accelerometer noise, accelerometer code
rounding, encoder counts, the MD25 stage: bytes, ramp and 25 ms ticks) and for all of
them, without the motors' Coulomb friction, and then all of them with it, the scenario
runs on the direct sensor path twice: with the loop's settings (`loop`) and with the
tilt filter told the row's own noise (`row`: `row_filter`, the filter the floor
assumes). Each `common_rms_deg` (ground truth, after the first second) is printed
beside the LQG floor that `twowheel_gains --limit` computes for the same noise sources
(`sensing_limit.sensing_floor` at the scenario's payload, 0 mm, with the MD25's ticks
where the row has the MD25 stage) and beside the count floor: for rows with encoder
counts, the floor and the count's own share in quadrature (`count_floor_deg`). The
target of a row: within 1.5x of its count floor, or 0.3 deg of it where that is
larger. With `lqr`, `law` is what the loop's own gains reach with the best filter on
the row's noise (`sensing_limit.law_floor`), the floor of this law rather than of the
best one. One job at a time; `--set` changes a balance loop parameter in every run.
"""

import argparse
import dataclasses
import math
import sys
import time

from twowheel_ros.control import gain_design
from twowheel_ros.control import sensing_limit
from twowheel_ros.control.estimator import ENCODER_NOISE_COUNTS
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.sim.simulator import SimConfig

# The simulator with every sensor and output-stage realism off but the accelerometer's
# low-pass, which the floor keeps as a state too.
SIM_NONE = {'md25_ramp': False, 'md25_quantise': False, 'encoder_quantise': False,
            'accel_noise': False, 'accel_quantise': False, 'accel_saturate': False}
# (row, simulator switches turned on, the floor's setting changes from "none").
LADDER = (
    ('accelerometer noise', {'accel_noise': True}, {'accel_noise_counts': None}),
    ('accelerometer rounding', {'accel_quantise': True, 'accel_saturate': True},
     {'accel_quantise': True}),
    ('encoder counts', {'encoder_quantise': True}, {'encoder_quantise': True}),
    ('MD25 stage', {'md25_ramp': True, 'md25_quantise': True}, {'md25': True}),
    ('all', dict.fromkeys(SIM_NONE, True),
     {'accel_noise_counts': None, 'accel_quantise': True, 'encoder_quantise': True,
      'md25': True}),
)
# Without Coulomb friction the feed-forwards that cancel it are off too.
NO_FRICTION_LOOP = {'friction_ff_fraction': 0.0, 'pd_friction_ff_fraction': 0.0,
                    'diff_friction_ff_fraction': 0.0, 'estimator_friction_feedforward': False}
RATIO_TARGET = 1.5
ABSOLUTE_TARGET_DEG = 0.3
# An exact sensor, as the filter is told of it (the loop's parameters need a positive
# noise), and the process noise of a row whose volts reach the motors exactly: only
# the linearisation is left.
EXACT_COUNTS = 0.01
EXACT_PROCESS = {'estimator_wheel_accel_noise': 0.001, 'estimator_tilt_accel_noise': 0.001,
                 'estimator_offset_walk_v': 0.001}
# With encoder counts the error of a count is no white noise: a filter as sure of its
# model as EXACT_PROCESS reads a count's step as motion and the robot falls.
COUNT_PROCESS = {'estimator_wheel_accel_noise': 0.01, 'estimator_tilt_accel_noise': 0.01,
                 'estimator_offset_walk_v': 0.01}
# With the MD25 stage the filter predicts with the board's expected output; what it
# cannot know, the ticks' phase, goes in as wheel acceleration noise.
MD25_PROCESS = {'estimator_input_model': 'md25_ticks', 'estimator_wheel_accel_noise': 0.5,
                'estimator_tilt_accel_noise': 0.01, 'estimator_offset_walk_v': 0.01}


def row_filter(params, changes):
    """
    Return the loop settings that tell the tilt filter a row's own noise.

    The accelerometer's rms counts (noise and code rounding, as the row has them), the
    encoders' (the filter's model of a count, or exact), and the process noise.
    """
    setting = floor_setting(params, changes)
    accel_var = setting.accel_noise_counts ** 2 + (1.0 / 12.0 if setting.accel_quantise
                                                   else 0.0)
    if setting.md25:
        out = dict(MD25_PROCESS)
    else:
        out = dict(COUNT_PROCESS if setting.encoder_quantise else EXACT_PROCESS)
    out['estimator_accel_noise_counts'] = max(math.sqrt(accel_var), EXACT_COUNTS)
    out['estimator_encoder_noise_counts'] = (ENCODER_NOISE_COUNTS if setting.encoder_quantise
                                             else EXACT_COUNTS)
    return out


def count_floor_deg(params, floor_deg, encoder_quantise):
    """
    Return the floor with the encoder count's own share, deg of common wheel angle.

    A wheel at rest is known to its count only: whatever the filter, its place in the
    count stays unknown, uniform over it, count / sqrt(12) per wheel and count /
    sqrt(24) for the mean of two. The white count noise of the LQG floor averages away
    instead, so it leaves this out.
    """
    if not encoder_quantise:
        return floor_deg
    count_deg = math.degrees(params.encoder_count_rad) / math.sqrt(24.0)
    return math.hypot(floor_deg, count_deg)


def floor_setting(params, changes):
    """Return the SensorSetting of a ladder row (None: the vehicle file's value)."""
    none = sensing_limit.SensorSetting(
        accel_noise_counts=0.0, encoder_counts_per_rev=params.wheel_encoder_counts_per_rev,
        accel_quantise=False, encoder_quantise=False, md25=False)
    values = {key: (params.imu_noise_counts if value is None else value)
              for key, value in changes.items()}
    return dataclasses.replace(none, **values)


def measure(params, scenario_name, controller, duration_s, seed, switches, friction, extra):
    """Return the metrics of one run with the given simulator switches."""
    config = dict(SIM_NONE)
    config.update(switches)
    sim_config = SimConfig(seed=seed, plant=PlantConfig(motor_coulomb=friction), **config)
    scenario = build_scenario(scenario_name, params, duration_s=duration_s)
    loop_config = dict(extra)
    if not friction:
        loop_config.update(NO_FRICTION_LOOP)
    result = run_scenario(scenario, params, controller=controller, io='direct', seed=seed,
                          loop_config=loop_config, sim_config=sim_config)
    return result.metrics


def main(argv=None):
    """Run the ladder and print each row beside its floor."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine')
    parser.add_argument('--controller', default='lqr', choices=('lqr', 'paper_pd'))
    parser.add_argument('--duration', type=float, default=30.0, help='run length, s')
    parser.add_argument('--seeds', default='0', help='comma-separated simulator seeds')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter in every row; repeatable')
    parser.add_argument('--rows', default=None,
                        help='comma-separated row names to run (default: all); "all" and '
                             '"all+Coulomb" name the last two')
    parser.add_argument('--loop-only', action='store_true',
                        help='run the loop settings only, not the row filter')
    args = parser.parse_args(argv)
    params = default_vehicle_params()
    try:
        extra = parse_loop_settings(args.set)
    except ValueError as err:
        parser.error(str(err))
    seeds = [int(s) for s in args.seeds.split(',') if s.strip()]
    wall0 = time.perf_counter()
    print(f'{args.scenario}, {args.controller}, {args.duration:g} s, seeds {seeds}, direct '
          f'path{", with " + ", ".join(args.set) if args.set else ""}; '
          f'measured per seed, floor at Q = 0 mm (deg)')
    print(f'{"realism on":24s} {"Coulomb":>7s} {"seed":>4s} {"filter":>6s} {"fell":>5s} '
          f'{"common":>7s} {"floor":>6s} {"count":>6s} {"ratio":>6s} {"target":>6s} '
          f'{"law":>6s} {"tilt":>6s} {"floor":>6s} {"diff":>6s}')
    gains = gain_design.design_gains(params, 0.0)[0] if args.controller == 'lqr' else None
    rows = [(name, switches, changes, False) for name, switches, changes in LADDER]
    rows.append(('all', LADDER[-1][1], LADDER[-1][2], True))
    if args.rows is not None:
        wanted = {r.strip() for r in args.rows.split(',')}
        known = {name for name, _, _ in LADDER} | {'all+Coulomb'}
        if wanted - known:
            parser.error(f'unknown rows: {", ".join(sorted(wanted - known))}')
        rows = [row for row in rows
                if (row[0] + ('+Coulomb' if row[3] else '')) in wanted]
    for name, switches, changes, friction in rows:
        setting = floor_setting(params, changes)
        floor = sensing_limit.sensing_floor(params, 0.0, setting)
        floor_deg = count_floor_deg(params, floor.common_rms_deg, setting.encoder_quantise)
        law = math.nan
        if gains is not None:
            try:
                law = sensing_limit.law_floor(params, 0.0, setting, gains)[0]
            except ValueError:
                law = math.inf  # the law is unstable on this row's model
        filters = [('loop', extra)]
        if not friction and not args.loop_only:
            filters.append(('row', {**extra, **row_filter(params, changes)}))
        for seed in seeds:
            for label, loop_settings in filters:
                m = measure(params, args.scenario, args.controller, args.duration, seed,
                            switches, friction, loop_settings)
                common = m['common_rms_deg']
                ratio = common / floor_deg if floor_deg > 0 else math.inf
                met = common <= max(RATIO_TARGET * floor_deg, floor_deg + ABSOLUTE_TARGET_DEG)
                target = ('met' if met else 'missed') if not friction else '-'
                print(f'{name:24s} {"on" if friction else "off":>7s} {seed:4d} {label:>6s} '
                      f'{str(m["fell"]):>5s} {common:7.3f} {floor.common_rms_deg:6.3f} '
                      f'{floor_deg:6.3f} {ratio:6.1f} {target:>6s} {law:6.3f} '
                      f'{m["rms_tilt_deg"]:6.3f} '
                      f'{floor.tilt_rms_deg:6.3f} {m["diff_rms_deg"]:6.3f}', flush=True)
    print(f'wall {time.perf_counter() - wall0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
