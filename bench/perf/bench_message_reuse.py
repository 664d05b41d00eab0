"""
Benchmark: building a hot-path message per sample versus filling one again.

    .venv/bin/python bench/perf/bench_message_reuse.py [--calls N] [--quick] [--json FILE]

Times (timeit, best of 5 rounds of N calls) each message the graph publishes every
control step, built new by its `conversions` function and filled again through the
same function's `msg=` argument: imu/data, imu/data_raw, the wheels' joint_states
and wheel_cmd. Prints microseconds per call (`--quick`, make bench: 2000 calls).
"""

import argparse
import timeit

from builtin_interfaces.msg import Time
import perf_output  # bench/perf/perf_output.py, next to this script

from twowheel_ros.ros.infra import conversions

STAMP = Time(sec=1, nanosec=2)
CASES = {
    'imu/data': lambda msg: conversions.imu_estimate_msg(
        STAMP, 'imu_link', 0.01, 0.02, 1e-6, 1e-4, (0.1, 0.0, 9.8), 1e-3, msg=msg),
    'imu/data_raw': lambda msg: conversions.imu_raw_msg(
        STAMP, 'imu_link', (0.1, 0.0, 9.8), 1e-3, msg=msg),
    'joint_states (wheels)': lambda msg: conversions.wheel_joint_state(
        STAMP, (0.1, 0.2), (0.3, 0.4), msg=msg),
    'wheel_cmd': lambda msg: conversions.wheel_cmd_msg(1.0, -1.0, STAMP, msg=msg),
}


def main(argv=None):
    """Time every case both ways and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--calls', type=int, default=None,
                        help='calls per round (default 20000)')
    perf_output.add_options(parser, '2000 calls per round')
    args = parser.parse_args(argv)
    args.calls = perf_output.quick_default(args, 'calls', 2000, 20000)
    figures = perf_output.Figures('bench_message_reuse', {'calls': args.calls})
    print('| message | built, us | filled again, us |')
    print('|---|---|---|')
    for name, make in CASES.items():
        msg = make(None)
        new_s = min(timeit.repeat(lambda: make(None), number=args.calls, repeat=5))
        again_s = min(timeit.repeat(lambda: make(msg), number=args.calls, repeat=5))
        print(f'| {name} | {1e6 * new_s / args.calls:.1f} | {1e6 * again_s / args.calls:.1f} |')
        figures.add('built', 1e6 * new_s / args.calls, 'us', name)
        figures.add('filled again', 1e6 * again_s / args.calls, 'us', name)
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
