"""
Benchmark: CPU time per lockstep sample of the main parts, in the graph's own processes.

    .venv/bin/python bench/perf/bench_graph_parts.py [--seconds S] [--quick] [--json FILE]

Runs the lockstep sim graph (`twowheel_bringup --sim --lockstep --scenario step`)
for S wall seconds with a `sitecustomize` (written to a temporary folder put first
on PYTHONPATH) that wraps, in the sim and balance_controller processes,
`rclpy.publisher.Publisher.publish`, `TiltEstimator.update`, `SimRig.advance` and
`BalanceLoop.step`, and adds up per call the calling thread's CPU time
(time.thread_time) and wall time (time.perf_counter), with `method_timer.py`; each
wrapper costs about 2 us a call. Each process writes its sums on exit; this prints
them per call and per sample (in lockstep the controller steps once per sample). A
cProfile of the graph (`TWOWHEEL_PROFILE_DIR`) shows wall time only, which for a
publish on a loaded 2-core machine includes time the publisher spends descheduled
while the woken peer runs, and inflates small Python calls (`--quick`: 8 s).

DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 29).
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '29')

import perf_output  # noqa: E402 - bench/perf/perf_output.py, next to this script

PROCESSES = ('sim', 'balance_controller')

SITECUSTOMIZE = """
import atexit
import importlib
import os
import sys

import method_timer

_NAME = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ''
_TARGETS = {targets!r}
if _NAME in {names!r}:
    _SUMS = {{}}

    def _wrap(module, cls_name, method):
        cls = getattr(importlib.import_module(module), cls_name)
        method_timer.time_method(
            cls, method, _SUMS.setdefault(cls_name + '.' + method, method_timer.new_sums()))

    for _target in _TARGETS:
        _wrap(*_target)

    def _dump():
        with open(os.path.join({folder!r}, _NAME + '.txt'), 'w') as out:
            for key, (count, cpu_s, wall_s) in _SUMS.items():
                out.write('%s %d %r %r\\n' % (key, count, cpu_s, wall_s))

    atexit.register(_dump)
"""

TARGETS = (
    ('rclpy.publisher', 'Publisher', 'publish'),
    ('twowheel_ros.control.estimator', 'TiltEstimator', 'update'),
    ('twowheel_ros.sim.rig', 'SimRig', 'advance'),
    ('twowheel_ros.control.control_loop', 'BalanceLoop', 'step'),
)


def main(argv=None):
    """Run the graph with the wrappers and print the costs."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='wall seconds to run the graph (default 15)')
    perf_output.add_options(parser, '8 s of the graph')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 8.0, 15.0)
    figures = perf_output.Figures('bench_graph_parts', {'seconds': args.seconds})
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    print(f'bench_graph_parts: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    with tempfile.TemporaryDirectory() as folder:
        with open(os.path.join(folder, 'sitecustomize.py'), 'w') as out:
            out.write(SITECUSTOMIZE.format(names=set(PROCESSES), folder=folder,
                                           targets=TARGETS))
        env = dict(os.environ)
        # The sitecustomize imports method_timer from this script's folder.
        env['PYTHONPATH'] = os.pathsep.join(
            [folder, os.path.dirname(os.path.abspath(__file__))]
            + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
        proc = subprocess.Popen([bringup, '--sim', '--lockstep', '--scenario', 'step'],
                                env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(args.seconds)
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        results = {}
        for name in PROCESSES:
            path = os.path.join(folder, name + '.txt')
            if not os.path.exists(path):
                print(f'  {name}: no result (did it start?)')
                continue
            with open(path) as src:
                results[name] = {key: (int(count), float(cpu_s), float(wall_s))
                                 for key, count, cpu_s, wall_s in
                                 (line.split() for line in src if line.strip())}
        # Lockstep: one BalanceLoop.step per sample.
        samples = results.get('balance_controller', {}).get('BalanceLoop.step', (0,))[0]
        print(f"  {samples} samples (the controller's steps)")
        for name, parts in results.items():
            for key, (count, cpu_s, wall_s) in parts.items():
                if not count:
                    continue
                line = (f'  {name} {key}: {count} calls, CPU {1e3 * cpu_s / count:.3f} ms '
                        f'and wall {1e3 * wall_s / count:.3f} ms per call')
                if samples:
                    line += (f'; per sample CPU {1e3 * cpu_s / samples:.3f} ms, wall '
                             f'{1e3 * wall_s / samples:.3f} ms')
                    figures.add(f'{key} CPU per sample', 1e3 * cpu_s / samples, 'ms', name)
                print(line)
    figures.add('lockstep samples measured', samples, 'samples')
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
