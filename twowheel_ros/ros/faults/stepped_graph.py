"""
The sim graph's real nodes in one process, stepped by the fault harness.

`SteppedGraph` creates `SimNode` and `BalanceControllerNode` (the parameters of
config/sim.yaml plus any overrides) and a probe node that records every
`diagnostics` status and every `/rosout` line with the simulated time it arrived.
The harness owns the clock: `step()` advances the sim one control period and
publishes its sample (`SimNode.step_sample`), then spins until the controller has
taken every message of that sample and, if it computed a command, until the sim has
that command: no wall-time limit decides what arrives when, so every run is
deterministic and faster than real time whatever the machine's load. The controller steps once
per complete sample (compute_on_sample), as in the real-time sim graph, and the sim
applies the newest wheel_cmd: a controller that stops answering leaves the motor
side to its own command timeout, as on the robot.
"""

import gc
import itertools
import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

from twowheel_ros.faults.verdicts import Event
from twowheel_ros.faults.verdicts import Sample
from twowheel_ros.faults.verdicts import Trace
from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.sim_node import SimNode

# The sim's own pacing timer never runs ahead of the harness at this factor.
_IDLE_REAL_TIME_FACTOR = 0.01
# A message of the sample still missing after this wall time is lost (never, in-process).
_DELIVERY_TIMEOUT_S = 10.0
_SENSOR_TOPICS = ('joint_states', 'imu/data')
_DISCOVERY_TIMEOUT_S = 60.0
_GRAPH_NUMBERS = itertools.count(1)
# The controller's diagnostics timer is wall-clock: fast enough to see in a short run.
_CONTROLLER_DIAG_PERIOD_S = 0.05
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def parameter_overrides(values):
    """Return rclpy Parameters for a {name: value} dict (node parameter_overrides)."""
    return [Parameter(name, value=value) for name, value in values.items()]


class ProbeNode(GraphNode):
    """Records diagnostics and log lines into a `Trace`, stamped with `now_s()`."""

    def __init__(self, trace, now_s, namespace):
        """Subscribe to `diagnostics` and `/rosout` (the lines of `namespace`'s nodes)."""
        super().__init__('fault_probe', namespace=namespace, start_parameter_services=False)
        self.trace = trace
        self._now_s = now_s
        self._logger_prefix = namespace.strip('/').replace('/', '.') + '.'
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                 qos_for('diagnostics'))
        self.create_subscription(Log, '/rosout', self._on_log, ROSOUT_QOS)
        self._fault_publishers = {}

    def _on_diagnostics(self, msg):
        t_s = self._now_s()
        for status in msg.status:
            level = status.level if isinstance(status.level, int) else ord(status.level)
            values = {kv.key: kv.value for kv in status.values}
            self.trace.diagnostics.append(
                Event(t_s, level, status.name, status.message, values))

    def _on_log(self, msg):
        if not msg.name.startswith(self._logger_prefix) or msg.name.endswith('.fault_probe'):
            return
        # The node's own name: the graph's namespace differs from run to run.
        name = msg.name[len(self._logger_prefix):]
        self.trace.logs.append(Event(self._now_s(), msg.level, name, msg.msg))

    def publisher(self, msg_type, topic, qos=None):
        """Return (creating once) a publisher of `msg_type` on `topic`."""
        key = (msg_type, topic)
        if key not in self._fault_publishers:
            self._fault_publishers[key] = self.create_publisher(
                msg_type, topic, qos if qos is not None else qos_for(topic))
        return self._fault_publishers[key]


class SteppedGraph:
    """SimNode + BalanceControllerNode + a probe under one executor, stepped by `step()`."""

    def __init__(self, sim_params=None, controller_params=None):
        """Create the nodes (rclpy must be initialised with the sim graph's params file)."""
        sim_values = {'real_time_factor': _IDLE_REAL_TIME_FACTOR, 'lockstep': False}
        sim_values.update(sim_params or {})
        # The harness pauses between steps in wall time: no sample-silence reports.
        ctrl_values = {'use_sim_time': False, 'lockstep': False, 'compute_on_sample': True,
                       'diagnostics_period': _CONTROLLER_DIAG_PERIOD_S, 'sample_timeout': 0.0}
        ctrl_values.update(controller_params or {})
        self.controller_params = ctrl_values
        self.trace = Trace()
        self.executor = LeanExecutor()
        # A namespace of its own: no other graph on this DDS domain can reach this one.
        self.namespace = f'/fault_graph_{os.getpid()}_{next(_GRAPH_NUMBERS)}'
        self.sim = SimNode(namespace=self.namespace,
                           parameter_overrides=parameter_overrides(sim_values))
        self.probe = ProbeNode(self.trace, self.sim.sim_time_s, self.namespace)
        self._nodes = [self.sim, self.probe]
        for node in self._nodes:
            self.executor.add_node(node)
        self.controller = None
        self._seen_ns = {}
        # drop(topic) -> True loses that sensor message before the controller sees it.
        self.drop = None
        self.attach_controller(
            BalanceControllerNode(namespace=self.namespace,
                                  parameter_overrides=parameter_overrides(ctrl_values)))
        self.rig = self.sim.rig
        self.unanswered = 0
        self.lost = 0
        # The sim's own pacing counts from now (a change re-anchors it): the wall time
        # discovery took must not let it step on its own before the harness does.
        self.sim.set_parameters([Parameter('real_time_factor', value=_IDLE_REAL_TIME_FACTOR)])
        # As the nodes' own main does after start-up: a collection over what start-up
        # built must not land in a callback the row times (released on close).
        gc.collect()
        gc.freeze()

    def wait_matched(self):
        """
        Spin until every publisher of the graph reaches each subscription of its topic.

        DDS discovery takes wall time, and a message published before its reader is
        matched is lost: without this wait the first samples would be lost or not
        depending on the machine's load.
        """
        readers = {}
        for node in self._nodes:
            for sub in node.subscriptions:
                readers[sub.topic_name] = readers.get(sub.topic_name, 0) + 1
        pubs = [(pub, readers[pub.topic_name]) for node in self._nodes
                for pub in node.publishers if pub.topic_name in readers]
        deadline = time.monotonic() + _DISCOVERY_TIMEOUT_S
        while any(pub.get_subscription_count() < count for pub, count in pubs):
            if time.monotonic() > deadline:
                missing = sorted({pub.topic_name for pub, count in pubs
                                  if pub.get_subscription_count() < count})
                raise RuntimeError(f'DDS discovery incomplete after {_DISCOVERY_TIMEOUT_S} s: '
                                   f'{", ".join(missing)}')
            self.spin(0.01)

    def publisher(self, msg_type, topic):
        """Return a probe publisher on `topic`, matched to the graph's readers of it."""
        pub = self.probe.publisher(msg_type, topic)
        self.wait_matched()
        return pub

    def attach_controller(self, controller):
        """Add `controller` to the graph, noting the stamp of every sensor message it takes."""
        for sub in controller.subscriptions:
            for topic in _SENSOR_TOPICS:
                if sub.topic_name.endswith('/' + topic):
                    sub.callback = self._noting(sub.callback, topic)
        self._seen_ns = dict.fromkeys(_SENSOR_TOPICS)
        self.controller = controller
        self._nodes.append(controller)
        self.executor.add_node(controller)
        self.wait_matched()

    def _noting(self, callback, topic):
        def noted(msg):
            # A message `drop` loses never reaches the controller (lost in transport).
            if self.drop is None or not self.drop(topic):
                callback(msg)
            # The actuator's joint_states (payload only) shares the sample's stamp.
            if topic != 'joint_states' or conversions.LEFT_WHEEL_JOINT in msg.name:
                self._seen_ns[topic] = conversions.stamp_to_ns(msg.header.stamp)
        return noted

    def detach_controller(self, destroy):
        """Take the controller out of the executor (frozen), destroying it too if `destroy`."""
        controller = self.controller
        self.executor.remove_node(controller)
        self._nodes.remove(controller)
        self.controller = None
        if destroy:
            controller.destroy_node()
        return controller

    def _wait_for(self, done):
        deadline = time.monotonic() + _DELIVERY_TIMEOUT_S
        while not done():
            if time.monotonic() > deadline:
                self.lost += 1
                return False
            self.spin(0.001)
        return True

    @property
    def t_s(self):
        """Return the simulated time, s."""
        return self.sim.sim_time_s()

    def spin(self, wall_s=0.0):
        """Run every ready callback once, waiting at most `wall_s` for one."""
        self.executor.spin_once(wall_s)

    def step(self):
        """Advance one control period, record the sample, let the controller answer."""
        ctrl = self.controller
        steps = None if ctrl is None else ctrl.steps
        sample_ns, had_wheels = self.sim.step_sample()
        if ctrl is not None:
            estimate = self.sim.imu.estimate
            sent = ['imu/data'] if estimate is not None and math.isfinite(
                estimate.theta_rad) and math.isfinite(estimate.rate_rad_s) else []
            if had_wheels:
                sent.append('joint_states')
            self._wait_for(lambda: all(self._seen_ns[t] == sample_ns for t in sent))
            if ctrl.steps != steps:
                # The command of the last sample it stepped (a sample with a lost
                # half gets none).
                self._wait_for(lambda: self.sim.md25.last_cmd_sample_ns
                               == ctrl.pairing.last_computed_ns)
            else:
                self.unanswered += 1
        self.spin(0.0)
        truth = self.rig.true_state()
        self.trace.samples.append(Sample(truth.t_s, float(truth.q[2]), bool(truth.on_roller),
                                         tuple(self.rig.md25.motor_volts())))

    def run(self, duration_s, each_step=None):
        """Step for `duration_s` of simulated time, calling `each_step(t_s)` before each."""
        period = self.sim.period_s
        for _ in range(round(duration_s / period)):
            if each_step is not None:
                each_step(self.t_s)
            self.step()

    def close(self):
        """Destroy every node of the graph."""
        for node in reversed(self._nodes):
            try:
                self.executor.remove_node(node)
            except (KeyError, ValueError):
                pass
            node.destroy_node()
        self.executor.shutdown()
        gc.unfreeze()

    def __enter__(self):
        """Return the graph (closed on leaving the block)."""
        return self

    def __exit__(self, *exc_info):
        """Close the graph."""
        self.close()
