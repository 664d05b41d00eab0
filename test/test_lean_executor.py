"""
LeanExecutor and GraphNode: same behaviour as rclpy's SingleThreadedExecutor, less work.

LeanExecutor must run subscriptions, timers and services (parameter services too),
propagate a callback's exception, stop with ExternalShutdownException when the
context shuts down, and hand nodes it does not handle (QoS event handlers) to
rclpy's own path. Polled inputs are left to their node's tick (and served on arrival
by rclpy's executor); timers run in the order their nodes were added, and a timer
that falls due while another one runs is run in the same wake-up. GraphNode must add
no QoS event waitables unless asked to, and `heard` must follow the matched
subscriptions.
"""

import threading
import time

import pytest
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.graph_node import QOS_EVENTS_ENV
from twowheel_ros.ros.infra.lean_executor import align_timer_phases
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.node_main import make_executor
from twowheel_ros.ros.infra.polled_input import is_polled
from twowheel_ros.ros.infra.polled_input import PolledInputs
from twowheel_ros.ros.infra.qos import RELIABLE_QOS


def _spin_until(executor, predicate, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not predicate():
        executor.spin_once(timeout_sec=0.05)
    return predicate()


class _Echo(GraphNode):
    """Subscription, timer, service and a parameter: what the twowheel_ros nodes use."""

    def __init__(self, context):
        super().__init__('lean_echo', context=context)
        self.received = []
        self.ticks = 0
        self.triggered = 0
        self.declare_parameter('gain', 1.0)
        self.pub = self.create_publisher(Float64, 'lean_in', RELIABLE_QOS)
        self.create_subscription(Float64, 'lean_in', self._on_msg, RELIABLE_QOS)
        self.create_timer(0.01, self._on_timer)
        self.create_service(Trigger, '~/poke', self._on_poke)

    def _on_msg(self, msg):
        self.received.append(msg.data)
        if msg.data < 0.0:
            raise RuntimeError('negative value')

    def _on_timer(self):
        self.ticks += 1

    def _on_poke(self, request, response):
        self.triggered += 1
        response.success = True
        response.message = 'poked'
        return response


@pytest.fixture
def lean_echo(ros_context):
    """Return a factory of (an _Echo node, a LeanExecutor with it); both shut down after."""
    made = []

    def make():
        node = _Echo(ros_context)
        executor = LeanExecutor(context=ros_context)
        executor.add_node(node)
        made.append((node, executor))
        return node, executor

    yield make
    for node, executor in made:
        executor.shutdown()
        node.destroy_node()


def test_graph_node_has_no_qos_event_waitables(ros_context, monkeypatch):
    monkeypatch.delenv(QOS_EVENTS_ENV, raising=False)
    node = _Echo(ros_context)
    try:
        assert list(node.waitables) == []
    finally:
        node.destroy_node()
    monkeypatch.setenv(QOS_EVENTS_ENV, '1')
    node = _Echo(ros_context)
    try:
        # rclpy's defaults: incompatible QoS and type for each publisher and subscription.
        assert len(list(node.waitables)) >= 4
    finally:
        node.destroy_node()


def test_make_executor_knows_lean(ros_context):
    executor = make_executor('lean', context=ros_context)
    try:
        assert isinstance(executor, LeanExecutor)
    finally:
        executor.shutdown()


def test_lean_runs_subscriptions_timers_and_services(ros_context):
    node = _Echo(ros_context)
    client_node = rclpy.create_node('lean_client', context=ros_context)
    executor = LeanExecutor(context=ros_context)
    executor.add_node(node)
    helper = SingleThreadedExecutor(context=ros_context)
    helper.add_node(client_node)
    try:
        assert _spin_until(executor, lambda: heard(node.pub))
        for value in (1.0, 2.0, 3.0):
            node.pub.publish(Float64(data=value))
        assert _spin_until(executor, lambda: len(node.received) == 3)
        assert node.received == [1.0, 2.0, 3.0]
        assert _spin_until(executor, lambda: node.ticks >= 3)

        # A service and the parameter service, called from another executor's thread.
        poke = client_node.create_client(Trigger, '/lean_echo/poke')
        set_params = client_node.create_client(SetParameters, '/lean_echo/set_parameters')
        results = {}

        def call():
            assert poke.wait_for_service(timeout_sec=10.0)
            future = poke.call_async(Trigger.Request())
            helper.spin_until_future_complete(future, timeout_sec=10.0)
            results['poke'] = future.result()
            assert set_params.wait_for_service(timeout_sec=10.0)
            request = SetParameters.Request()
            request.parameters = [Parameter('gain', value=2.5).to_parameter_msg()]
            future = set_params.call_async(request)
            helper.spin_until_future_complete(future, timeout_sec=10.0)
            results['set'] = future.result()

        thread = threading.Thread(target=call)
        thread.start()
        assert _spin_until(executor, lambda: not thread.is_alive(), 20.0)
        thread.join()
        assert results['poke'].success and results['poke'].message == 'poked'
        assert node.triggered == 1
        assert results['set'].results[0].successful
        assert node.get_parameter('gain').value == 2.5
    finally:
        executor.shutdown()
        helper.shutdown()
        client_node.destroy_node()
        node.destroy_node()


def test_lean_propagates_callback_exceptions(lean_echo):
    node, executor = lean_echo()
    assert _spin_until(executor, lambda: heard(node.pub))
    node.pub.publish(Float64(data=-1.0))
    raised = None
    end = time.monotonic() + 10.0
    while raised is None and time.monotonic() < end:
        try:
            executor.spin_once(timeout_sec=0.05)
        except RuntimeError as exc:
            raised = exc
    assert raised is not None and 'negative value' in str(raised)


def test_lean_falls_back_for_qos_event_handlers(lean_echo, monkeypatch):
    monkeypatch.setenv(QOS_EVENTS_ENV, '1')
    node, executor = lean_echo()
    assert list(node.waitables)
    assert _spin_until(executor, lambda: heard(node.pub))
    node.pub.publish(Float64(data=4.0))
    assert _spin_until(executor, lambda: node.received == [4.0])


def test_lean_spin_stops_on_context_shutdown(ros_context, lean_echo):
    node, executor = lean_echo()
    outcome = {}

    def spin():
        try:
            executor.spin()
            outcome['end'] = 'returned'
        except ExternalShutdownException:
            outcome['end'] = 'external shutdown'

    thread = threading.Thread(target=spin)
    thread.start()
    time.sleep(0.3)
    ros_context.shutdown()
    thread.join(timeout=5.0)
    assert not thread.is_alive()
    assert outcome.get('end') in ('returned', 'external shutdown')
    assert node.ticks > 0


def test_lean_serves_entities_made_and_destroyed_while_spinning(lean_echo):
    node, executor = lean_echo()
    assert _spin_until(executor, lambda: heard(node.pub))
    late = []
    # Made after the executor has its entity lists: it must be waited on from now on.
    sub = node.create_subscription(Float64, 'lean_late', late.append, RELIABLE_QOS)
    pub = node.create_publisher(Float64, 'lean_late', RELIABLE_QOS)
    assert _spin_until(executor, lambda: heard(pub))
    pub.publish(Float64(data=7.0))
    assert _spin_until(executor, lambda: [m.data for m in late] == [7.0])
    node.destroy_subscription(sub)
    ticks = node.ticks
    assert _spin_until(executor, lambda: node.ticks >= ticks + 3)
    pub.publish(Float64(data=8.0))
    node.pub.publish(Float64(data=9.0))
    assert _spin_until(executor, lambda: 9.0 in node.received)
    assert [m.data for m in late] == [7.0]


def test_lean_survives_an_entity_destroyed_by_a_callback(lean_echo):
    node, executor = lean_echo()
    doomed = node.create_subscription(Float64, 'lean_doomed', lambda msg: None, RELIABLE_QOS)
    assert _spin_until(executor, lambda: node.ticks >= 2)
    fired = []

    def destroy_once():
        if not fired:
            fired.append(node.destroy_subscription(doomed))
    node.create_timer(0.001, destroy_once)
    ticks = node.ticks
    # The next waits must not hand the destroyed subscription to rcl.
    assert _spin_until(executor, lambda: fired and node.ticks >= ticks + 5)
    assert fired == [True]


def _until_heard(node, pub, executor, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not heard(pub):
        executor.spin_once(timeout_sec=0.05)
    return heard(pub)


def test_polled_input_is_taken_at_the_tick_not_on_arrival(ros_context):
    node = GraphNode('lean_polled', context=ros_context)
    got = []
    inputs = PolledInputs(node)
    sub = inputs.subscribe(Float64, 'lean_polled_in', lambda msg: got.append(msg.data),
                           RELIABLE_QOS)
    plain = node.create_subscription(Float64, 'lean_plain_in', lambda msg: None,
                                     RELIABLE_QOS)
    pub = node.create_publisher(Float64, 'lean_polled_in', RELIABLE_QOS)
    executor = LeanExecutor(context=ros_context)
    executor.add_node(node)
    try:
        assert is_polled(sub) and not is_polled(plain)
        assert _until_heard(node, pub, executor)
        for value in (1.0, 2.0, 3.0):
            pub.publish(Float64(data=value))
        for _ in range(10):
            executor.spin_once(timeout_sec=0.02)
        # The executor never takes a polled input: it waits for the node's take().
        assert got == []
        end = time.monotonic() + 10.0
        while len(got) < 3 and time.monotonic() < end:
            inputs.take()
            time.sleep(0.01)
        assert got == [1.0, 2.0, 3.0]
        assert inputs.take() == 0
    finally:
        executor.shutdown()
        node.destroy_node()


def test_polled_input_is_served_on_arrival_by_rclpy_executor(ros_context):
    node = GraphNode('lean_polled_single', context=ros_context)
    got = []
    inputs = PolledInputs(node)
    inputs.subscribe(Float64, 'lean_polled_single_in', lambda msg: got.append(msg.data),
                     RELIABLE_QOS)
    pub = node.create_publisher(Float64, 'lean_polled_single_in', RELIABLE_QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        assert _until_heard(node, pub, executor)
        pub.publish(Float64(data=5.0))
        assert _spin_until(executor, lambda: got == [5.0])
    finally:
        executor.shutdown()
        node.destroy_node()


def test_timers_run_in_node_order_and_late_ones_in_the_same_wake(ros_context):
    period_s = 0.05
    runs = []
    nodes = [GraphNode(f'lean_order_{i}', context=ros_context) for i in range(4)]
    timers = []
    for i, node in enumerate(nodes):
        def tick(i=i):
            runs.append(i)
            if i == 0:
                # Until every other timer is due: they must run in this wake-up too.
                end = time.monotonic() + 5.0
                while (time.monotonic() < end
                       and any(t.time_until_next_call() > 0 for t in timers[1:])):
                    time.sleep(0.0005)
        timers.append(node.create_timer(period_s, tick))
    executor = LeanExecutor(context=ros_context)
    for node in nodes:
        executor.add_node(node)
    try:
        align_timer_phases(nodes)
        wakes = []
        while len(wakes) < 5:
            runs.clear()
            executor.spin_once(timeout_sec=1.0)
            if runs:
                wakes.append(list(runs))
        assert wakes == [[0, 1, 2, 3]] * 5
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def test_graph_node_now_ns_is_the_node_clocks_time(ros_context):
    from rclpy.time import Time

    node = GraphNode('now_ns_probe', context=ros_context)
    try:
        before = node.get_clock().now().nanoseconds
        now_ns = node.now_ns()
        assert isinstance(now_ns, int)
        assert before <= now_ns <= node.get_clock().now().nanoseconds
        # Under ROS time (use_sim_time) it reads the /clock time, as now() does.
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)
        clock.set_ros_time_override(Time(nanoseconds=1_234_567_890))
        assert node.now_ns() == clock.now().nanoseconds == 1_234_567_890
    finally:
        node.destroy_node()
