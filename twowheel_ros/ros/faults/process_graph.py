"""
A graph variant as separate processes in real time, and a probe that watches it.

`ProcessGraph` starts every node of a variant (`twowheel_ros.ros.graph`) as its own
process, the way `twowheel_bringup` does, in a namespace of its own and with per-node
parameter overrides; each node can be killed, stopped, continued or restarted alone.
`ProcessProbe` (a node in this process) records, on the steady clock, the commands
the controller sends, its state messages, every diagnostics status and every log
line of the graph's nodes, and, with a relay, forwards the sensor topics while
losing a fraction of them (a DDS path between processes that loses messages).
"""

import itertools
import math
import os
import random
import signal
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.faults.verdicts import Event
from twowheel_ros.ros import bringup
from twowheel_ros.ros import graph
from twowheel_ros.ros.balance_controller_node import state_fields
from twowheel_ros.ros.faults.stepped_graph import ROSOUT_QOS
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.qos import qos_for

_GRAPH_NUMBERS = itertools.count(1)
# Start-up takes wall seconds on a loaded machine.
STARTUP_TIMEOUT_S = 60.0
# Diagnostics every 50 ms: the reports sample the board's output this often.
FAST_DIAG = {'diagnostics_period': 0.05}
# The niceness of a graph given priority over other work, as a robot's control processes.
GRAPH_NICENESS = -10
# The sensor topics a relay carries, and the prefix the sensor side publishes them under.
RELAYED_TOPICS = (('joint_states', JointState), ('imu/data', Imu))
RELAY_PREFIX = 'fault_relay'
# Commands the controller must have sent before a fault (1 s at 200 Hz).
BALANCING_COMMANDS = 200
# The status of the motor side (md25_driver, or the sim standing in for it).
MOTOR_STATUS = 'md25_driver: MD25'


def _yaml_value(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return repr(value)


def write_overrides(path, overrides):
    """Write {node: {param: value}} as a parameter file with `/**/<node>` keys."""
    lines = []
    for node, values in overrides.items():
        lines += [f'/**/{node}:', '  ros__parameters:']
        lines += [f'    {key}: {_yaml_value(value)}' for key, value in values.items()]
    with open(path, 'w') as stream:
        stream.write('\n'.join(lines) + '\n')


def waiting_for(probe):
    """Return what `probe` has yet to hear before a fault may start ('' when nothing)."""
    missing = []
    if len(probe.wheel_cmds) < BALANCING_COMMANDS:
        missing.append(f'{len(probe.wheel_cmds)} of {BALANCING_COMMANDS} wheel_cmds')
    if not probe.states:
        missing.append('no controller state')
    if not probe.statuses(MOTOR_STATUS):
        missing.append(f'no {MOTOR_STATUS!r} status')
    return ', '.join(missing)


class ProcessGraph:
    """The nodes of `variant` as separate processes, started, killed and restarted one by one."""

    def __init__(self, variant, overrides=None, relay_loss=None, seed=1):
        """
        Prepare the graph (nothing starts yet) and its probe.

        `relay_loss`: with a fraction, the sim publishes its sensor topics under
        `fault_relay/` and the probe forwards them, losing that fraction
        (`probe.loss`, which may be changed while the graph runs).
        """
        self.namespace = f'/fault_proc_{os.getpid()}_{next(_GRAPH_NUMBERS)}'
        self._dir = tempfile.TemporaryDirectory(prefix='twowheel_faults_')
        files = [graph.default_params_file(variant)]
        if overrides:
            files.append(os.path.join(self._dir.name, 'overrides.yaml'))
            write_overrides(files[-1], overrides)
        self.commands = dict(bringup.build_commands(variant, files, namespace=self.namespace,
                                                    trajectory=False))
        if relay_loss is not None:
            # The sim publishes both sensor topics; on the robot three nodes would.
            if variant != 'sim':
                raise ValueError('a sensor relay needs the sim variant')
            for topic, _ in RELAYED_TOPICS:
                self.commands['sim'] += ['-r', f'{topic}:={RELAY_PREFIX}/{topic}']
        self.output = open(os.path.join(self._dir.name, 'output.log'), 'w+')
        self._sets = {}
        self.probe = ProcessProbe(self.namespace, relay_loss, seed)

    def start(self, name=None):
        """Start node `name` (default: every node, in the variant's order)."""
        for node in [name] if name else list(self.commands):
            children = bringup.ProcessSet([(node, self.commands[node])], out=self.output)
            children.start()
            self._sets[node] = children

    def signal(self, name, signum):
        """Send `signum` to node `name`'s process group."""
        try:
            os.killpg(self.pid(name), signum)
        except ProcessLookupError:
            pass

    def pid(self, name):
        """Return the process id of node `name`."""
        return self._sets[name].pids[name]

    def cpu_s(self, name):
        """Return the CPU seconds (user + system) node `name`'s process has used so far."""
        with open(f'/proc/{self.pid(name)}/stat') as stream:
            fields = stream.read().rsplit(')', 1)[1].split()
        # Fields 14 and 15 of proc(5) (utime, stime), counted after the command name.
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def renice(self, niceness):
        """Give every process of the graph the priority `niceness`; return why not, or None."""
        try:
            for name in self._sets:
                pid = self.pid(name)
                # On Linux a niceness belongs to a thread: the DDS threads need it too.
                for tid in os.listdir(f'/proc/{pid}/task'):
                    os.setpriority(os.PRIO_PROCESS, int(tid), niceness)
                # With autogroup scheduling a session competes as a whole with the others
                # and a thread's niceness counts only inside it: the session's counts.
                if os.path.exists(f'/proc/{pid}/autogroup'):
                    with open(f'/proc/{pid}/autogroup', 'w') as stream:
                        stream.write(str(niceness))
        except OSError as exc:
            return f'cannot set niceness {niceness} ({exc}: needs CAP_SYS_NICE)'
        return None

    def kill(self, name):
        """SIGKILL node `name` (no shutdown hook runs) and reap it."""
        self.signal(name, signal.SIGKILL)
        self._sets.pop(name).stop()

    def restart(self, name):
        """Start node `name` again with the same command line."""
        if name in self._sets:
            self.kill(name)
        self.start(name)

    def balancing(self):
        """
        Wait until the graph balances and the probe hears it all; return a failure text.

        Ready is: the controller has commanded 200 steps untripped and a status of the
        motor side has reached the probe. A node sends to a new reader only once DDS
        discovery has matched the two, at times seconds after the controller runs: a
        fault started before then would go unobserved, not unhandled.
        """
        probe = self.probe
        if not self.spin_until(lambda: not waiting_for(probe), STARTUP_TIMEOUT_S):
            return (f'the graph was not ready within {STARTUP_TIMEOUT_S:g} s '
                    f'({waiting_for(probe)}); its output: {self.tail(5)}')
        if probe.states[-1][1].get('tripped', 0.0) > 0.5:
            trips = [e.text for e in probe.logs if 'tripped' in e.text]
            return ('the controller was tripped before the fault: '
                    + (trips[0] if trips else 'no log line'))
        return None

    def spin_until(self, done, timeout_s):
        """Spin the probe until done() or `timeout_s` wall seconds; return done()."""
        return self.probe.spin_until(done, timeout_s)

    def spin_for(self, wall_s):
        """Spin the probe for `wall_s` seconds."""
        self.probe.spin_until(lambda: False, wall_s)

    def tail(self, lines=20):
        """Return the last `lines` lines the graph's processes wrote."""
        self.output.flush()
        self.output.seek(0)
        return ''.join(self.output.readlines()[-lines:])

    def close(self):
        """Stop every process (SIGCONT first, for a stopped one), then the probe."""
        for name in list(self._sets):
            self.signal(name, signal.SIGCONT)
            self._sets.pop(name).stop()
        self.probe.close()
        self.output.close()
        self._dir.cleanup()

    def __enter__(self):
        """Start the graph and return it."""
        self.start()
        return self

    def __exit__(self, *exc_info):
        """Stop the graph."""
        self.close()


class ProcessProbe:
    """A node in the graph's namespace recording what the graph does, on the steady clock."""

    def __init__(self, namespace, relay_loss=None, seed=1):
        """Subscribe to the graph's outputs; with `relay_loss`, relay its sensor topics."""
        self.node = GraphNode('fault_process_probe', namespace=namespace,
                              start_parameter_services=False)
        self.executor = LeanExecutor()
        self.executor.add_node(self.node)
        self.t0 = time.monotonic()
        self.wheel_cmds = []    # (t_s, left_v, right_v)
        self.states = []        # (t_s, {field: value})
        self.diagnostics = []   # Event
        self.logs = []          # Event
        self.pitch = []         # (t_s, true pitch rad), sim graph only
        self.on_roller = False
        self.relayed = {topic: 0 for topic, _ in RELAYED_TOPICS}
        self.lost = {topic: 0 for topic, _ in RELAYED_TOPICS}
        self._logger_prefix = namespace.strip('/').replace('/', '.') + '.'
        node = self.node
        node.create_subscription(Float64MultiArray, 'wheel_cmd', self._on_wheel_cmd,
                                 qos_for('wheel_cmd'))
        node.create_subscription(Float64MultiArray, 'balance_controller/state',
                                 self._on_state, qos_for('balance_controller/state'))
        node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                 qos_for('diagnostics'))
        node.create_subscription(Log, '/rosout', self._on_log, ROSOUT_QOS)
        node.create_subscription(JointState, 'sim/state', self._on_sim_state,
                                 qos_for('sim/state'))
        node.create_subscription(Float64MultiArray, 'sim/totals', self._on_totals,
                                 qos_for('sim/totals'))
        # The fraction the relay loses; it may change while the graph runs.
        self.loss = relay_loss
        if relay_loss is not None:
            rng = random.Random(seed)
            for topic, msg_type in RELAYED_TOPICS:
                pub = node.create_publisher(msg_type, topic, qos_for(topic))
                node.create_subscription(msg_type, f'{RELAY_PREFIX}/{topic}',
                                         self._relay(topic, pub, rng), qos_for(topic))

    def now_s(self):
        """Return the steady time since the probe started, s."""
        return time.monotonic() - self.t0

    def _relay(self, topic, pub, rng):
        def forward(msg):
            if rng.random() < self.loss:
                self.lost[topic] += 1
                return
            self.relayed[topic] += 1
            pub.publish(msg)
        return forward

    def _on_wheel_cmd(self, msg):
        if len(msg.data) == 2:
            self.wheel_cmds.append((self.now_s(), msg.data[0], msg.data[1]))

    def _on_state(self, msg):
        self.states.append((self.now_s(), state_fields(msg)))

    def _on_diagnostics(self, msg):
        t_s = self.now_s()
        for status in msg.status:
            level = status.level if isinstance(status.level, int) else ord(status.level)
            self.diagnostics.append(Event(t_s, level, status.name, status.message,
                                          {kv.key: kv.value for kv in status.values}))

    def _on_log(self, msg):
        if msg.name.startswith(self._logger_prefix):
            self.logs.append(Event(self.now_s(), msg.level, msg.name[len(self._logger_prefix):],
                                   msg.msg))

    def _on_sim_state(self, msg):
        if conversions.BODY_PITCH_JOINT in msg.name:
            self.pitch.append((self.now_s(),
                               msg.position[list(msg.name).index(conversions.BODY_PITCH_JOINT)]))

    def _on_totals(self, msg):
        names = msg.layout.dim[0].label.split(',') if msg.layout.dim else []
        if 'on_roller' in names and msg.data[names.index('on_roller')] > 0.5:
            self.on_roller = True

    def worst_tilt_rad(self, since_s=0.0, until_s=math.inf):
        """Return the largest |true pitch| seen between the two times (0 before any)."""
        return max((abs(p) for t, p in self.pitch if since_s <= t <= until_s), default=0.0)

    def statuses(self, name_part, since_s=0.0):
        """Return the diagnostics Events whose status name holds `name_part`, from `since_s`."""
        return [e for e in self.diagnostics if name_part in e.source and e.t_s >= since_s]

    def spin_until(self, done, timeout_s):
        """Spin until done() or `timeout_s` wall seconds; return done()."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(0.01)
        return done()

    def close(self):
        """Destroy the probe node."""
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
