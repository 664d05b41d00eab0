"""
Shared pytest setup: keep DDS on this machine and give every ROS test its own domain.

Several engineers (and CI) run the suite on one machine at the same time. Two runs that
share a DDS domain see each other's topics, so each test that talks DDS takes an
exclusive lock on a domain id (``/tmp/twowheel_ros_domains/<id>.lock``) for as long as
it runs. The lock is an ``fcntl.flock``: the kernel drops it when the holder dies, so a
crashed run never leaves a domain blocked.

At import time (before any test module can import rclpy) this file forces
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, points ``ROS_LOG_DIR`` at a temporary
directory and moves the whole session onto a locked domain, so that even a test that
calls ``rclpy.init()`` without the fixtures stays private.
"""

import atexit
import errno
import fcntl
import itertools
import os
import shutil
import tempfile

import pytest

LOCK_DIR = '/tmp/twowheel_ros_domains'

# Domain ids whose DDS ports stay inside the valid UDP range on Linux (REP/rmw docs:
# 0..101 and 215..232); 0 is the default domain that stray processes use, so it is skipped.
VALID_DOMAIN_IDS = tuple(range(1, 102)) + tuple(range(215, 233))

# Consecutive tests rotate over this many ids so that a participant that is still
# shutting down from the previous test cannot be discovered by the next one.
_ROTATION_WINDOW = 10


def _start_index():
    """Return the index in VALID_DOMAIN_IDS where the search for a free domain begins."""
    raw = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if raw.isdigit() and int(raw) in VALID_DOMAIN_IDS:
        return VALID_DOMAIN_IDS.index(int(raw))
    return os.getpid() % len(VALID_DOMAIN_IDS)


class DomainLock:
    """An exclusive hold on one DDS domain id, shared by every process on this machine."""

    def __init__(self, domain_id, fd):
        """Wrap an already locked file descriptor for ``domain_id``."""
        self.domain_id = domain_id
        self._fd = fd

    def release(self):
        """Give the domain back (idempotent)."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def acquire_domain(start_index):
    """
    Lock the first free domain id at or after ``start_index`` (wrapping) and return it.

    Raises RuntimeError naming the lock directory when every valid id is taken.
    """
    os.makedirs(LOCK_DIR, exist_ok=True)
    try:
        # Other users on the machine must be able to create locks here too.
        os.chmod(LOCK_DIR, 0o1777)
    except OSError:
        pass
    count = len(VALID_DOMAIN_IDS)
    for offset in range(count):
        domain_id = VALID_DOMAIN_IDS[(start_index + offset) % count]
        path = os.path.join(LOCK_DIR, f'{domain_id}.lock')
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                continue
            raise
        return DomainLock(domain_id, fd)
    raise RuntimeError(
        f'no free ROS domain id: all {count} valid ids are locked in {LOCK_DIR}')


def _configure_session_environment():
    """Force local-only discovery, a private log dir and a locked session domain."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # Static peers would let discovery reach other hosts despite LOCALHOST.
    os.environ.pop('ROS_STATIC_PEERS', None)
    log_dir = tempfile.mkdtemp(prefix='twowheel_ros_log_')
    os.environ['ROS_LOG_DIR'] = log_dir
    start = _start_index()
    session_lock = acquire_domain(start)
    os.environ['ROS_DOMAIN_ID'] = str(session_lock.domain_id)

    def cleanup():
        session_lock.release()
        shutil.rmtree(log_dir, ignore_errors=True)

    atexit.register(cleanup)
    return start, session_lock


_SESSION_START_INDEX, _SESSION_LOCK = _configure_session_environment()
_test_counter = itertools.count(1)


def pytest_configure(config):
    """Register the markers that the ament linter tests carry (as in ros2 pkg create)."""
    for name in ('flake8', 'pep257', 'linter'):
        config.addinivalue_line('markers', f'{name}: ament {name} style check')


@pytest.fixture
def ros_domain_id():
    """
    Return a DDS domain id that no other concurrent test on this machine uses.

    The id is locked for the duration of the test and released afterwards.
    """
    shift = next(_test_counter) % _ROTATION_WINDOW
    lock = acquire_domain(
        VALID_DOMAIN_IDS.index(_SESSION_LOCK.domain_id) + 1 + shift)
    try:
        yield lock.domain_id
    finally:
        lock.release()


@pytest.fixture
def other_ros_domain_id(ros_domain_id):
    """Return a second locked domain id, different from ``ros_domain_id`` (for isolation)."""
    lock = acquire_domain(VALID_DOMAIN_IDS.index(ros_domain_id) + 1)
    try:
        yield lock.domain_id
    finally:
        lock.release()


@pytest.fixture
def ros_env(ros_domain_id):
    """Return an environment dict for subprocesses that use ROS on the test's own domain."""
    env = dict(os.environ)
    env.pop('ROS_STATIC_PEERS', None)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = os.environ['ROS_LOG_DIR']
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def ros_context(ros_domain_id):
    """Initialise rclpy in a fresh Context on the test's own domain; shut it down after."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


class _FakeLogger:
    """Collects log lines (the rclpy logger methods, throttling ignored)."""

    def __init__(self):
        self.lines = []

    def _log(self, text, **kwargs):
        self.lines.append(text)

    info = warning = error = debug = _log


class _FakeNode:
    """Just enough of an rclpy node for the device I/O classes: nobody listens."""

    def __init__(self):
        self.logger = _FakeLogger()

    def get_logger(self):
        return self.logger

    def create_publisher(self, *args):
        return type('Pub', (), {'get_subscription_count': lambda self: 0})()

    def create_subscription(self, *args):
        return None

    def create_service(self, *args):
        return None


@pytest.fixture
def fake_node():
    """Return a stand-in rclpy node for Md25Io, ImuIo, ActuatorIo driven without ROS."""
    return _FakeNode()
