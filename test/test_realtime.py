"""
The real-time option: the spinning thread alone at SCHED_FIFO, the memory locked.

`make_realtime` must change the calling thread's policy and no other thread's (or
say why the system refused), `--realtime` must refuse a priority outside 1..99 with
the reason, and a node started with TWOWHEEL_REALTIME must spin at that priority
with its DDS threads left at their ordinary policy.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from twowheel_ros.ros import bringup
from twowheel_ros.ros.infra import realtime

_CHILD = textwrap.dedent("""
    import json, os, threading
    from twowheel_ros.ros.infra import realtime
    started = threading.Event()
    done = threading.Event()
    def other():
        started.set()
        done.wait()
    thread = threading.Thread(target=other)
    thread.start()
    started.wait()
    refused = realtime.make_realtime(5)
    out = {'refused': refused, 'main': os.sched_getscheduler(0),
           'other': os.sched_getscheduler(thread.native_id),
           'priority': os.sched_getparam(0).sched_priority}
    done.set()
    thread.join()
    print(json.dumps(out))
""")


def test_make_realtime_changes_the_calling_thread_only():
    result = subprocess.run([sys.executable, '-c', _CHILD], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    # The thread started before keeps its ordinary policy whatever the system allowed.
    assert out['other'] == os.SCHED_OTHER
    if any(reason.startswith('SCHED_FIFO') for reason in out['refused']):
        assert out['main'] == os.SCHED_OTHER
        assert 'CAP_SYS_NICE' in out['refused'][0]
    else:
        assert out['main'] == os.SCHED_FIFO and out['priority'] == 5


def test_priority_is_checked():
    assert realtime.parse_priority(' 20 ') == 20
    for bad in ('0', '100', 'high'):
        with pytest.raises(ValueError, match='real-time priority'):
            realtime.parse_priority(bad)
    assert realtime.priority_from_env({}) is None
    assert realtime.priority_from_env({realtime.REALTIME_ENV: '30'}) == 30
    with pytest.raises(SystemExit):
        bringup.parse_args(['--realtime', '100'])
    assert bringup.parse_args(['--realtime', '20']).realtime == 20


_NODE = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from twowheel_ros.ros.infra.node_main import run_node

    class Idle(Node):
        def __init__(self):
            super().__init__('realtime_idle')
            self.create_timer(0.01, lambda: None)

    sys.exit(run_node(Idle))
""")


def _fifo_permitted():
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True,
                          timeout=60).returncode == 0


def test_node_spins_realtime_with_its_dds_threads_ordinary():
    env = dict(os.environ, **{realtime.REALTIME_ENV: '7'})
    # Where FIFO is refused there is nothing to wait for: the node logs the refusal.
    wait_s = 20.0 if _fifo_permitted() else 3.0
    proc = subprocess.Popen([sys.executable, '-c', _NODE], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    policies = {}
    try:
        # The main thread goes FIFO once the node is built; a refusal leaves it as it was.
        end = time.monotonic() + wait_s
        while time.monotonic() < end and proc.poll() is None:
            policies = realtime.thread_policies(proc.pid)
            if policies.get(proc.pid) == os.SCHED_FIFO:
                break
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, output
    if 'real-time setting refused: SCHED_FIFO' in output:
        assert 'CAP_SYS_NICE' in output
        assert policies.get(proc.pid) != os.SCHED_FIFO
        return
    assert policies.get(proc.pid) == os.SCHED_FIFO, output
    others = [policy for tid, policy in policies.items() if tid != proc.pid]
    assert others and all(policy == os.SCHED_OTHER for policy in others), policies


_LIMITED = textwrap.dedent("""
    import json, os, resource
    from twowheel_ros.ros.infra import realtime
    realtime.os.geteuid = lambda: 1000
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (1 << 16, resource.getrlimit(
        resource.RLIMIT_MEMLOCK)[1]))
    print(json.dumps(realtime.make_realtime(5)))
""")


def test_memory_is_not_locked_under_a_finite_limit():
    result = subprocess.run([sys.executable, '-c', _LIMITED], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    refused = json.loads(result.stdout)
    assert any(reason.startswith('mlockall: the memlock limit is 65536 bytes')
               for reason in refused), refused
