"""
A do-nothing periodic task: how long the core itself goes missing.

    python bench/perf/core_probe.py --seconds S --interval-ms 1 --out FILE

Wakes every `--interval-ms` on an absolute schedule (it sleeps to each due time),
does nothing, and writes to FILE (JSON) every wake-up later than
`--report-ms` after its due time: [due ns, woken ns] on CLOCK_MONOTONIC, the
clock of `time.perf_counter_ns` in every process. `bench_one_core.py` runs it
beside the graph on the same core, one real-time priority above the graph, so
that neither the graph nor any ordinary process can delay it: a late wake-up of the
probe is the core taken by the kernel, a higher-priority task or the host (a
virtual machine's steal time).
"""

import argparse
import json
import signal
import time


def run(seconds_s, interval_ns, report_ns, stop=None):
    """
    Wake every interval for `seconds_s`; return (late [(due, woken)], wake-ups).

    Stops early once `stop['now']` is true (set by a signal handler).
    """
    stop = {'now': False} if stop is None else stop
    clock = time.CLOCK_MONOTONIC
    start_ns = time.clock_gettime_ns(clock)
    end_ns = start_ns + round(seconds_s * 1e9)
    due_ns = start_ns
    late = []
    wakes = 0
    while not stop['now']:
        due_ns += interval_ns
        if due_ns >= end_ns:
            break
        delay_ns = due_ns - time.clock_gettime_ns(clock)
        if delay_ns > 0:
            time.sleep(delay_ns * 1e-9)
        now_ns = time.clock_gettime_ns(clock)
        wakes += 1
        if now_ns - due_ns > report_ns:
            late.append((due_ns, now_ns))
            # Back on the grid after a long gap, not a burst of catch-up wake-ups.
            due_ns += ((now_ns - due_ns) // interval_ns) * interval_ns
    return late, wakes


def main(argv=None):
    """Run the probe and write its late wake-ups."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, required=True)
    parser.add_argument('--interval-ms', type=float, default=1.0)
    parser.add_argument('--report-ms', type=float, default=0.5,
                        help='record the wake-ups later than this (default 0.5 ms)')
    parser.add_argument('--out', required=True)
    args = parser.parse_args(argv)
    stop = {'now': False}

    def on_signal(_signum, _frame):
        stop['now'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    late, wakes = run(args.seconds, round(args.interval_ms * 1e6), round(args.report_ms * 1e6),
                      stop)
    with open(args.out, 'w') as out:
        json.dump({'interval_ms': args.interval_ms, 'report_ms': args.report_ms,
                   'wakes': wakes, 'late': late}, out)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
