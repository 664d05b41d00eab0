"""
The fault matrix: `make faults` (`python -m twowheel_ros.ros.fault_matrix`).

    python -m twowheel_ros.ros.fault_matrix [--out DIR] [--fast] [--only WORD]

Runs every row (`twowheel_ros.faults.catalogue` on the simulated rig, and the graph
rows of `twowheel_ros.ros.faults`: bad input, services, parameters, processes,
disturbances)
and writes DIR/faults.json and DIR/faults.md (default report/faults). `--fast` runs
the subset `make test` checks; `--only` the rows whose fault text holds WORD. The
exit status is 0 when the matrix was written, whatever the rows show: failing rows
are results, each with what was observed.
"""

import argparse
import os
import subprocess
import sys
import time

import rclpy

from twowheel_ros.faults.catalogue import RIG_ROWS
from twowheel_ros.faults.report import write_report
from twowheel_ros.ros import graph
from twowheel_ros.ros.faults.bad_input import bad_input_rows
from twowheel_ros.ros.faults.disturbance_rows import disturbance_rows
from twowheel_ros.ros.faults.parameter_rows import run_parameter_row
from twowheel_ros.ros.faults.process_rows import process_rows
from twowheel_ros.ros.faults.rig_rows import run_rig_row
from twowheel_ros.ros.faults.service_rows import service_rows

# The graph rows of the fast subset (the rig rows mark theirs in the catalogue).
FAST_ROWS = ('cmd_vel: NaN/inf/huge speeds (hypothesis)', 'wheel_trajectory: 100 000 points',
             'parameters of balance_controller', 'parameters of sim', 'controller frozen',
             'services: enable, estop', 'DDS loss 10 %')


def all_rows(fast=False):
    """Return every row as (name, runner); with `fast`, the `make test` subset."""
    rows = [(row.fault, (lambda r=row: run_rig_row(r)), row.fast) for row in RIG_ROWS]
    graph_rows = list(bad_input_rows()) + list(service_rows())
    graph_rows += [(f'parameters of {node}', (lambda n=node: run_parameter_row(n)))
                   for node in ('balance_controller', 'sim')]
    graph_rows += list(process_rows()) + list(disturbance_rows())
    rows += [(name, runner, name in FAST_ROWS) for name, runner in graph_rows]
    return [(name, runner) for name, runner, in_fast in rows if in_fast or not fast]


def init_ros(domain_id=None):
    """Initialise rclpy with the sim graph's parameters and no console log output."""
    rclpy.init(args=['--ros-args', '--params-file', graph.default_params_file('sim'),
                     '--disable-stdout-logs'], domain_id=domain_id)


def run_rows(rows, progress=None):
    """Run `rows` ((fault, runner) pairs) in order; return their result dicts."""
    results = []
    for name, runner in rows:
        wall0 = time.monotonic()
        try:
            row = runner()
        except Exception as exc:  # noqa: B902 - one broken row must not lose the others
            row = {'group': '', 'fault': name, 'expected': '', 'passed': False,
                   'observed': f'the row raised {type(exc).__name__}: {exc}',
                   'detect_s': None, 'safe_stop_s': None}
        results.append(row)
        if progress is not None:
            progress(row, time.monotonic() - wall0)
    return results


def _commit():
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                             text=True, check=False, timeout=10,
                             cwd=os.path.dirname(os.path.abspath(__file__)))
    except (OSError, subprocess.SubprocessError):
        return ''
    return out.stdout.strip() if out.returncode == 0 else ''


def main(argv=None):
    """Run the matrix and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=os.path.join('report', 'faults'),
                        help='output directory (default report/faults)')
    parser.add_argument('--fast', action='store_true', help='only the make test subset')
    parser.add_argument('--only', default='', help='only rows whose fault text holds this')
    args = parser.parse_args(argv)
    rows = [(name, runner) for name, runner in all_rows(args.fast)
            if args.only.lower() in name.lower()]

    def progress(row, wall_s):
        sys.stdout.write(f'{"pass" if row["passed"] else "FAIL"}  {row["fault"]} '
                         f'({wall_s:.0f} s)\n    {row["observed"]}\n')
        sys.stdout.flush()

    # DDS stays on this machine, on a domain of its own unless one is set; the row
    # processes inherit both.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 90 + 1))
    init_ros()
    try:
        results = run_rows(rows, progress)
    finally:
        rclpy.try_shutdown()
    command = 'make faults' if not (args.fast or args.only) else ' '.join(
        ['python -m twowheel_ros.ros.fault_matrix'] + list(argv or sys.argv[1:]))
    json_path, md_path = write_report(results, args.out, command, _commit())
    passed = sum(1 for row in results if row['passed'])
    sys.stdout.write(f'{passed} of {len(results)} rows pass; wrote {json_path} and '
                     f'{md_path}\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
