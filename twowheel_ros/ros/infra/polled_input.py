"""
Inputs a node reads at its own tick instead of on arrival: fewer executor wake-ups.

A node that acts on a timer and uses the newest value of an input (the controller's
joint_states and imu/data, the tilt filter's joint_states and wheel_cmd, the MD25's
wheel_cmd) gains nothing from running the input's callback the moment a message
lands: the value waits for the next tick anyway. Each arrival still costs the
executor a wake-up (a wait, its ready lists, a take and a dispatch), and at 200 Hz on
two or three inputs that is most of a node's executor time.

`PolledInputs.subscribe` creates an ordinary subscription (the same topic, type, QoS
and callback, so the ROS contract does not change) and marks it polled;
`LeanExecutor` leaves polled subscriptions out of its wait set, and the node calls
`take()` first thing in its tick. `take()` takes every message waiting on each
input, in arrival order, and runs the input's callback on each: the same callbacks on
the same messages as on arrival, at most one tick later. Under rclpy's own executors
(`TWOWHEEL_EXECUTOR=single`) the subscriptions are served on arrival as before and
`take()` finds nothing waiting.

An input can also be taken as its CDR bytes and read by `cdr_reader` (`reader=`):
the callback then gets the message's fields without an rclpy message object.

Caution: a message's callback runs at the tick, so a receipt time read inside it is
the tick's time (the age of a command is counted from when the node saw it).
"""

from rclpy.exceptions import InvalidHandle
from rclpy.subscription import Subscription

from twowheel_ros.ros.infra.cdr_reader import raw_reader

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly
# The attribute that marks a subscription as polled (read by LeanExecutor).
_POLLED_ATTR = 'twowheel_polled'


def is_polled(subscription):
    """Return True if the node takes `subscription` at its tick (not on arrival)."""
    return getattr(subscription, _POLLED_ATTR, False)


def take_message(subscription):
    """Return rclpy's (message, info) of the next waiting message, or None (none, or gone)."""
    try:
        with subscription.handle:
            return subscription.handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:
        return None


def callback_args(subscription, msg_info):
    """Return the arguments of `subscription`'s callback for a taken (message, info)."""
    return (msg_info[0],) if subscription._callback_type is _MESSAGE_ONLY else msg_info


class PolledInputs:
    """A node's inputs that are taken at its tick, in the order they were subscribed."""

    def __init__(self, node):
        """Hold the polled inputs of `node` (a GraphNode or any rclpy Node)."""
        self._node = node
        self._subscriptions = []

    def subscribe(self, msg_type, topic, callback, qos_profile, reader=None, **kwargs):
        """
        Create a subscription as Node.create_subscription does, polled; return it.

        With `reader` (a `cdr_reader` function) the input is taken as bytes and
        `callback` gets what `reader` reads from them instead of an rclpy message.
        """
        if reader is not None:
            callback = raw_reader(callback, reader, self._node.get_logger())
            kwargs['raw'] = True
        sub = self._node.create_subscription(msg_type, topic, callback, qos_profile,
                                             **kwargs)
        setattr(sub, _POLLED_ATTR, True)
        # The reader keeps at most `depth` messages; a few more may land while taking.
        depth = getattr(qos_profile, 'depth', 0) or 1
        self._subscriptions.append((sub, 2 * depth))
        return sub

    def take(self):
        """Take every waiting message of each input and run its callback; return the count."""
        taken = 0
        for sub, most in self._subscriptions:
            for _ in range(most):
                msg_info = take_message(sub)
                if msg_info is None:
                    break
                taken += 1
                sub.callback(*callback_args(sub, msg_info))
        return taken
