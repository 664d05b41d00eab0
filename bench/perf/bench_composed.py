"""
Benchmark: the lockstep sim graph with its three nodes composed in one process.

    .venv/bin/python bench/perf/bench_composed.py [--seconds S] [--parts] [--quick]
                                             [--json FILE]

A diagnosis, not a way the package runs: `twowheel_bringup --sim
--lockstep` starts sim, balance_controller and wheel_trajectory as three
processes. Here the same node classes, with the same parameters (config/sim.yaml,
lockstep:=true, scenario:=step), are created in this one process and spun by one
LeanExecutor, so that every message of the lockstep round trip is delivered inside
the process (Fast DDS intra-process delivery) instead of through shared memory to
another process. It prints the lockstep real-time factor (simulated s per wall s,
from the sim's own clock, after 4 s of start-up) and the process CPU time per
control sample, to compare with `bench/perf/bench_graph.py --parts lockstep`.

With `--parts` it also times (time.thread_time per call, about 2 us of overhead
each) the main parts of one sample: the two TiltEstimator updates, the rig's
physics, BalanceLoop.step, every publish, and every message take with its callback
(`--quick`: a 6 s window).

DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 30).
"""

import argparse
import os
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '30')

import method_timer  # noqa: E402 - bench/perf/method_timer.py, next to this script
import perf_output  # noqa: E402
import rclpy  # noqa: E402 - the DDS environment must be set before rclpy loads
import rclpy.publisher  # noqa: E402

from twowheel_ros.control import control_loop  # noqa: E402
from twowheel_ros.control import estimator  # noqa: E402
from twowheel_ros.ros import graph  # noqa: E402
from twowheel_ros.ros.balance_controller_node import BalanceControllerNode  # noqa: E402
from twowheel_ros.ros.infra import lean_executor  # noqa: E402
from twowheel_ros.ros.sim_node import SimNode  # noqa: E402
from twowheel_ros.ros.wheel_trajectory_node import WheelTrajectoryNode  # noqa: E402
from twowheel_ros.sim import rig as sim_rig  # noqa: E402

PARTS = (
    (estimator.TiltEstimator, 'update', 'TiltEstimator.update (sim + controller)'),
    (sim_rig.SimRig, 'advance', 'SimRig.advance (5 physics steps)'),
    (control_loop.BalanceLoop, 'step', 'BalanceLoop.step (its estimator included)'),
    (rclpy.publisher.Publisher, 'publish', 'Publisher.publish (all)'),
    (lean_executor.LeanExecutor, '_run_subscription', 'take + callback (all, nested)'),
)


def main(argv=None):
    """Run the composed graph and print its factor and CPU per sample."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=None,
                        help='measurement window (wall s, default 12) after 4 s of start-up')
    parser.add_argument('--parts', action='store_true', help='also time the main parts')
    perf_output.add_options(parser, 'a 6 s window')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 6.0, 12.0)
    figures = perf_output.Figures('bench_composed', {'seconds': args.seconds,
                                                     'parts': args.parts})
    print(f'bench_composed: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    sums = {}
    originals = []
    if args.parts:
        for cls, name, label in PARTS:
            sums[label] = method_timer.new_sums()
            originals.append((cls, name, method_timer.time_method(cls, name, sums[label])))
    rclpy.init(args=['--ros-args', '--params-file', graph.default_params_file('sim'),
                     '-p', 'lockstep:=true', '-p', 'scenario:=step'])
    nodes = []
    try:
        nodes = [SimNode(), BalanceControllerNode(), WheelTrajectoryNode()]
        sim = nodes[0]
        spinner = lean_executor.LeanExecutor()
        for node in nodes:
            spinner.add_node(node)
        start = time.monotonic()
        while time.monotonic() - start < 4.0:
            spinner.spin_once(0.05)
        for value in sums.values():
            value[:] = method_timer.new_sums()
        wall0, sim0, steps0, cpu0 = time.perf_counter(), sim.rig.t_s, sim.steps, \
            time.process_time()
        while time.perf_counter() - wall0 < args.seconds:
            spinner.spin_once(0.05)
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        steps = sim.steps - steps0
        print(f'composed lockstep graph (sim + balance_controller + wheel_trajectory in '
              f'one process, lean): {(sim.rig.t_s - sim0) / wall:.2f}x real time over '
              f'{steps} samples; process CPU per sample {1e3 * cpu / max(steps, 1):.3f} ms')
        figures.add('composed lockstep graph real-time factor', (sim.rig.t_s - sim0) / wall,
                    'x')
        figures.add('process CPU per sample', 1e3 * cpu / max(steps, 1), 'ms')
        for label, (count, cpu_s, _wall_s) in sums.items():
            print(f'  {label}: {count / max(steps, 1):.2f} calls and '
                  f'{1e3 * cpu_s / max(steps, 1):.3f} ms CPU per sample')
            figures.add(f'{label} CPU per sample', 1e3 * cpu_s / max(steps, 1), 'ms')
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        for cls, name, original in originals:
            setattr(cls, name, original)
    figures.write(args.json)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
