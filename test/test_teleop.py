"""Tests of the keyboard teleop: key logic, dead-man stop, and the node's cmd_vel."""

import fcntl
import os
import pty
import subprocess
import termios
import time

from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from twowheel_ros.ros import bringup
from twowheel_ros.ros import graph
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.teleop_keyboard_node import help_line
from twowheel_ros.ros.teleop_keyboard_node import KeyTeleop
from twowheel_ros.ros.teleop_keyboard_node import QUIT_KEY
from twowheel_ros.ros.teleop_keyboard_node import RawTerminal
from twowheel_ros.ros.teleop_keyboard_node import TeleopKeyboardNode
from twowheel_ros.ros.teleop_keyboard_node import twist_message


def test_drive_keys_set_the_command():
    teleop = KeyTeleop(linear_m_s=0.2, angular_rad_s=1.0, deadman_timeout_s=0.5)
    assert teleop.twist(0.0) == (0.0, 0.0)
    teleop.on_key('w', 1.0)
    assert teleop.twist(1.1) == (0.2, 0.0)
    teleop.on_key('s', 1.2)
    assert teleop.twist(1.3) == (-0.2, 0.0)
    teleop.on_key('a', 1.4)
    assert teleop.twist(1.5) == (0.0, 1.0)
    teleop.on_key('d', 1.6)
    assert teleop.twist(1.7) == (0.0, -1.0)
    teleop.on_key('e', 1.8)
    assert teleop.twist(1.9) == (0.2, -1.0)
    teleop.on_key(' ', 2.0)
    assert teleop.twist(2.1) == (0.0, 0.0)


def test_deadman_stops_when_keys_stop():
    teleop = KeyTeleop(deadman_timeout_s=0.5)
    teleop.on_key('w', 10.0)
    assert teleop.twist(10.4)[0] > 0.0
    # key repeat keeps it alive
    teleop.on_key('w', 10.45)
    assert teleop.twist(10.9)[0] > 0.0
    assert teleop.twist(10.96) == (0.0, 0.0)
    # and it stays stopped: the timeout zeroed the command, not just the output
    assert teleop.twist(10.5) == (0.0, 0.0)


def test_unknown_keys_do_not_feed_the_deadman():
    teleop = KeyTeleop(deadman_timeout_s=0.5)
    teleop.on_key('w', 0.0)
    for i in range(1, 20):
        assert teleop.on_key('z', 0.1 * i) is None
    assert teleop.twist(1.0) == (0.0, 0.0)


def test_speed_scaling_is_bounded_and_quit_stops():
    teleop = KeyTeleop(linear_m_s=0.2, angular_rad_s=1.0, max_linear_m_s=0.3,
                       max_angular_rad_s=2.0)
    for i in range(10):
        teleop.on_key('+', 0.01 * i)
    assert teleop.linear_m_s == pytest.approx(0.3)
    assert teleop.angular_rad_s == pytest.approx(2.0)
    teleop.on_key('-', 0.2)
    assert teleop.linear_m_s == pytest.approx(0.3 / 1.25)
    teleop.on_key('w', 0.3)
    assert teleop.on_key(QUIT_KEY, 0.31) == 'quit'
    assert teleop.twist(0.32) == (0.0, 0.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='deadman_timeout_s'):
        KeyTeleop(deadman_timeout_s=0.0)
    with pytest.raises(ValueError, match='exceed'):
        KeyTeleop(linear_m_s=2.0, max_linear_m_s=1.0)


def test_help_line_names_the_keys_and_timeout():
    line = help_line(0.2, 1.0, 0.7)
    assert '\n' not in line
    for part in ('w/s', 'a/d', 'space', 'Ctrl-C', '0.70 s'):
        assert part in line


def test_twist_message_types():
    plain = twist_message(0.1, -0.5, stamped=False)
    assert isinstance(plain, Twist) and plain.linear.x == 0.1 and plain.angular.z == -0.5
    stamped = twist_message(0.1, -0.5, stamped=True)
    assert isinstance(stamped, TwistStamped) and stamped.twist.angular.z == -0.5


def test_raw_terminal_refuses_a_pipe(tmp_path):
    with open(tmp_path / 'not_a_tty', 'w+') as stream:
        with pytest.raises(ValueError, match='terminal'):
            RawTerminal(stream)


@pytest.mark.parametrize('stamped', [False, True])
def test_node_publishes_keys_then_deadman_zero(ros_context, stamped):
    node = TeleopKeyboardNode(
        context=ros_context,
        parameter_overrides=[Parameter('enable_stamped_cmd_vel', value=stamped),
                             Parameter('deadman_timeout', value=0.3),
                             Parameter('rate', value=50.0)])
    listener = rclpy.create_node('listener', context=ros_context)
    got = []
    msg_type = TwistStamped if stamped else Twist
    listener.create_subscription(msg_type, 'cmd_vel', got.append, qos_for('cmd_vel'))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(listener)

    def spin_until(pred, limit_s=5.0):
        end = time.monotonic() + limit_s
        while time.monotonic() < end and not pred():
            executor.spin_once(timeout_sec=0.02)
        return pred()

    def linear(msg):
        return msg.twist.linear.x if stamped else msg.linear.x

    try:
        assert spin_until(lambda: len(got) > 0)
        node.on_key('w')
        assert spin_until(lambda: got and linear(got[-1]) > 0.0)
        # no more keys: the dead-man brings the command back to zero
        assert spin_until(lambda: linear(got[-1]) == 0.0)
        node.on_shutdown()
        assert spin_until(lambda: linear(got[-1]) == 0.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()


def _controlling_terminal():
    # As in a real terminal session: Ctrl-C on the pty becomes SIGINT to teleop.
    os.setsid()
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


def test_executable_on_a_terminal(ros_env, ros_context):
    """Run teleop_keyboard on a pty: help line, keys drive, release stops, Ctrl-C quits."""
    master, slave = pty.openpty()
    before = termios.tcgetattr(slave)
    spec = graph.NodeSpec('teleop_keyboard', 'twowheel_ros.ros.teleop_keyboard_node',
                          'teleop_keyboard', 'keyboard teleop')
    argv = bringup.resolve_command(spec) + ['--ros-args', '-p', 'deadman_timeout:=0.3']
    proc = subprocess.Popen(argv, env=ros_env, stdin=slave, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, preexec_fn=_controlling_terminal)
    listener = rclpy.create_node('pty_listener', context=ros_context)
    got = []
    listener.create_subscription(Twist, '/cmd_vel', got.append, qos_for('cmd_vel'))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)

    def spin_until(pred, limit_s):
        end = time.monotonic() + limit_s
        while time.monotonic() < end and not pred():
            executor.spin_once(timeout_sec=0.02)
        return pred()

    try:
        assert spin_until(lambda: got, 30.0), 'teleop published nothing'
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            os.write(master, b'w')
            spin_until(lambda: False, 0.05)
        assert got[-1].linear.x > 0.0
        assert spin_until(lambda: got[-1].linear.x == 0.0, 5.0), 'no dead-man stop'
        os.write(master, b'\x03')
        proc.wait(timeout=10)
        out = proc.stdout.read().decode()
        assert proc.returncode == 0, out
        assert 'w/s fwd/back' in out and '0.30 s = stop' in out
        assert termios.tcgetattr(slave) == before, 'terminal settings not restored'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        listener.destroy_node()
        os.close(master)
        os.close(slave)
