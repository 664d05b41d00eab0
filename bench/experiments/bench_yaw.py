"""
Benchmark (diagnosis): the wheel tracking error split into its yaw and pitch modes.

    .venv/bin/python bench/experiments/bench_yaw.py [--scenarios step,staged,sine] [--controller lqr]
        [--sensors realistic|ideal] [--io rig|direct] [--seeds 0,1,2,3] [--duration S]
        [--set NAME=VALUE ...]

Runs each scenario with `scenario_runner.run_scenario` and prints, per run, the
headline tracking RMS (deg, mean of both wheels, as metrics.json) and the RMS after the
first second of the differential (yaw) part (e_R - e_L) / 2 and the common (pitch) part
(e_R + e_L) / 2 of the absolute wheel-angle errors from the simulator's truth, then the
means over the seeds. The yaw integral of `lqr` acts on the first; the pitch rocking
(README, "Results and the targets of issue 5") is the second.
"""

import argparse
import sys

import numpy as np

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import parse_loop_settings
from twowheel_ros.scenarios.runner import run_scenario


def mode_errors_deg(log):
    """Return (yaw rms, pitch rms) in deg of a RunLog's wheel errors after t = 1 s."""
    # true_*_rad are the absolute wheel angles, the ones metrics.tracking_rms_deg scores.
    t = log.column('t_s')
    e_l = log.column('ref_left_rad') - log.column('true_left_rad')
    e_r = log.column('ref_right_rad') - log.column('true_right_rad')
    keep = t >= 1.0
    yaw = 0.5 * (e_r - e_l)[keep]
    pitch = 0.5 * (e_r + e_l)[keep]
    return (float(np.degrees(np.sqrt(np.mean(yaw ** 2)))),
            float(np.degrees(np.sqrt(np.mean(pitch ** 2)))))


def main(argv=None):
    """Run the scenarios and print the split errors."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--scenarios', default='step,staged,sine,drive,combined')
    parser.add_argument('--controller', default='lqr', choices=('lqr', 'paper_pd'))
    parser.add_argument('--sensors', default='realistic', choices=('realistic', 'ideal'))
    parser.add_argument('--io', default='rig', choices=('rig', 'direct'))
    parser.add_argument('--seeds', default='0,1,2,3')
    parser.add_argument('--duration', type=float, default=None)
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    args = parser.parse_args(argv)
    params = default_vehicle_params()
    config = parse_loop_settings(args.set)
    seeds = [int(s) for s in args.seeds.split(',')]
    path = 'ideal' if args.sensors == 'ideal' else args.io
    print(f'{"scenario":>9} {"seed":>4} {"fell":>5} {"track_deg":>9} {"yaw_deg":>8} '
          f'{"pitch_deg":>9} {"tilt_max":>8}')
    for name in args.scenarios.split(','):
        rows = []
        for seed in seeds:
            scenario = build_scenario(name, params, duration_s=args.duration)
            result = run_scenario(scenario, params, args.controller, path, seed,
                                  loop_config=config)
            m = result.metrics
            yaw, pitch = mode_errors_deg(result.log)
            rows.append((m['tracking_rms_deg'], yaw, pitch, m['max_tilt_deg']))
            print(f'{name:>9} {seed:>4} {str(m["fell"]):>5} {m["tracking_rms_deg"]:9.3f} '
                  f'{yaw:8.3f} {pitch:9.3f} {m["max_tilt_deg"]:8.2f}', flush=True)
        mean = np.mean(np.array(rows), axis=0)
        print(f'{name:>9} {"mean":>4} {"":>5} {mean[0]:9.3f} {mean[1]:8.3f} {mean[2]:9.3f} '
              f'{mean[3]:8.2f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
