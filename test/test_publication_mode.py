"""
Node processes publish in Fast DDS's asynchronous mode unless the environment chooses.

In the synchronous mode a publish to a subscriber whose process is stopped or dies
can hold the publishing thread (with the GIL) for about a second per topic, and with
it every timer of the node, the motor side's command timeout included
(doc/decisions/process-faults.md). `run_node` sets the mode before rclpy starts.
"""

import subprocess
import sys

from twowheel_ros.ros.infra.node_main import default_publication_mode
from twowheel_ros.ros.infra.node_main import PUBLICATION_MODE_ENV


def test_the_mode_defaults_to_asynchronous():
    environ = {}
    assert default_publication_mode(environ) == 'ASYNCHRONOUS'
    assert environ[PUBLICATION_MODE_ENV] == 'ASYNCHRONOUS'
    blank = {PUBLICATION_MODE_ENV: ' '}
    assert default_publication_mode(blank) == 'ASYNCHRONOUS'


def test_a_mode_the_environment_sets_is_kept():
    environ = {PUBLICATION_MODE_ENV: 'SYNCHRONOUS'}
    assert default_publication_mode(environ) == 'SYNCHRONOUS'
    assert environ == {PUBLICATION_MODE_ENV: 'SYNCHRONOUS'}


_MODE_SCRIPT = r"""
import os
import sys
import rclpy
import rclpy.node
from twowheel_ros.ros.infra.node_main import run_node

class Probe(rclpy.node.Node):
    def __init__(self):
        super().__init__('publication_mode_probe')
        sys.stdout.write(os.environ.get('RMW_FASTRTPS_PUBLICATION_MODE', 'unset') + '\n')
        sys.stdout.flush()
        self.create_timer(0.01, rclpy.try_shutdown)

sys.exit(run_node(Probe, args=[]))
"""


def test_a_node_process_runs_in_the_asynchronous_mode(ros_env):
    env = dict(ros_env)
    env.pop(PUBLICATION_MODE_ENV, None)
    out = subprocess.run([sys.executable, '-c', _MODE_SCRIPT], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[0] == 'ASYNCHRONOUS'
