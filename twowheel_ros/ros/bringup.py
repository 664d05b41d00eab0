"""
The `twowheel_bringup` command: start the node graph, as separate processes or composed.

The graph comes from `twowheel_ros.ros.graph` (the same description the launch files
read). Each node runs as its own process with
`--ros-args -r __node:=NAME [-r __ns:=NS] --params-file FILE ...`; its output
(stdout and stderr) is copied to ours with every line prefixed `[node_name] `.

Stopping: SIGINT or SIGTERM to bringup is forwarded (as SIGINT, what rclpy turns
into a clean shutdown) to every child's process group; a child still alive after
the grace period gets SIGKILL. Every child also gets SIGTERM from the kernel if
bringup itself dies (Linux parent-death signal), so no child is left orphaned.
If a child exits while the graph should be running, bringup stops the others and
exits with status 1.

`--composed` runs every node of the graph in this one process instead, under one
executor (`twowheel_ros.ros.composition`: the same node names, topics, parameters
and remaps as the separate processes); SIGINT or SIGTERM stops it the way it stops
a single node.

Parameter files: the variant's default (`config/robot.yaml` or `config/sim.yaml`)
first, then every `--params FILE` in order (later files override earlier ones);
`--no-default-params` leaves the default out.

`--realtime PRIORITY` runs the thread that spins the nodes (one per process, or the
one of the composed process) at SCHED_FIFO PRIORITY with the memory locked (where
the memlock limit allows), leaving the DDS threads started before it at their
ordinary policy, and bringup too when it only starts the node processes
(`infra/realtime.py`).
"""

import argparse
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

from twowheel_ros.ros import graph
from twowheel_ros.ros.infra import realtime

# Seconds a child gets to exit after SIGINT before SIGKILL.
DEFAULT_GRACE_S = 5.0
_PR_SET_PDEATHSIG = 1


def _set_parent_death_signal():
    """Ask the kernel to send SIGTERM to this (child) process when its parent dies."""
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except OSError:
        # Not Linux glibc: the process-group stop still applies on every clean path.
        pass


def resolve_command(spec):
    """
    Return the argv prefix that runs `spec`'s executable.

    Looks next to this command (a colcon install's lib/twowheel_ros/ or a venv's
    bin/), next to the Python interpreter, then on PATH; falls back to
    `python -m <module>`.
    """
    search = [os.path.dirname(os.path.abspath(sys.argv[0] or '.')),
              os.path.dirname(sys.executable)]
    for folder in search:
        candidate = os.path.join(folder, spec.executable)
        if os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return [candidate]
    found = shutil.which(spec.executable)
    if found:
        return [found]
    return [sys.executable, '-m', spec.module]


def build_commands(variant, params_files, namespace='', lockstep=None, scenario=None,
                   trajectory=True):
    """Return [(node_name, argv)] for the graph, in start order."""
    commands = []
    for spec in graph.nodes(variant, trajectory=trajectory):
        argv = resolve_command(spec) + graph.ros_args(
            spec, params_files, namespace=namespace, lockstep=lockstep, scenario=scenario)
        commands.append((spec.name, argv))
    return commands


class ProcessSet:
    """
    Children started together, their prefixed output, and their clean stop.

    `out` is a text stream for the prefixed lines (default: sys.stdout).
    """

    def __init__(self, commands, env=None, out=None, grace_s=DEFAULT_GRACE_S):
        """Prepare to run `commands`, a list of (name, argv); nothing starts yet."""
        if grace_s <= 0:
            raise ValueError(f'grace_s must be > 0 s, got {grace_s}')
        names = [name for name, _ in commands]
        if len(set(names)) != len(names):
            raise ValueError(f'process names must be unique, got {names}')
        self._commands = list(commands)
        self._env = dict(os.environ if env is None else env)
        self._out = out if out is not None else sys.stdout
        self._grace_s = grace_s
        self._lock = threading.Lock()
        self._procs = {}
        self._readers = []
        self.stopping = False

    def write(self, name, line):
        """Write one output line prefixed with the name it came from."""
        with self._lock:
            self._out.write(f'[{name}] {line.rstrip()}\n')
            self._out.flush()

    def start(self):
        """Start every child in its own process group, then the output readers."""
        for name, argv in self._commands:
            try:
                proc = subprocess.Popen(
                    argv, env=self._env, stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                    start_new_session=True, preexec_fn=_set_parent_death_signal)
            except OSError as err:
                self.write('bringup', f'cannot start {name} ({argv[0]}): {err}')
                self.stop()
                raise
            self._procs[name] = proc
        for name, proc in self._procs.items():
            reader = threading.Thread(target=self._copy_output, args=(name, proc.stdout),
                                      daemon=True)
            reader.start()
            self._readers.append(reader)

    def _copy_output(self, name, stream):
        for raw in iter(stream.readline, b''):
            self.write(name, raw.decode('utf-8', errors='replace'))
        stream.close()

    @property
    def pids(self):
        """Return {name: pid} of the started children."""
        return {name: proc.pid for name, proc in self._procs.items()}

    def exited(self):
        """Return {name: returncode} of the children that have exited."""
        return {name: proc.returncode for name, proc in self._procs.items()
                if proc.poll() is not None}

    def _signal_group(self, proc, signum):
        try:
            os.killpg(proc.pid, signum)
        except ProcessLookupError:
            pass

    def stop(self):
        """
        Stop every child: SIGINT to its group, SIGKILL after the grace period.

        Returns {name: returncode}.
        """
        self.stopping = True
        for proc in self._procs.values():
            if proc.poll() is None:
                self._signal_group(proc, signal.SIGINT)
        deadline = time.monotonic() + self._grace_s
        for name, proc in self._procs.items():
            remaining = max(0.0, deadline - time.monotonic())
            try:
                proc.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                self.write('bringup', f'{name} still running after {self._grace_s} s: SIGKILL')
                self._signal_group(proc, signal.SIGKILL)
                proc.wait()
            # A child may have left grandchildren in its group: they go too.
            self._signal_group(proc, signal.SIGKILL)
        for reader in self._readers:
            reader.join(timeout=1.0)
        return {name: proc.returncode for name, proc in self._procs.items()}


def run(commands, env=None, out=None, grace_s=DEFAULT_GRACE_S, poll_s=0.1):
    """
    Run `commands` until a signal or an unexpected child exit; return the exit status.

    0 when stopped by SIGINT/SIGTERM, 1 when a child died on its own.
    """
    children = ProcessSet(commands, env=env, out=out, grace_s=grace_s)
    requested = []

    def on_signal(signum, _frame):
        requested.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    try:
        children.start()
        children.write('bringup', 'started ' + ', '.join(
            f'{name} (pid {pid})' for name, pid in children.pids.items()))
        while not requested:
            died = children.exited()
            if died:
                for name, code in died.items():
                    children.write('bringup', f'{name} exited unexpectedly with status {code}')
                status = 1
                break
            time.sleep(poll_s)
        if requested:
            children.write('bringup', f'signal {signal.Signals(requested[0]).name}: stopping')
    finally:
        codes = children.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    children.write('bringup', 'stopped: ' + ', '.join(
        f'{name}={code}' for name, code in codes.items()))
    return status


def parse_args(argv=None):
    """Parse the bringup command line."""
    parser = argparse.ArgumentParser(
        prog='twowheel_bringup',
        description='Start the twowheel_ros node graph as separate processes (or, with '
                    '--composed, in this one process).')
    parser.add_argument('--sim', action='store_true',
                        help='run the simulator in place of the three hardware nodes')
    parser.add_argument('--params', action='append', default=[], metavar='FILE',
                        help='parameter file, applied after the default one (repeatable)')
    parser.add_argument('--no-default-params', action='store_true',
                        help='do not load config/robot.yaml or config/sim.yaml first')
    parser.add_argument('--namespace', default='', metavar='NS',
                        help='namespace for the whole robot, e.g. /robot1')
    parser.add_argument('--lockstep', action='store_true',
                        help='sim only: advance one control period per controller command')
    parser.add_argument('--scenario', default=None, metavar='NAME',
                        help='scenario for wheel_trajectory (step, staged, sine, ...), or a '
                             'reference file (.csv, .yaml); without it wheel_trajectory '
                             'does not run and the robot follows only your references '
                             '("" runs it with none)')
    parser.add_argument('--no-trajectory', action='store_true',
                        help='do not start wheel_trajectory')
    parser.add_argument('--composed', action='store_true',
                        help='run every node in this process under one executor')
    parser.add_argument('--realtime', type=int, default=None, metavar='PRIORITY',
                        help='run the executor thread of each node process at SCHED_FIFO '
                             'PRIORITY (1-99) with its memory locked; its DDS threads keep '
                             'their ordinary policy (needs CAP_SYS_NICE and an unlimited '
                             'memlock limit)')
    parser.add_argument('--grace', type=float, default=DEFAULT_GRACE_S, metavar='S',
                        help='seconds a child gets to stop before SIGKILL (default 5)')
    parser.add_argument('--print-commands', action='store_true',
                        help='print the command of every node and exit')
    args = parser.parse_args(argv)
    if args.lockstep and not args.sim:
        parser.error('--lockstep needs --sim (only the simulator can wait for commands)')
    for path in args.params:
        if not os.path.isfile(path):
            parser.error(f'--params {path}: no such file')
    try:
        args.namespace = graph.normalise_namespace(args.namespace)
    except ValueError as err:
        parser.error(str(err))
    if args.scenario is not None:
        ext = os.path.splitext(args.scenario)[1].lower()
        if ext in graph.REFERENCE_FILE_EXTENSIONS and not os.path.isfile(args.scenario):
            parser.error(f'--scenario {args.scenario}: no such reference file')
    if args.grace <= 0:
        parser.error(f'--grace must be > 0, got {args.grace}')
    if args.realtime is not None:
        try:
            realtime.parse_priority(args.realtime)
        except ValueError as err:
            parser.error(f'--realtime: {err}')
    return args


def main(argv=None):
    """Run `twowheel_bringup`."""
    args = parse_args(argv)
    variant = 'sim' if args.sim else 'robot'
    files = [] if args.no_default_params else [graph.default_params_file(variant)]
    files += [os.path.abspath(path) for path in args.params]
    for path in files:
        if not os.path.isfile(path):
            print(f'twowheel_bringup: parameter file {path} missing', file=sys.stderr)
            return 2
    lockstep = True if args.lockstep else None
    # wheel_trajectory runs only when a scenario is asked for: a user's references are
    # otherwise the only ones.
    args.trajectory = args.scenario is not None and not args.no_trajectory
    if args.realtime is not None:
        # Read by every node's main (node_main), composed or in its own process.
        os.environ[realtime.REALTIME_ENV] = str(args.realtime)
    if args.composed:
        return _run_composed(args, variant, files, lockstep)
    commands = build_commands(variant, files, namespace=args.namespace,
                              lockstep=lockstep, scenario=args.scenario,
                              trajectory=args.trajectory)
    if args.print_commands:
        for name, argv_ in commands:
            print(f'{name}: {" ".join(argv_)}')
        return 0
    env = dict(os.environ)
    # DDS stays on this machine unless the user chose otherwise.
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return run(commands, env=env, grace_s=args.grace)


def _run_composed(args, variant, files, lockstep):
    # Imported here: the separate-process path never loads rclpy in bringup itself.
    from twowheel_ros.ros import composition
    if args.print_commands:
        for spec in graph.nodes(variant, trajectory=args.trajectory):
            argv_ = graph.ros_args(spec, files, namespace=args.namespace,
                                   lockstep=lockstep, scenario=args.scenario)
            print(f'{spec.name} (composed, {spec.module}.{spec.node_class}): '
                  f'{" ".join(argv_)}')
        return 0
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return composition.run_composed(variant, files, namespace=args.namespace,
                                    lockstep=lockstep, scenario=args.scenario,
                                    trajectory=args.trajectory)


if __name__ == '__main__':
    sys.exit(main())
