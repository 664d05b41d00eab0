"""
Benchmark (diagnosis): which part of the realistic plant limits the tracking.

    .venv/bin/python bench/experiments/bench_realism.py [--scenario sine] [--controller lqr]
        [--duration S] [--seeds 0,1] [--jobs N] [--set NAME=VALUE ...]
        [--weight NAME=VALUE ...] [--vehicle FILE]

Runs one scenario on the direct sensor path (`scenario_runner.run_scenario` with a
`SimConfig`) once per row of REALISMS: every sensor and output-stage realism off but
the accelerometer low-pass (the estimator models it), then each one switched on alone,
then all of them; each row with and without the motors' Coulomb friction (without it
the controller's and the estimator's friction feed-forwards are off as well). It
prints, per row, the mean over the seeds of the tracking RMS (deg, both wheels), the
RMS tilt (deg) and the estimator RMS (deg).

In the paper scenarios the wheels turn in opposite directions, so nothing in the
commanded motion excites the pitch: what a row adds to the ideal row is the pitch
rocking that its realism sustains through the estimator and the loop. `--set` changes
a balance loop parameter in every row (for example the filter's process noise,
`estimator_*`), `--weight` an LQR design weight (as `twowheel_gains --weight`), and
`--vehicle` another vehicle file for the simulator, the filter and the gains alike (for
example a different `imu.noise_counts`).
"""

import argparse
import multiprocessing
import sys
import time

import numpy as np

from twowheel_ros.control import gain_design
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.sim.simulator import SimConfig

ALL_OFF = {'md25_ramp': False, 'md25_quantise': False, 'encoder_quantise': False,
           'accel_noise': False, 'accel_quantise': False, 'accel_saturate': False}
# (row name, SimConfig switches turned back on)
REALISMS = (
    ('none (low-pass only)', {}),
    ('accelerometer noise', {'accel_noise': True}),
    ('accelerometer quantisation', {'accel_quantise': True, 'accel_saturate': True}),
    ('MD25 ticks, ramp and bytes', {'md25_ramp': True, 'md25_quantise': True}),
    ('encoder quantisation', {'encoder_quantise': True}),
    ('all (realistic)', dict.fromkeys(ALL_OFF, True)),
)
NO_FRICTION_LOOP = {'friction_ff_fraction': 0.0, 'pd_friction_ff_fraction': 0.0,
                    'diff_friction_ff_fraction': 0.0, 'estimator_friction_feedforward': False}


def _run(job):
    scenario_name, controller, duration, seed, switches, friction, extra, vehicle = job
    params = load_vehicle_params(vehicle) if vehicle else default_vehicle_params()
    config = dict(ALL_OFF)
    config.update(switches)
    sim_config = SimConfig(seed=seed, plant=PlantConfig(motor_coulomb=friction), **config)
    scenario = build_scenario(scenario_name, params, duration_s=duration)
    loop_config = dict(extra)
    if not friction:
        loop_config.update(NO_FRICTION_LOOP)
    result = run_scenario(scenario, params, controller=controller, io='direct', seed=seed,
                          loop_config=loop_config, sim_config=sim_config)
    m = result.metrics
    return (m['fell'], m['tracking_rms_deg'], m['rms_tilt_deg'], m['estimator_rms_deg'])


def main(argv=None):
    """Run the realism rows and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine')
    parser.add_argument('--controller', default='lqr', choices=('lqr', 'paper_pd'))
    parser.add_argument('--duration', type=float, default=20.0, help='run length, s')
    parser.add_argument('--seeds', default='0,1', help='comma-separated simulator seeds')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter in every row; repeatable')
    parser.add_argument('--weight', action='append', default=[], metavar='NAME=VALUE',
                        help='design lqr with this LQR weight changed; repeatable')
    parser.add_argument('--vehicle', default=None,
                        help='vehicle YAML (default: the installed config/vehicle.yaml)')
    args = parser.parse_args(argv)
    try:
        params = (load_vehicle_params(args.vehicle) if args.vehicle
                  else default_vehicle_params())
        extra = parse_loop_settings(args.set)
        if args.weight:
            extra.update(gain_design.weight_loop_params(params, args.weight))
    except ValueError as err:
        parser.error(str(err))
    seeds = [int(s) for s in args.seeds.split(',') if s.strip()]
    jobs = [(args.scenario, args.controller, args.duration, seed, switches, friction, extra,
             args.vehicle)
            for friction in (True, False) for _, switches in REALISMS for seed in seeds]
    wall0 = time.perf_counter()
    with multiprocessing.Pool(max(1, args.jobs)) as pool:
        results = pool.map(_run, jobs)
    changed = ', '.join(args.set + args.weight + ([args.vehicle] if args.vehicle else []))
    print(f'{args.scenario}, {args.controller}, {args.duration:g} s, seeds {seeds}, direct '
          f'path{f", with {changed}" if changed else ""}; means over the seeds (deg)')
    print(f'{"realism on":28s} {"Coulomb":>8s} {"fell":>5s} {"track_rms":>10s} '
          f'{"tilt_rms":>9s} {"est_rms":>8s}')
    k = 0
    for friction in (True, False):
        for name, _ in REALISMS:
            rows = results[k:k + len(seeds)]
            k += len(seeds)
            fell = sum(1 for r in rows if r[0])
            track, tilt, est = (float(np.mean([r[i] for r in rows])) for i in (1, 2, 3))
            print(f'{name:28s} {"on" if friction else "off":>8s} {fell:>5d} {track:10.2f} '
                  f'{tilt:9.2f} {est:8.3f}')
    print(f'wall {time.perf_counter() - wall0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
