"""
The one main() pattern of every twowheel_ros node (rclpy, Jazzy).

`run_node(node_factory)` initialises rclpy, builds the node, spins it and shuts
down cleanly on every path (`run_nodes(factories)` does the same for several nodes
under one executor, the composed graph): a normal return, Ctrl-C (SIGINT), SIGTERM (from a
launcher or `kill`), an external `rclpy.shutdown()`, or an exception in a
callback. On each path the node's `on_shutdown()` runs first (the hardware nodes
put the motors to 0 V there), then the node is destroyed and the context is shut
down. rclpy's own signal handlers are installed for both SIGINT and SIGTERM: they
shut the context down and wake the executor, which then raises
`ExternalShutdownException` out of spin, so a node with no timer still stops. A
signal that lands while the executor (or a callback, or the constructor) is
already inside rcl makes rclpy raise RCLError('context is not valid') instead:
that is treated as the same clean stop (exit 0), never as a failure.

The executor is chosen by the `executor` argument or, if that is None, by the
environment variable `TWOWHEEL_EXECUTOR`: `lean` (default,
`lean_executor.LeanExecutor`: SingleThreadedExecutor's behaviour on our nodes with
far less Python per wait; it relies on rclpy internals, see its module), `single`
(`SingleThreadedExecutor`, the fallback if `lean` ever misbehaves), `multi`
(`MultiThreadedExecutor`) or `events` (`rclpy.experimental.EventsExecutor`, lower
CPU per callback on a working build). Caution, measured here: with the pip rclpy
7.1.6 of this venv the EventsExecutor fires a 10 ms timer once and then stalls, and
does not stop on SIGINT/SIGTERM, so `events` is not usable in this environment.

Once the nodes are built, everything allocated so far (rclpy, numpy, the nodes and
their tables) is moved out of the garbage collector's reach (`gc.freeze()`): a full
collection over it stalls the loop for many control periods
(`bench/perf/bench_gc_pause.py`).

`TWOWHEEL_PROFILE_DIR=<folder>` profiles the spin of every node with cProfile and
writes `<folder>/<node name>.prof` on exit (bench and diagnosis only).
`TWOWHEEL_REALTIME=<priority>` puts the spinning thread alone at SCHED_FIFO and
locks the memory once the nodes are built (`realtime.py`; `twowheel_bringup
--realtime`).
`TWOWHEEL_LOOP_TRACE=<folder>` records every wake-up of the LeanExecutor
(`loop_trace.LoopTrace`) and writes `<folder>/<node name>.trace.json` on exit.
"""

import gc
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.executors import MultiThreadedExecutor
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from twowheel_ros.ros.infra.lean_executor import align_timer_phases
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.loop_trace import LoopTrace
from twowheel_ros.ros.infra.loop_trace import trace_folder
from twowheel_ros.ros.infra.realtime import make_realtime
from twowheel_ros.ros.infra.realtime import priority_from_env
from twowheel_ros.ros.infra.realtime import REALTIME_ENV

EXECUTOR_ENV = 'TWOWHEEL_EXECUTOR'
# A folder: each node writes a cProfile of its spin there, <node name>.prof.
PROFILE_ENV = 'TWOWHEEL_PROFILE_DIR'
EXECUTOR_NAMES = ('single', 'lean', 'multi', 'events')
DEFAULT_EXECUTOR = 'lean'


def make_executor(name=None, context=None):
    """
    Return a new executor by name (`single`, `lean`, `multi`, `events`).

    None reads the `TWOWHEEL_EXECUTOR` environment variable (default `lean`).
    Raises ValueError naming the bad value.
    """
    if name is None:
        name = os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR) or DEFAULT_EXECUTOR
    name = name.strip().lower()
    if name == 'single':
        return SingleThreadedExecutor(context=context)
    if name == 'lean':
        return LeanExecutor(context=context)
    if name == 'multi':
        return MultiThreadedExecutor(context=context)
    if name == 'events':
        # Imported here: it is experimental and only needed when asked for.
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(
        f'executor {name!r} (from the argument or {EXECUTOR_ENV}) is not one of '
        f'{", ".join(EXECUTOR_NAMES)}')


def _call_on_shutdown(node):
    """Run the node's on_shutdown() once; log, never raise, if it fails."""
    hook = getattr(node, 'on_shutdown', None)
    if hook is None:
        return
    try:
        hook()
    except Exception as exc:  # noqa: B902 - shutdown must go on whatever the hook did
        node.get_logger().error(f'on_shutdown failed: {exc!r}')


def run_node(node_factory, args=None, executor=None):
    """
    Create the node with `node_factory()`, spin it, and shut down cleanly.

    Return the process exit code: 0 after a normal stop (including SIGINT and
    SIGTERM), 1 if the node could not be built or a callback raised, 2 if rclpy
    refused the command line (a bad --ros-args or parameter file).
    """
    return run_nodes([node_factory], args=args, executor=executor)


def run_nodes(node_factories, args=None, executor=None, profile_name=None):
    """
    Create every node (in order), spin them all under one executor, shut down cleanly.

    The composed form of `run_node` (the ROS 2 component pattern: separate nodes, one
    process, one executor); the exit codes are run_node's. If a node cannot be built,
    the ones built before it are shut down (on_shutdown, destroy) before returning 1.
    `profile_name` names the profile file (default: the first node's name).
    """
    try:
        # Checked before anything is built: a bad value stops the start, not the spin.
        priority = priority_from_env()
    except ValueError as exc:
        sys.stderr.write(f'cannot start: {REALTIME_ENV}: {exc}\n')
        return 2
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.ALL)
    except Exception as exc:  # noqa: B902 - rclpy raises RCLError for a bad command line
        sys.stderr.write(f'cannot start: {exc}\n')
        return 2
    nodes = []
    built = False
    code = 0
    try:
        for factory in node_factories:
            nodes.append(factory())
        built = True
        spinner = make_executor(executor)
        for node in nodes:
            spinner.add_node(node)
        if len(nodes) > 1:
            # The nodes' timers of one rate then run in one wake-up, drivers first.
            align_timer_phases(nodes)
        # Everything built so far lives as long as the process: a full collection
        # that walked it would stall the loop (doc/decisions/control-rate-and-cpu.md).
        gc.freeze()
        if priority is not None:
            # This thread only: the DDS threads started with the nodes keep their policy.
            for reason in make_realtime(priority):
                nodes[0].get_logger().warning(f'real-time setting refused: {reason}')
        _spin(spinner, profile_name or nodes[0].get_name())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: B902 - report any failure, then still stop safely
        if _stopped_by_signal(exc):
            pass
        else:
            code = 1
            # A constructor's failure has no node of its own to log it.
            _report(nodes[-1] if built else None, exc)
    finally:
        # The last built first: the controller stops commanding before the drivers stop.
        for node in reversed(nodes):
            _call_on_shutdown(node)
            try:
                node.destroy_node()
            except Exception:  # noqa: B902 - the context may already be gone
                pass
        rclpy.try_shutdown()
    return code


def _spin(spinner, name):
    """Spin; traced or under cProfile when TWOWHEEL_LOOP_TRACE or _PROFILE_DIR names a folder."""
    traces = trace_folder()
    if traces and isinstance(spinner, LeanExecutor):
        spinner.trace = LoopTrace()
        spinner.trace.start()
        try:
            spinner.spin()
        finally:
            spinner.trace.stop()
            spinner.trace.write(os.path.join(traces, f'{name}.trace.json'))
        return
    folder = os.environ.get(PROFILE_ENV)
    if not folder:
        spinner.spin()
        return
    import cProfile
    profile = cProfile.Profile()
    try:
        profile.runcall(spinner.spin)
    finally:
        profile.dump_stats(os.path.join(folder, f'{name}.prof'))


def _stopped_by_signal(exc):
    """
    Return True if `exc` is the shutdown itself, not a failure.

    rclpy's SIGINT/SIGTERM handler shuts the context down from its own thread; an
    executor (or a node constructor, or a callback publishing) that is past its
    `context.ok()` check then meets the invalid context in rcl and raises an
    RCLError or InvalidHandle (both RuntimeError: 'context is not valid', ...)
    instead of ExternalShutdownException. Once the context is shut down, such an
    error is that race, not a fault of the node.
    """
    return isinstance(exc, RuntimeError) and not rclpy.ok()


def _report(node, exc):
    if node is not None:
        node.get_logger().fatal(f'stopping after an error: {exc!r}')
    else:
        # No node, so no node logger: this is the CLI's own error output.
        sys.stderr.write(f'{type(exc).__name__}: {exc}\n')
