"""
The rclpy Node base class of every twowheel_ros node: no default QoS event handlers.

rclpy gives every publisher and subscription two QoS event handlers by default (the
"incompatible QoS" and "incompatible type" warnings). Each one is a waitable, and
the SingleThreadedExecutor rebuilds its whole wait set, in Python, before every
wait, so those handlers were most of the sim node's waitables and a large share of
the executor's time per sample (doc/decisions/lean-executor.md). `GraphNode`
creates publishers and subscriptions (including rclpy's own `/parameter_events`
publisher and the `/clock` subscription of `use_sim_time`) with
`use_default_callbacks=False` unless the caller passes its own `event_callbacks`.
Parameter services are untouched (parameters stay settable at run time) and so is the
ROS contract (topics, types, QoS). `now_ns()` reads the node's clock (ROS time under
`use_sim_time`, as `get_clock().now()`) without building an rclpy `Time`, which the
nodes would do several times a tick.

What is lost: the log warning when a peer offers an incompatible QoS or type. Check
a topic with `ros2 topic info --verbose <topic>`, or set the environment variable
`TWOWHEEL_QOS_EVENTS=1` to get rclpy's default handlers (and warnings) back.
"""

import os

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

# Set to 1 to keep rclpy's default QoS event handlers (debugging QoS mismatches).
QOS_EVENTS_ENV = 'TWOWHEEL_QOS_EVENTS'


def default_qos_events():
    """Return True if `TWOWHEEL_QOS_EVENTS` asks for rclpy's default event handlers."""
    return os.environ.get(QOS_EVENTS_ENV, '').strip().lower() in ('1', 'true', 'yes')


class GraphNode(Node):
    """A Node whose publishers and subscriptions get no default QoS event handlers."""

    def create_publisher(self, msg_type, topic, qos_profile, *, event_callbacks=None,
                         **kwargs):
        """Create a publisher as Node does, without default event handlers."""
        if event_callbacks is None and not default_qos_events():
            event_callbacks = PublisherEventCallbacks(use_default_callbacks=False)
        return super().create_publisher(msg_type, topic, qos_profile,
                                        event_callbacks=event_callbacks, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, *,
                            event_callbacks=None, **kwargs):
        """Create a subscription as Node does, without default event handlers."""
        if event_callbacks is None and not default_qos_events():
            event_callbacks = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(msg_type, topic, callback, qos_profile,
                                           event_callbacks=event_callbacks, **kwargs)

    def now_ns(self):
        """Return the node clock's time in ns: `get_clock().now().nanoseconds`, cheaper."""
        # Clock.now() takes the same reading and wraps it in a Time object.
        handle = self.get_clock().handle
        with handle:
            return handle.get_now().nanoseconds

    def now_s(self):
        """Return the node clock's time in s (`now_ns`)."""
        return self.now_ns() * 1e-9


def heard(publisher):
    """
    Return True if `publisher` has a matched subscription, so that a message reaches one.

    A message published with no matched reader reaches nobody: every graph topic is
    volatile, so nothing is kept for a late joiner either. The check (the rmw count of
    matched readers) is far cheaper than building and publishing a message, which the
    sim and the controller would pay for up to 8 topics per sample. Callers skip only
    the message, never the state update behind it.
    """
    return publisher.get_subscription_count() > 0
