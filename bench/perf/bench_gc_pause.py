"""
Benchmark: the pause of a full garbage collection in the composed robot graph.

    .venv/bin/python bench/perf/bench_gc_pause.py [--quick] [--json FILE]

Builds the composed robot graph's nodes in this process (the hardware nodes on their
in-process emulators, as `twowheel_bringup --composed` builds them, not spun), then
times `gc.collect()` (a full collection, which Python runs now and then by itself)
with everything start-up made still tracked, and again after `gc.freeze()`, which
`node_main.run_nodes` calls once the nodes are built. Reports the tracked objects
and both pauses (best of 3; `--quick` is the same, it takes a few seconds). DDS
stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 73).
"""

import argparse
import gc
import os
import tempfile
import time

import graph_process  # bench/perf/graph_process.py, next to this script
import perf_output  # bench/perf/perf_output.py, next to this script

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '73')

import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads

from twowheel_ros.ros import composition  # noqa: E402
from twowheel_ros.ros import graph  # noqa: E402


def _pause_ms():
    best = None
    for _ in range(3):
        start = time.perf_counter()
        gc.collect()
        pause = time.perf_counter() - start
        best = pause if best is None else min(best, pause)
    return 1e3 * best


def main(argv=None):
    """Build the nodes, time the collections, print and write the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    perf_output.add_options(parser, 'the same (a few seconds)')
    args = parser.parse_args(argv)
    figures = perf_output.Figures('bench_gc_pause', {})
    rclpy.init(args=[])
    nodes = []
    try:
        with tempfile.TemporaryDirectory() as folder:
            params = os.path.join(folder, 'emulators.yaml')
            with open(params, 'w') as out:
                out.write(graph_process.EMULATOR_PARAMS)
            files = [graph.default_params_file('robot'), params]
            for _, factory in composition.node_factories('robot', files, trajectory=False):
                nodes.append(factory())
        tracked = len(gc.get_objects())
        before_ms = _pause_ms()
        gc.freeze()
        after_ms = _pause_ms()
        gc.unfreeze()
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    print(f'load average {os.getloadavg()[0]:.2f}; {tracked} objects tracked after start-up; '
          f'full collection {before_ms:.1f} ms, after gc.freeze() {1e3 * after_ms:.1f} us')
    figures.add('objects tracked after start-up', tracked, 'objects')
    figures.add('full collection after start-up', before_ms, 'ms')
    figures.add('full collection after gc.freeze()', 1e3 * after_ms, 'us')
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
