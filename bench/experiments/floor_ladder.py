"""
Experiment: the floor ladder, each realism's measured common-mode wander beside its floor.

    .venv/bin/python bench/experiments/floor_ladder.py [--scenario sine] [--duration S]
        [--seeds 0] [--controller lqr] [--set NAME=VALUE ...]

For each realism of the simulator on its own (accelerometer noise, accelerometer code
rounding, encoder counts, the MD25 stage: bytes, ramp and 25 ms ticks) and for all of
them, without the motors' Coulomb friction, and then all of them with it, the scenario
runs on the direct sensor path and its `common_rms_deg` and `rms_tilt_deg` (ground
truth, after the first second) are printed beside the LQG floor that
`twowheel_gains --limit` computes for the same noise sources
(`sensing_limit.sensing_floor` at the scenario's payload, 0 mm), with their ratio and
the target of a row: within 1.5x of its floor, or 0.3 deg of it where that is larger.
One job at a time; `--set` changes a balance loop parameter in every row.
"""

import argparse
import dataclasses
import math
import sys
import time

from twowheel_ros.control import sensing_limit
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
    print(f'{"realism on":24s} {"Coulomb":>7s} {"seed":>4s} {"fell":>5s} {"common":>7s} '
          f'{"floor":>6s} {"ratio":>6s} {"target":>6s} {"tilt":>6s} {"floor":>6s} '
          f'{"diff":>6s}')
    rows = [(name, switches, changes, False) for name, switches, changes in LADDER]
    rows.append(('all', LADDER[-1][1], LADDER[-1][2], True))
    for name, switches, changes, friction in rows:
        floor = sensing_limit.sensing_floor(params, 0.0, floor_setting(params, changes))
        for seed in seeds:
            m = measure(params, args.scenario, args.controller, args.duration, seed,
                        switches, friction, extra)
            common = m['common_rms_deg']
            ratio = common / floor.common_rms_deg if floor.common_rms_deg > 0 else math.inf
            met = common <= max(RATIO_TARGET * floor.common_rms_deg,
                                floor.common_rms_deg + ABSOLUTE_TARGET_DEG)
            target = ('met' if met else 'missed') if not friction else '-'
            print(f'{name:24s} {"on" if friction else "off":>7s} {seed:4d} '
                  f'{str(m["fell"]):>5s} {common:7.3f} {floor.common_rms_deg:6.3f} '
                  f'{ratio:6.1f} {target:>6s} {m["rms_tilt_deg"]:6.3f} '
                  f'{floor.tilt_rms_deg:6.3f} {m["diff_rms_deg"]:6.3f}')
    print(f'wall {time.perf_counter() - wall0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
