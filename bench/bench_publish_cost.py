"""
Benchmark: what rclpy's publish costs the sim and balance_controller per lockstep sample.

    .venv/bin/python bench/bench_publish_cost.py [--seconds S]

Runs the lockstep sim graph (`twowheel_bringup --sim --lockstep --scenario step`)
for S wall seconds with a `sitecustomize` (written to a temporary folder put first
on PYTHONPATH) that wraps `rclpy.publisher.Publisher.publish` in the sim and
balance_controller processes and adds up, per call, the calling thread's CPU time
(time.thread_time) and wall time (time.perf_counter). Each process writes its sums
on exit; this prints them per call and per sample. A cProfile of the graph
(`TWOWHEEL_PROFILE_DIR`) shows publish wall time only, which on a loaded 2-core
machine includes time the publisher spends descheduled while the woken peer runs.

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

PROCESSES = ('sim', 'balance_controller')

SITECUSTOMIZE = """
import atexit
import os
import sys
import time

_NAME = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ''
if _NAME in {names!r}:
    import rclpy.publisher

    _SUMS = [0, 0.0, 0.0]
    _publish = rclpy.publisher.Publisher.publish

    def _timed_publish(self, msg):
        cpu0 = time.thread_time()
        wall0 = time.perf_counter()
        try:
            return _publish(self, msg)
        finally:
            _SUMS[0] += 1
            _SUMS[1] += time.thread_time() - cpu0
            _SUMS[2] += time.perf_counter() - wall0

    rclpy.publisher.Publisher.publish = _timed_publish

    def _dump():
        with open(os.path.join({folder!r}, _NAME + '.txt'), 'w') as out:
            out.write('%d %r %r\\n' % tuple(_SUMS))

    atexit.register(_dump)
"""


def main(argv=None):
    """Run the graph with the publish wrapper and print the costs."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=15.0,
                        help='wall seconds to run the graph (default 15)')
    args = parser.parse_args(argv)
    bringup = os.path.join(os.path.dirname(sys.executable), 'twowheel_bringup')
    print(f'bench_publish_cost: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    with tempfile.TemporaryDirectory() as folder:
        with open(os.path.join(folder, 'sitecustomize.py'), 'w') as out:
            out.write(SITECUSTOMIZE.format(names=set(PROCESSES), folder=folder))
        env = dict(os.environ)
        env['PYTHONPATH'] = os.pathsep.join(
            [folder] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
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
                count, cpu_s, wall_s = src.read().split()
            results[name] = (int(count), float(cpu_s), float(wall_s))
        # One wheel_cmd per sample (payload/target besides only on a change, <= 10 Hz).
        samples = results.get('balance_controller', (0, 0.0, 0.0))[0]
        for name, (count, cpu_s, wall_s) in results.items():
            per = max(count, 1)
            line = (f'  {name}: {count} publishes, CPU {1e3 * cpu_s / per:.3f} ms and wall '
                    f'{1e3 * wall_s / per:.3f} ms per publish')
            if samples:
                line += (f'; per sample (~{samples} samples, one wheel_cmd each) '
                         f'CPU {1e3 * cpu_s / samples:.3f} ms, wall {1e3 * wall_s / samples:.3f} ms')
            print(line)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
