"""
Keyboard teleop for `cmd_vel`: hold a key to drive, let go and the robot stops.

Keys (printed as one help line at start): `w`/`s` forward/back, `a`/`d` turn left
/ right on the spot, `q`/`e` forward while turning left / right, space or `x`
stop, `+`/`-` scale both speeds by 1.25 / 0.8, `Ctrl-C` quit. Each drive key
sets the command; the terminal's key repeat keeps it alive while the key is held.

Dead-man stop: when no key arrives within `deadman_timeout` seconds the command
goes to a zero twist (so a lost terminal, a dropped key repeat or a released key
all stop the robot). The twist is published at `rate` Hz as geometry_msgs/Twist
or, with `enable_stamped_cmd_vel`, TwistStamped (Jazzy's default in Nav2 and
diff_drive_controller); a zero twist is also sent on exit.

`KeyTeleop` holds the key logic with no terminal and no ROS, so tests drive it
with key strings and times.
"""

import math
import os
import select
import signal
import sys
import termios
import threading
import time
import tty

from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from rclpy.clock import Clock
from rclpy.clock import ClockType

from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.qos import qos_for

# key -> (linear sign, angular sign)
DRIVE_KEYS = {
    'w': (1.0, 0.0),
    's': (-1.0, 0.0),
    'a': (0.0, 1.0),
    'd': (0.0, -1.0),
    'q': (1.0, 1.0),
    'e': (1.0, -1.0),
}
STOP_KEYS = (' ', 'x')
FASTER_KEY = '+'
SLOWER_KEY = '-'
SPEED_SCALE_STEP = 1.25
QUIT_KEY = '\x03'  # Ctrl-C in raw mode


def help_line(linear_m_s, angular_rad_s, deadman_timeout_s):
    """Return the one-line key help printed when teleop starts."""
    return (f'teleop: hold w/s fwd/back, a/d turn, q/e fwd+turn, space/x stop, '
            f'+/- speed (now {linear_m_s:.2f} m/s, {angular_rad_s:.2f} rad/s), '
            f'Ctrl-C quit; no key for {deadman_timeout_s:.2f} s = stop')


class KeyTeleop:
    """
    The key-to-twist logic of the keyboard teleop, with the dead-man stop.

    Speeds in m/s and rad/s; `max_*` bound what `+` can reach; times in seconds
    of any monotonic clock the caller chooses.
    """

    def __init__(self, linear_m_s=0.2, angular_rad_s=1.0, max_linear_m_s=1.0,
                 max_angular_rad_s=4.0, deadman_timeout_s=0.7):
        """Validate the speeds and the timeout; the command starts at zero."""
        for name, value in (('linear_m_s', linear_m_s), ('angular_rad_s', angular_rad_s),
                            ('max_linear_m_s', max_linear_m_s),
                            ('max_angular_rad_s', max_angular_rad_s),
                            ('deadman_timeout_s', deadman_timeout_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'teleop {name} must be positive and finite, got {value}')
        if linear_m_s > max_linear_m_s or angular_rad_s > max_angular_rad_s:
            raise ValueError(
                f'teleop speeds ({linear_m_s} m/s, {angular_rad_s} rad/s) exceed their '
                f'maxima ({max_linear_m_s} m/s, {max_angular_rad_s} rad/s)')
        self.linear_m_s = float(linear_m_s)
        self.angular_rad_s = float(angular_rad_s)
        self.max_linear_m_s = float(max_linear_m_s)
        self.max_angular_rad_s = float(max_angular_rad_s)
        self.deadman_timeout_s = float(deadman_timeout_s)
        self._signs = (0.0, 0.0)
        self._last_key_s = None

    def on_key(self, key, now_s):
        """
        Apply one key pressed at `now_s`; return 'quit' for the quit key, else None.

        Unknown keys are ignored (they do not feed the dead-man either, so a stuck
        unrelated key cannot keep the robot moving).
        """
        if key == QUIT_KEY:
            self._signs = (0.0, 0.0)
            return 'quit'
        if key in DRIVE_KEYS:
            self._signs = DRIVE_KEYS[key]
        elif key in STOP_KEYS:
            self._signs = (0.0, 0.0)
        elif key == FASTER_KEY:
            self.linear_m_s = min(self.linear_m_s * SPEED_SCALE_STEP, self.max_linear_m_s)
            self.angular_rad_s = min(self.angular_rad_s * SPEED_SCALE_STEP,
                                     self.max_angular_rad_s)
        elif key == SLOWER_KEY:
            self.linear_m_s /= SPEED_SCALE_STEP
            self.angular_rad_s /= SPEED_SCALE_STEP
        else:
            return None
        self._last_key_s = float(now_s)
        return None

    def expired(self, now_s):
        """Return True when no key came within the dead-man timeout."""
        return (self._last_key_s is None
                or now_s - self._last_key_s > self.deadman_timeout_s)

    def twist(self, now_s):
        """Return the (linear m/s, angular rad/s) command at `now_s`."""
        if self.expired(now_s):
            self._signs = (0.0, 0.0)
            return 0.0, 0.0
        lin, ang = self._signs
        return lin * self.linear_m_s, ang * self.angular_rad_s


def twist_message(linear_m_s, angular_rad_s, stamped, stamp=None, frame_id='base_footprint'):
    """Return a Twist, or a TwistStamped with `stamp`, for a body speed and yaw rate."""
    twist = Twist()
    twist.linear.x = float(linear_m_s)
    twist.angular.z = float(angular_rad_s)
    if not stamped:
        return twist
    msg = TwistStamped()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.twist = twist
    return msg


class RawTerminal:
    """Context manager: stdin in cbreak mode (keys without Enter, no echo), restored after."""

    def __init__(self, stream):
        """Remember the stream; raise ValueError if it is not a terminal."""
        if not stream.isatty():
            raise ValueError('teleop_keyboard needs a terminal on stdin (it reads single keys)')
        self._fd = stream.fileno()
        self._saved = None

    def __enter__(self):
        """Switch the terminal to cbreak mode."""
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        return self

    def __exit__(self, *exc):
        """Restore the terminal settings."""
        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        return False

    def read_key(self, timeout_s):
        """Return one key (str) or None if none came within timeout_s."""
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return None
        return os.read(self._fd, 1).decode('utf-8', errors='replace')


class TeleopKeyboardNode(GraphNode):
    """Publish the keyboard command on cmd_vel at a fixed rate."""

    def __init__(self, **node_kwargs):
        """Declare the parameters, the publisher and the publish timer."""
        super().__init__('teleop_keyboard', **node_kwargs)
        rate = self.declare_parameter('rate', 20.0).value
        stamped = self.declare_parameter('enable_stamped_cmd_vel', False).value
        self.teleop = KeyTeleop(
            linear_m_s=self.declare_parameter('linear_speed', 0.2).value,
            angular_rad_s=self.declare_parameter('angular_speed', 1.0).value,
            max_linear_m_s=self.declare_parameter('max_linear_speed', 1.0).value,
            max_angular_rad_s=self.declare_parameter('max_angular_speed', 4.0).value,
            deadman_timeout_s=self.declare_parameter('deadman_timeout', 0.7).value)
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f'teleop_keyboard rate must be positive, got {rate} Hz')
        self._stamped = bool(stamped)
        self._lock = threading.Lock()
        msg_type = TwistStamped if self._stamped else Twist
        self._pub = self.create_publisher(msg_type, 'cmd_vel', qos_for('cmd_vel'))
        # Keys come in wall time; the dead-man must not depend on a sim clock.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._publish, clock=self._steady)

    def now_s(self):
        """Return steady time in seconds (the dead-man's clock)."""
        return self._steady.now().nanoseconds * 1e-9

    def on_key(self, key):
        """Feed one key from the terminal thread; return 'quit' to stop."""
        with self._lock:
            return self.teleop.on_key(key, self.now_s())

    def _publish(self):
        with self._lock:
            lin, ang = self.teleop.twist(self.now_s())
        self._pub.publish(twist_message(lin, ang, self._stamped,
                                        self.get_clock().now().to_msg()))

    def on_shutdown(self):
        """Send a zero twist so that the last command does not persist."""
        self._pub.publish(twist_message(0.0, 0.0, self._stamped,
                                        self.get_clock().now().to_msg()))


def _read_keys(node, terminal, stop_event):
    while not stop_event.is_set():
        key = terminal.read_key(0.05)
        if key is not None and node.on_key(key) == 'quit':
            # Ctrl-C in cbreak mode still raises SIGINT; this path covers raw input.
            os.kill(os.getpid(), signal.SIGINT)
            return


def main(args=None):
    """Run the keyboard teleop node (needs a terminal)."""
    try:
        terminal = RawTerminal(sys.stdin)
    except ValueError as err:
        sys.stderr.write(f'{err}\n')
        return 2
    stop_event = threading.Event()
    holder = {}

    def factory():
        node = TeleopKeyboardNode()
        holder['node'] = node
        t = node.teleop
        # The help line is this CLI's user interface, not a log.
        sys.stdout.write(help_line(t.linear_m_s, t.angular_rad_s, t.deadman_timeout_s) + '\n')
        sys.stdout.flush()
        threading.Thread(target=_read_keys, args=(node, terminal, stop_event),
                         daemon=True).start()
        return node

    with terminal:
        try:
            code = run_node(factory, args=args)
        finally:
            stop_event.set()
            time.sleep(0.1)
    return code


if __name__ == '__main__':
    sys.exit(main())
