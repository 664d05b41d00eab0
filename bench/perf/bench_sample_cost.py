"""
Benchmark: wall time per 5 ms control sample of the headless closed loop, by part.

    .venv/bin/python bench/perf/bench_sample_cost.py [--scenario step] [--seconds 10]
                                                [--repeat 3] [--quick] [--json FILE]

Runs `scenario_runner.run_scenario` (io='rig', lqr, seed 0), the same computation
as the lockstep sim graph without ROS, and times each part with time.perf_counter
around its method (about 1 us of timing overhead per call):

- `estimator`: one `TiltEstimator.update` (the graph runs two per sample: the
  sim's ImuIo for imu/data and the controller's BalanceLoop);
- `loop step`: `BalanceLoop.step` in all, its estimator update included;
- `rig read`: the drivers reading the emulators (MD25 encoders, SCA3000, stepper
  status) at t_k; `rig command`: the drivers writing the speeds and payload target;
- `rig advance`: `SimRig.advance`, five 1 ms physics steps with the emulators.

It prints the best of `--repeat` runs of each figure (ms per sample, wall and the
thread's CPU time) and the best
headless real-time factor of as many runs without the timing wrappers (`--quick`: 4 s
runs). The lockstep target (>= 10x) leaves 0.5 ms per sample for all of it plus the
two processes' ROS work. The machine is shared (2 cores): the load average is printed.
"""

import argparse
import os

import method_timer  # bench/perf/method_timer.py, next to this script
import perf_output
from twowheel_ros.control import control_loop
from twowheel_ros.control import estimator
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import runner as scenario_runner
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.sim import rig as sim_rig


def measure(scenario_name, seconds, timed=True):
    """
    Run one headless scenario; return ({part: ms per sample}, real-time factor).

    With `timed` off nothing is wrapped (the factor without the timing overhead).
    """
    params = default_vehicle_params()
    scenario = build_scenario(scenario_name, params, duration_s=seconds)
    if not timed:
        result = scenario_runner.run_scenario(scenario, params, 'lqr', 'rig', 0)
        return {}, result.real_time_factor
    io_class = type(scenario_runner.make_io('rig', params, 0, None, 0.0))
    parts = [(estimator.TiltEstimator, 'update', 'estimator'),
             (control_loop.BalanceLoop, 'step', 'loop step'),
             (io_class, 'read', 'rig read'),
             (io_class, 'command', 'rig command'),
             (sim_rig.SimRig, 'advance', 'rig advance')]
    totals = {key: method_timer.new_sums() for _, _, key in parts}
    originals = [(cls, name, method_timer.time_method(cls, name, totals[key]))
                 for cls, name, key in parts]
    try:
        result = scenario_runner.run_scenario(scenario, params, 'lqr', 'rig', 0)
    finally:
        for cls, name, original in originals:
            setattr(cls, name, original)
    samples = len(result.log)
    # The wall time per sample (index 2 of the sums), and the thread's CPU time (index 1),
    # which other load on the machine changes less.
    costs = {key: 1e3 * value[2] / samples for key, value in totals.items()}
    costs.update({f'{key} CPU': 1e3 * value[1] / samples for key, value in totals.items()})
    return costs, result.real_time_factor


def main(argv=None):
    """Run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--scenario', default='step', help='scenario (default step)')
    parser.add_argument('--seconds', type=float, default=None,
                        help='simulated seconds per run (default 10)')
    parser.add_argument('--repeat', type=int, default=3, help='runs (default 3)')
    perf_output.add_options(parser, '4 simulated seconds per run')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 4.0, 10.0)
    figures = perf_output.Figures('bench_sample_cost', {'scenario': args.scenario,
                                                        'seconds': args.seconds,
                                                        'repeat': args.repeat})
    print(f'bench_sample_cost: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} '
          f'cores; headless {args.scenario}, io=rig, lqr, seed 0, {args.seconds:g} s')
    best = {}
    best_rtf = 0.0
    for _ in range(max(1, args.repeat)):
        costs, _ = measure(args.scenario, args.seconds)
        for key, value in costs.items():
            best[key] = min(best.get(key, value), value)
        best_rtf = max(best_rtf, measure(args.scenario, args.seconds, timed=False)[1])
    for key, value in best.items():
        print(f'  {key:16s} {value:.3f} ms per sample')
        figures.add(f'{key} per sample (best)', value, 'ms')
    print(f'  real-time factor (best, untimed runs) {best_rtf:.2f}x, i.e. '
          f'{5.0 / best_rtf:.3f} ms per 5 ms sample')
    figures.add('headless real-time factor (best, untimed)', best_rtf, 'x')
    figures.add('headless wall time per 5 ms sample', 5.0 / best_rtf, 'ms')
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
