"""Real DDS: separate processes exchange a std_msgs/String on a private, local-only domain."""

import signal
import subprocess
import sys
import time
import uuid

TOPIC = 'twowheel_smoke'
LOCK_DIR = '/tmp/twowheel_ros_domains'  # where test/conftest.py keeps the domain locks

# Publishes its argument at 20 Hz until SIGINT, then exits 0.
PUBLISHER = r"""
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

rclpy.init()
node = rclpy.create_node('smoke_publisher')
pub = node.create_publisher(String, sys.argv[2], 10)
msg = String(data=sys.argv[1])
node.create_timer(0.05, lambda: pub.publish(msg))
print('publishing', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print('publisher done', flush=True)
"""

# Prints every message it receives as 'GOT <data>'. With a count argument it exits 0
# after that many messages (exit 3 if none came within 30 s); without, it runs until
# SIGINT and then prints how many it got.
SUBSCRIBER = r"""
import sys
import time
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

want = int(sys.argv[2]) if len(sys.argv) > 2 else None
got = []


def on_msg(msg):
    got.append(msg.data)
    print('GOT', msg.data, flush=True)


rclpy.init()
node = rclpy.create_node('smoke_subscriber')
node.create_subscription(String, sys.argv[1], on_msg, 10)
print('subscribed', flush=True)
deadline = time.monotonic() + 30.0
try:
    while want is None or (len(got) < want and time.monotonic() < deadline):
        rclpy.spin_once(node, timeout_sec=0.1)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print('COUNT', len(got), flush=True)
sys.exit(0 if want is None or len(got) >= want else 3)
"""


def start(code, args, env):
    """Start ``code`` in a fresh Python process with ``env``; stdout is captured."""
    return subprocess.Popen(
        [sys.executable, '-c', code, *args], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)


def stop(proc):
    """Interrupt ``proc`` like Ctrl-C and return (returncode, stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def test_two_processes_exchange_a_message(ros_env, other_ros_domain_id):
    payload = f'twowheel smoke {uuid.uuid4().hex}'
    other_env = dict(ros_env, ROS_DOMAIN_ID=str(other_ros_domain_id))
    subscriber = start(SUBSCRIBER, [TOPIC, '3'], ros_env)
    # A listener on another domain, same topic: it must hear nothing.
    outsider = start(SUBSCRIBER, [TOPIC], other_env)
    publisher = start(PUBLISHER, [payload, TOPIC], ros_env)
    try:
        out, err = subscriber.communicate(timeout=45)
        assert subscriber.returncode == 0, f'no message arrived:\n{out}\n{err}'
        received = [line[4:] for line in out.splitlines() if line.startswith('GOT ')]
        assert received[:3] == [payload] * 3
        # Keep publishing a little longer so the outsider has had time to discover it.
        time.sleep(1.0)
    finally:
        outsider_rc, outsider_out, outsider_err = stop(outsider)
        publisher_rc, publisher_out, publisher_err = stop(publisher)
        if subscriber.poll() is None:
            stop(subscriber)
    assert outsider_rc == 0, outsider_err
    assert 'subscribed' in outsider_out
    assert 'COUNT 0' in outsider_out, outsider_out
    assert publisher_rc == 0, publisher_err
    assert 'publisher done' in publisher_out


# Tries to take the lock of a domain the way test/conftest.py does; prints the outcome.
LOCK_PROBE = r"""
import fcntl
import os
import sys

fd = os.open(os.path.join(sys.argv[1], sys.argv[2] + '.lock'), os.O_RDWR | os.O_CREAT)
try:
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    print('acquired')
except BlockingIOError:
    print('busy')
"""


def test_a_locked_domain_is_refused_to_other_processes(ros_domain_id, ros_env):
    # What keeps concurrent runs apart: while this test holds its domain, another
    # process cannot take the same lock, and the subprocess environment names the domain
    # with local-only discovery.
    assert ros_env['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert ros_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    probe = subprocess.run(
        [sys.executable, '-c', LOCK_PROBE, LOCK_DIR, str(ros_domain_id)],
        capture_output=True, text=True, timeout=30)
    assert probe.stdout.strip() == 'busy', probe.stdout + probe.stderr
