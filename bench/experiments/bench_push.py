"""
Experiment: the largest push survived on the same seeds, median and worst.

    .venv/bin/python bench/experiments/bench_push.py [--seeds 0-7]
        [--controller lqr] [--tolerance 0.002] [--true-tilt]
        [--variant 'NAME=VALUE NAME=VALUE' ...]
    .venv/bin/python bench/experiments/bench_push.py --trace CSV --impulse I [--seed N]
        [--variant ...] [--accel-ignored-s S]

Runs the runner's push search (doubling from 0.5 N s, then bisection) on the rig path,
realistic sensors, once per seed for the defaults and for each `--variant` (loop
settings, as the runner's `--set`), and prints the largest impulse survived per seed,
the median and the worst (smallest). The search's own tolerance (0.02 N s) is coarse
next to pushes of a few hundredths of a newton second, so this one bisects to
`--tolerance`. `--true-tilt` gives the loop the simulator's true tilt: what the push
costs the estimate, not a score.

`--trace` runs one push of `--impulse` N s (seed `--seed`, the last `--variant`) the
way the runner does and writes, per control sample, the accelerometer's x reading, the
true and estimated tilt, tilt rate and common wheel rate, the filter's accelerometer
innovation (in its predicted standard deviations), its input offset and the volts; it
prints whether the body fell and the largest mean of `--window` successive innovations
before the push and during it (what a detector on the innovation would have to tell
apart).
`--accel-ignored-s S` skips the accelerometer update over the first S seconds of the
push: a diagnosis that is handed the push's timing, which the robot does not know.
"""

import argparse
import csv
import math
import statistics
import sys

# The seed list is read as settings_seeds.py reads it (this folder is on the path).
from settings_seeds import parse_seeds
from settings_seeds import parse_variants
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import runner
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import search_push

TRACE_COLUMNS = ('t_s', 'force_n', 'accel_x_mps2', 'true_theta_deg', 'est_theta_deg',
                 'true_rate_rad_s', 'est_rate_rad_s', 'true_common_rate_rad_s',
                 'est_common_rate_rad_s', 'innovation_sigma', 'accel_used',
                 'input_offset_v', 'volts_left')


def trace_push(params, impulse_ns, seed, settings, accel_ignored_s=0.0):
    """
    Run one push on the rig as `runner.run_scenario` does; return (rows, fell).

    The loop is built here so that its filter's innovation can be read each period.
    """
    scenario = build_scenario('push', params, impulse_ns=impulse_ns)
    push = scenario.disturbances[0]
    config = {'controller': 'lqr'}
    config.update(settings)
    loop = BalanceLoop(params, config, period_s=CONTROL_PERIOD_S)
    plant_io = runner.make_io('rig', params, seed)
    runner._load_trajectory(loop, scenario, CONTROL_PERIOD_S)
    loop.enable(True)
    gate_sigma = loop.estimator.config.innovation_gate_sigma
    rows = []
    fell = False
    count = int(round(scenario.duration_s / CONTROL_PERIOD_S))
    for k in range(count + 1):
        t = k * CONTROL_PERIOD_S
        meas = plant_io.read(t)
        blind = push.start_s <= t < push.start_s + accel_ignored_s
        # A zero gate skips the accelerometer update while the rest runs as usual.
        loop.estimator.config.innovation_gate_sigma = 0.0 if blind else gate_sigma
        loop.set_payload_setpoint(scenario.payload_setpoint_m(t))
        out = loop.step(t, meas)
        truth = plant_io.true_state()
        dist = scenario.disturbance_at(t)
        force = 0.0 if dist is None else dist.force_n
        plant_io.set_disturbance(force, runner._payload_height_m(params, truth.q[3]))
        est = loop.estimator.last
        rows.append((round(t, 6), force, meas.accel_mps2[0], math.degrees(truth.q[2]),
                     math.degrees(est.theta_rad), truth.qd[2], est.rate_rad_s,
                     0.5 * (truth.qd[0] + truth.qd[1]),
                     0.5 * (est.wheel_l_rate + est.wheel_r_rate), est.innovation_sigma,
                     int(est.accel_used), est.input_offset_v, out.volts_l))
        fell = bool(loop.supervisor.tripped or (truth.on_roller and t >= scenario.startup_s))
        if fell:
            break
        if k < count:
            plant_io.command(out.volts_l, out.volts_r, out.payload_target_m)
            plant_io.advance(CONTROL_PERIOD_S)
    return rows, fell, push


def largest_window_mean(values, window):
    """Return the largest |mean| of `window` successive values (0 if too few)."""
    means = [abs(sum(values[i - window:i]) / window) for i in range(window, len(values) + 1)]
    return max(means, default=0.0)


def _trace_main(args, params, variants):
    label, settings = variants[-1]
    rows, fell, push = trace_push(params, args.impulse, args.seed, settings,
                                  args.accel_ignored_s)
    with open(args.trace, 'w', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(TRACE_COLUMNS)
        writer.writerows(rows)
    sigma_at = [(row[0], row[9]) for row in rows if math.isfinite(row[9])]
    quiet = [s for t, s in sigma_at if scenario_quiet(t, push)]
    pushed = [s for t, s in sigma_at if push.start_s <= t < push.start_s + push.duration_s]
    print(f'push {args.impulse} N s, seed {args.seed}, {label}, accelerometer ignored over '
          f'the first {args.accel_ignored_s} s: {"fell" if fell else "stayed up"}; '
          f'largest |mean of {args.window} innovations| (sigmas): before the push '
          f'{largest_window_mean(quiet, args.window):.3f}, during it '
          f'{largest_window_mean(pushed, args.window):.3f}; trace in {args.trace}')
    return 0


def scenario_quiet(t_s, push):
    """Return True for the standing still before the push, after the first second."""
    return 1.0 <= t_s < push.start_s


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
    parser.add_argument('--trace', default=None, metavar='CSV',
                        help='write the trace of one push (--impulse, --seed) to CSV')
    parser.add_argument('--impulse', type=float, default=0.05, help='trace: N s')
    parser.add_argument('--seed', type=int, default=0, help='trace: simulator seed')
    parser.add_argument('--window', type=int, default=6,
                        help='trace: innovations averaged (default 6, 30 ms)')
    parser.add_argument('--accel-ignored-s', type=float, default=0.0,
                        help='trace, diagnosis: skip the accelerometer over the push')
    args = parser.parse_args(argv)
    if not args.tolerance > 0.0:
        parser.error(f'--tolerance must be positive, got {args.tolerance}')
    if args.window < 1:
        parser.error(f'--window must be >= 1, got {args.window}')
    params = default_vehicle_params()
    seeds = parse_seeds(args.seeds)
    try:
        variants = parse_variants(args.variant)
    except ValueError as err:
        parser.error(str(err))
    if args.trace is not None:
        return _trace_main(args, params, variants)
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
