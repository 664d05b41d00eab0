"""
A leaner single-threaded executor for the twowheel_ros nodes (rclpy 7, Jazzy).

Why: rclpy's SingleThreadedExecutor rebuilds its wait set in Python before every
wait (an ExitStack entry, a callback-group check and a handle per entity), wraps
every callback in a Task, and triggers its own guard condition twice per callback,
so that each callback is followed by one more full rebuild and a wait that returns
at once for that guard alone (doc/decisions/lean-executor.md).

`LeanExecutor` keeps SingleThreadedExecutor's behaviour for what our nodes use
(subscriptions, timers and services; shutdown by `rclpy.shutdown()` or a signal
raising ExternalShutdownException out of `spin`; callback exceptions propagate) and
runs every ready callback of one wait directly, in rclpy's order (timers, then
subscriptions, then services), with one wait set that is reused while the number of
entities stays the same, and the nodes' entity lists kept between waits until a node
creates or destroys an entity (rclpy's nodes call the executor's `wake()` then).
Anything else (a node with clients, guard conditions or waitables, such as QoS event
handlers, or pending tasks and coroutine callbacks) is handed to
SingleThreadedExecutor's own `spin_once`, so nothing is silently dropped.

Caution: Jazzy's rclpy has no public wait-set API, so this uses rclpy internals:
`rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet`, the executor's
`_guard`, `_sigint_gc`, `_tasks` and `_is_shutdown`, and `Subscription._callback_type`
(the same calls rclpy's executors make, checked against the pinned rclpy 7.1.6).
It is node_main.make_executor's default; TWOWHEEL_EXECUTOR=single selects rclpy's own.

Two more things for a graph of timer-driven nodes (doc/decisions/control-rate-and-cpu.md):
subscriptions marked polled (`polled_input.PolledInputs`) stay out of the wait set,
their node takes them at its tick; and after a wake every timer due by the time it is
reached runs, in the order the nodes were added, so that timers sharing a phase
(`align_timer_phases`, the composed graph) run in one wake-up, the drivers' before the
controller's.
"""

import inspect
import time

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.utilities import timeout_sec_to_nsec

from twowheel_ros.ros.infra.polled_input import callback_args
from twowheel_ros.ros.infra.polled_input import is_polled
from twowheel_ros.ros.infra.polled_input import take_message


class LeanExecutor(SingleThreadedExecutor):
    """SingleThreadedExecutor without the per-wait Python rebuild and guard round trip."""

    def __init__(self, *, context=None):
        """Create the executor in `context` (default: the global context)."""
        super().__init__(context=context)
        self._wait_set = None
        self._wait_set_size = None
        # The entity lists of the last wait, the nodes they came from and the wake
        # count they were read at: rebuilt when the node set changes or a node has
        # woken the executor since (rclpy's nodes call wake() whenever they create or
        # destroy an entity, from any thread).
        self._entities = None
        self._entities_key = None
        self._wakes = 0
        # The nodes in the order they were added (rclpy keeps them in a set).
        self._order = []
        # A loop_trace.LoopTrace when the wake-ups are recorded (bench only).
        self.trace = None

    def add_node(self, node):
        """Add a node, as SingleThreadedExecutor does; its callbacks run after earlier nodes'."""
        added = super().add_node(node)
        if node not in self._order:
            self._order.append(node)
        return added

    def remove_node(self, node):
        """Remove a node, as SingleThreadedExecutor does."""
        super().remove_node(node)
        if node in self._order:
            self._order.remove(node)

    def wake(self):
        """Wake the executor because a node made or destroyed an entity."""
        self._wakes += 1
        super().wake()

    def _collect(self, nodes):
        """Return (timers, subscriptions, services), or None if rclpy's path is needed."""
        timers = []
        subscriptions = []
        services = []
        rank = {node: index for index, node in enumerate(self._order)}
        for node in sorted(nodes, key=lambda node: rank.get(node, len(rank))):
            if (any(True for _ in node.clients) or any(True for _ in node.guards)
                    or any(True for _ in node.waitables)):
                return None
            timers.extend(node.timers)
            subscriptions.extend(sub for sub in node.subscriptions if not is_polled(sub))
            services.extend(node.services)
        return timers, subscriptions, services

    def spin_once(self, timeout_sec=None):
        """Wait (at most `timeout_sec`, None = forever) and run every ready callback."""
        nodes = self.get_nodes()
        key = (self._wakes, nodes)
        if self._entities is None or key != self._entities_key:
            self._entities = self._collect(nodes)
            self._entities_key = key
        if self._entities is None or self._tasks:
            self._entities = None
            return super().spin_once(timeout_sec)
        timers, subscriptions, services = self._entities
        guards = [gc for gc in (self._guard, self._sigint_gc) if gc is not None]
        size = (len(subscriptions), len(guards), len(timers), len(services))
        if self._wait_set is None or size != self._wait_set_size:
            with self._context.handle:
                self._wait_set = _rclpy.WaitSet(size[0], size[1], size[2], 0, size[3], 0,
                                                self._context.handle)
            self._wait_set_size = size
        wait_set = self._wait_set
        wait_set.clear_entities()
        try:
            for sub in subscriptions:
                wait_set.add_subscription(sub.handle)
            for gc in guards:
                wait_set.add_guard_condition(gc.handle)
            for tmr in timers:
                wait_set.add_timer(tmr.handle)
            for srv in services:
                wait_set.add_service(srv.handle)
        except (InvalidHandle, _rclpy.RCLError):
            # An entity was destroyed since the lists were read (a null handle is an
            # RCLError from rcl): rclpy's own path copes, and the lists are read again.
            self._entities = None
            return super().spin_once(timeout_sec)
        trace = self.trace
        if trace is not None:
            trace.before_wait()
        wait_set.wait(timeout_sec_to_nsec(timeout_sec))
        if trace is not None:
            trace.after_wait()
        if self._is_shutdown:
            return None
        if not self._context.ok():
            raise ExternalShutdownException()
        # Every timer due by the time it is reached, not only those the wait saw: a
        # timer a few microseconds behind the first one runs in this wake-up.
        for tmr in timers:
            self._run_timer(tmr)
        ready = wait_set.get_ready_entities('subscription')
        if ready:
            for sub in subscriptions:
                if sub.handle.pointer in ready:
                    self._run_subscription(sub)
        ready = wait_set.get_ready_entities('service')
        if ready:
            for srv in services:
                if srv.handle.pointer in ready:
                    self._run_service(srv)
        if trace is not None:
            trace.done()
        return None

    def _run(self, callback, *args):
        result = callback(*args)
        # Almost every callback returns None: skip inspect's checks for it.
        if result is not None and inspect.isawaitable(result):
            # A coroutine callback: the next spin_once hands it to rclpy's own path.
            self.create_task(result)
            return None
        return result

    def _run_timer(self, tmr):
        trace = self.trace
        try:
            with tmr.handle:
                if not tmr.handle.is_timer_ready():
                    return
                if trace is not None:
                    # When it fell due on its own schedule (negative: the time past it).
                    due_ns = time.perf_counter_ns() + tmr.handle.time_until_next_call()
                tmr.handle.call_timer()
        except InvalidHandle:
            return
        if trace is None:
            self._run(tmr.callback)
            return
        start_ns = time.perf_counter_ns()
        cpu0_ns = time.thread_time_ns()
        self._run(tmr.callback)
        trace.timer(tmr, due_ns, start_ns, time.perf_counter_ns(),
                    time.thread_time_ns() - cpu0_ns)

    def _run_subscription(self, sub):
        msg_info = take_message(sub)
        if msg_info is not None:
            self._run(sub.callback, *callback_args(sub, msg_info))

    def _run_service(self, srv):
        try:
            with srv.handle:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
        except InvalidHandle:
            return
        if header is None:
            return
        response = srv.callback(request, srv.srv_type.Response())
        if inspect.isawaitable(response):
            raise TypeError(f'service {srv.srv_name}: coroutine callbacks need '
                            'the SingleThreadedExecutor (TWOWHEEL_EXECUTOR=single)')
        srv.send_response(response, header)


def align_timer_phases(nodes):
    """
    Restart every timer of `nodes`, in order, so that timers of one period share a phase.

    Used when several nodes share one executor (the composed graph): their 200 Hz
    timers then fall due within microseconds of each other, in node order, and
    LeanExecutor runs them in one wake-up instead of one each.
    """
    for node in nodes:
        for tmr in node.timers:
            tmr.reset()
