"""
Hardware-in-the-loop tests of the node graph: the real executables against `sim`.

Every test starts the installed executables as separate processes (through
`twowheel_bringup` or `bringup.ProcessSet`) on the test's own DDS domain and
checks them from a test node in that domain. The checks of one graph are
collected and reported together, so one failing check does not hide the others.

- lockstep `step` graph: topics, types, publishers and QoS match doc/interfaces.md;
  the robot stays upright and tracks the step sent on `wheel_trajectory` (ground
  truth from `sim/state`) with metrics within `MARGINS` of the headless runner's
  for the same seed and duration; a gain change takes effect (seen in
  balance_controller/state) and invalid values are refused with a reason
  (rcl_interfaces SetParameters); estop gives 0 V from the next control step on.
- real-time graph: cmd_vel drives the robot, a stale cmd_vel stops it, and after
  SIGKILL of balance_controller the sim's motor side reports 0 V within its
  command timeout.
- two namespaced robots: each runs on its own topics and clock; an estop of one
  leaves the other balancing.
- composed (`twowheel_bringup --composed`): the lockstep step graph and the robot
  graph on emulators again with every node in one process: the same node names,
  topics and parameters, and the same balance against the headless runner.
"""

import io
import math
import os
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import ParameterValue
from rcl_interfaces.srv import GetParameters
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros import bringup
from twowheel_ros.ros import graph
from twowheel_ros.ros.balance_controller_node import state_fields
from twowheel_ros.ros.infra.conversions import imu_estimate_msg
from twowheel_ros.ros.infra.conversions import stamp_from_ns
from twowheel_ros.ros.infra.conversions import stamp_to_ns
from twowheel_ros.ros.infra.conversions import wheel_cmd_sample_ns
from twowheel_ros.ros.infra.conversions import wheel_joint_state
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.wheel_trajectory_node import reference_points
from twowheel_ros.ros.wheel_trajectory_node import trajectory_msg
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.metrics import compute_metrics
from twowheel_ros.scenarios.runner import run_scenario

PERIOD_S = 0.005
# The paper: the target is reached "within less than 10 seconds" (step at 1 s).
STEP_RUN_S = 10.0
UPRIGHT_DEG = 10.0
REALTIME_TEST_RTF = 0.4
# cmd_vel drive: at the loop's 0.05 m/s^2 acceleration limit the 0.1 m/s command is
# reached after 2 s; the reference covers 0.2 m in the 3 s drive.
DRIVE_M_S = 0.1
DRIVE_S = 3.0
# Graph vs headless runner, same seed, same duration: |graph - headless| <= abs + rel
# * |headless|. In lockstep the controller balances on imu/data (tilt_source auto =
# imu), which is the runner's own estimate (test_hw_nodes checks the equality), so the
# graph runs the runner's computation sample for sample; the margin covers the graph
# log missing sample 0 (sent before the probe matched) and nothing else.
MARGINS = {
    'max_tilt_deg': (0.05, 0.02),
    'rms_tilt_deg': (0.05, 0.02),
    'tracking_rms_deg': (0.05, 0.02),
    'overshoot_pct': (1.0, 0.02),
    'settling_time_s': (0.05, 0.02),
}

# As deep as the writers of the recorded topics (qos.RECORDED_QOS): a probe that lags a
# lockstep graph on a loaded machine loses a sample only when the writer drops it too.
DEEP_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)

# doc/interfaces.md: topic -> (type, publishing node or None, best effort?)
SIM_GRAPH_TOPICS = {
    'joint_states': ('sensor_msgs/msg/JointState', 'sim', False),
    'md25/encoder_ticks': ('std_msgs/msg/Int32MultiArray', 'sim', True),
    'wheel_cmd': ('std_msgs/msg/Float64MultiArray', 'balance_controller', False),
    'imu/data_raw': ('sensor_msgs/msg/Imu', 'sim', True),
    'imu/data': ('sensor_msgs/msg/Imu', 'sim', True),
    'payload/target': ('std_msgs/msg/Float64', 'balance_controller', False),
    'payload/setpoint': ('std_msgs/msg/Float64', 'wheel_trajectory', False),
    'wheel_trajectory': ('trajectory_msgs/msg/JointTrajectory', 'wheel_trajectory', False),
    'cmd_vel': ('geometry_msgs/msg/Twist', None, False),
    'odom': ('nav_msgs/msg/Odometry', 'balance_controller', False),
    'diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'balance_controller', False),
    'clock': ('rosgraph_msgs/msg/Clock', 'sim', False),
    'sim/ground_truth': ('nav_msgs/msg/Odometry', 'sim', False),
    'sim/state': ('sensor_msgs/msg/JointState', 'sim', False),
    'sim/disturbance': ('geometry_msgs/msg/WrenchStamped', None, False),
}
SIM_GRAPH_SERVICES = {
    'balance_controller/enable': 'std_srvs/srv/SetBool',
    'balance_controller/estop': 'std_srvs/srv/Trigger',
    'md25_driver/reset_encoders': 'std_srvs/srv/Trigger',
    'linear_actuator/home': 'std_srvs/srv/Trigger',
}


# --- helpers ----------------------------------------------------------------------

class Bringup:
    """`twowheel_bringup` as a child process with its output collected."""

    def __init__(self, args, env):
        """Start bringup with `args` in `env`."""
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'twowheel_ros.ros.bringup', *args], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        self.lines = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self):
        """Return everything bringup and its children wrote so far."""
        return ''.join(self.lines)

    def stop(self, timeout_s=30.0):
        """SIGINT bringup (as Ctrl-C does) and return its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self._reader.join(timeout=5.0)
        return self.proc.returncode


class Probe:
    """The test node, its executor and what it has heard."""

    def __init__(self, context, namespace=''):
        """Create the test node in `context`; topics are read under `namespace`."""
        self.ns = graph.normalise_namespace(namespace)
        self.node = rclpy.create_node(f'hil_probe{self.ns.replace("/", "_")}',
                                      context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.sim_state = []     # (t_s, {joint: (pos, vel)})
        self.ctl_state = []     # {field: value}
        self.wheel_cmds = []    # (sample_t_s or None, left_v, right_v)
        self.diagnostics = []   # (t_s, name, message, {key: value})
        self._clients = {}
        self.odom = {}          # stamp ns -> (x_m, y_m, yaw_rad), both of them
        self.truth = {}
        self.node.create_subscription(Odometry, self.topic('odom'),
                                      lambda m: self._on_odometry(self.odom, m), DEEP_QOS)
        self.node.create_subscription(Odometry, self.topic('sim/ground_truth'),
                                      lambda m: self._on_odometry(self.truth, m), DEEP_QOS)
        # Deep queues: the probe must not lose samples while it is busy elsewhere.
        self.state_sub = self.node.create_subscription(
            JointState, self.topic('sim/state'), self._on_sim_state, DEEP_QOS)
        self.node.create_subscription(Float64MultiArray, self.topic('balance_controller/state'),
                                      lambda m: self.ctl_state.append(state_fields(m)),
                                      DEEP_QOS)
        self.node.create_subscription(Float64MultiArray, self.topic('wheel_cmd'),
                                      self._on_wheel_cmd, DEEP_QOS)
        self.node.create_subscription(DiagnosticArray, self.topic('diagnostics'),
                                      self._on_diagnostics, qos_for('diagnostics'))

    def topic(self, name):
        """Return the absolute name of a graph topic in this probe's namespace."""
        return f'{self.ns}/{name}'

    def _on_sim_state(self, msg):
        self.sim_state.append((stamp_to_ns(msg.header.stamp) * 1e-9,
                               dict(zip(msg.name, zip(msg.position, msg.velocity)))))

    @staticmethod
    def _on_odometry(table, msg):
        q = msg.pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q.w * q.y - q.z * q.x))))
        table[stamp_to_ns(msg.header.stamp)] = (msg.pose.pose.position.x,
                                                msg.pose.pose.position.y, yaw, pitch)

    def _on_wheel_cmd(self, msg):
        sample = wheel_cmd_sample_ns(msg)
        self.wheel_cmds.append((None if sample is None else sample * 1e-9,
                                msg.data[0], msg.data[1]))

    def _on_diagnostics(self, msg):
        t_s = stamp_to_ns(msg.header.stamp) * 1e-9
        for status in msg.status:
            self.diagnostics.append((t_s, status.name, status.message,
                                     {kv.key: kv.value for kv in status.values}))

    def sim_time(self):
        """Return the newest sim/state stamp (s), or -1 before any."""
        return self.sim_state[-1][0] if self.sim_state else -1.0

    def spin_until(self, predicate, timeout_s):
        """Spin until predicate() is true or timeout_s wall seconds pass; return it."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def spin_for_sim(self, duration_s, timeout_s):
        """Spin until the sim time advanced by duration_s; return True if it did."""
        target = max(self.sim_time(), 0.0) + duration_s
        return self.spin_until(lambda: self.sim_time() >= target, timeout_s)

    def call(self, srv_type, name, request, timeout_s=10.0):
        """Call a service in this namespace and return the response (None on timeout)."""
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, self.topic(name))
        if not self.spin_until(client.service_is_ready, timeout_s):
            return None
        future = client.call_async(request)
        self.spin_until(future.done, timeout_s)
        return future.result() if future.done() else None

    def get_param(self, node_name, name):
        """Return the value of a parameter of a graph node (via GetParameters)."""
        request = GetParameters.Request(names=[name])
        response = self.call(GetParameters, f'{node_name}/get_parameters', request)
        assert response is not None, f'no answer from {node_name}/get_parameters'
        return parameter_value(response.values[0])

    def set_param(self, node_name, name, value):
        """Set one parameter of a graph node; return its SetParametersResult."""
        request = SetParameters.Request(parameters=[Parameter(name=name,
                                                              value=to_parameter(value))])
        response = self.call(SetParameters, f'{node_name}/set_parameters', request)
        assert response is not None, f'no answer from {node_name}/set_parameters'
        return response.results[0]

    def close(self):
        """Destroy the node and the executor."""
        self.executor.shutdown()
        self.node.destroy_node()


def to_parameter(value):
    """Return a ParameterValue for a Python value (bool, float, str, list of floats)."""
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                          double_array_value=[float(v) for v in value])


def parameter_value(value):
    """Return the Python value of a ParameterValue."""
    kinds = {ParameterType.PARAMETER_BOOL: 'bool_value',
             ParameterType.PARAMETER_DOUBLE: 'double_value',
             ParameterType.PARAMETER_INTEGER: 'integer_value',
             ParameterType.PARAMETER_STRING: 'string_value',
             ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value'}
    return getattr(value, kinds[value.type])


def graph_log(probe, scenario):
    """Return the run-log columns metrics.compute_metrics needs, from the graph's topics."""
    # The sim re-publishes a sample it got no answer for (sample 0 until the trajectory
    # is in, for one): one row per stamp.
    rows = []
    for t, joints in probe.sim_state:
        if t <= scenario.duration_s + 1e-9 and (not rows or t > rows[-1][0]):
            rows.append((t, joints))
    t = np.array([r[0] for r in rows])
    ref_pos, _ = scenario.wheel_reference.sample_many(t)
    est = {round(s['t_s'] / PERIOD_S): s['tilt_rad'] for s in probe.ctl_state}
    nan = np.full(t.size, np.nan)
    return {
        't_s': t,
        'true_left_rad': np.array([r[1]['left_wheel_joint'][0] for r in rows]),
        'true_right_rad': np.array([r[1]['right_wheel_joint'][0] for r in rows]),
        'ref_left_rad': ref_pos[:, 0], 'ref_right_rad': ref_pos[:, 1],
        'true_theta_rad': np.array([r[1]['body_pitch_joint'][0] for r in rows]),
        'true_payload_m': np.array([r[1]['payload_joint'][0] for r in rows]),
        'est_theta_rad': np.array([est.get(round(x / PERIOD_S), np.nan) for x in t]),
        'naive_theta_rad': nan, 'payload_target_m': np.zeros(t.size),
        # sim/state has no roller flag: a fall shows as the tilt (checked separately)
        'on_roller': np.zeros(t.size), 'roller_contact_s': nan, 'energy_j': nan,
        'lost_steps': nan,
    }


def overlay(tmp_path, sections):
    """Write a parameter file with `/**/<node>` sections and return its path."""
    lines = []
    for node_name, values in sections.items():
        lines.append(f'/**/{node_name}:')
        lines.append('  ros__parameters:')
        for key, value in values.items():
            text = ('true' if value else 'false') if isinstance(value, bool) else repr(value)
            lines.append(f'    {key}: {text}')
    path = tmp_path / f'overlay_{len(list(tmp_path.iterdir()))}.yaml'
    path.write_text('\n'.join(lines) + '\n')
    return str(path)


def check(problems, ok, message):
    """Record `message` when `ok` is false (the graph's checks are reported together)."""
    if not ok:
        problems.append(message)
    return ok


# --- the lockstep step graph ---------------------------------------------------------

def _check_topics(probe, problems):
    want = {f'/{name}' for name in SIM_GRAPH_TOPICS}

    def discovered():
        return want <= {name for name, _ in probe.node.get_topic_names_and_types()}

    seen = probe.spin_until(discovered, 20.0)
    missing = want - {n for n, _ in probe.node.get_topic_names_and_types()}
    check(problems, seen, f'topics never appeared: {sorted(missing)}')

    def named():
        # A topic name shows up with its first endpoint (often a subscriber): wait until
        # each expected publisher itself is discovered, under its node name.
        return all(spec[1] in {info.node_name
                               for info in probe.node.get_publishers_info_by_topic(f'/{name}')}
                   for name, spec in SIM_GRAPH_TOPICS.items() if spec[1] is not None)

    probe.spin_until(named, 20.0)
    types = dict(probe.node.get_topic_names_and_types())
    for name, (msg_type, publisher, best_effort) in SIM_GRAPH_TOPICS.items():
        got = types.get(f'/{name}', [])
        check(problems, got == [msg_type], f'/{name}: types {got}, want [{msg_type}]')
        infos = probe.node.get_publishers_info_by_topic(f'/{name}')
        if publisher is not None:
            names = sorted({info.node_name for info in infos})
            check(problems, publisher in names, f'/{name}: publishers {names}, want {publisher}')
            want_rel = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
            for info in infos:
                if info.node_name == publisher:
                    check(problems, info.qos_profile.reliability == want_rel,
                          f'/{name}: {publisher} publishes {info.qos_profile.reliability}')

    def served():
        names = {name for name, _ in probe.node.get_service_names_and_types()}
        return all(f'/{name}' in names for name in SIM_GRAPH_SERVICES)

    probe.spin_until(served, 20.0)
    services = dict(probe.node.get_service_names_and_types())
    for name, srv_type in SIM_GRAPH_SERVICES.items():
        check(problems, services.get(f'/{name}') == [srv_type],
              f'/{name}: service types {services.get(f"/{name}")}, want [{srv_type}]')


def _check_against_headless(probe, controller, problems):
    params = default_vehicle_params()
    scenario = build_scenario('step', params, duration_s=STEP_RUN_S)
    cols = graph_log(probe, scenario)
    t = cols['t_s']
    # sample 0 (the initial state) may go out before the probe matched: from 0 or 1 on
    check(problems, t.size > 0 and t[0] <= PERIOD_S + 1e-9 and t[-1] >= STEP_RUN_S - 1e-9,
          f'sim/state covers {t[:1]}..{t[-1:]} s, want 0..{STEP_RUN_S} s')
    gaps = np.diff(t)
    check(problems, gaps.size > 0 and np.allclose(gaps, PERIOD_S, atol=1e-6),
          f'sim/state not one sample per control period: steps {np.unique(np.round(gaps, 6))}')
    graph_m = compute_metrics(cols, scenario, controller, 'realistic', 0)
    head = run_scenario(scenario, params, controller=controller, io='rig', seed=0)
    head_m = head.metrics
    max_tilt = graph_m['max_tilt_deg']
    check(problems, max_tilt < UPRIGHT_DEG,
          f'graph: robot not upright, max tilt {max_tilt:.1f} deg (limit {UPRIGHT_DEG})')
    check(problems, not head.tripped,
          f'headless runner fell too ({head.trip_reason}): the core does not balance')
    # Settling within the band is a control target of doc/control.md (scored by
    # bench/experiments/bench_scenarios.py); the graph must reproduce the headless verdict.
    check(problems, (graph_m['settling_time_s'] is None) == (head_m['settling_time_s'] is None),
          f'graph settling {graph_m["settling_time_s"]}, headless {head_m["settling_time_s"]}')
    for key, (absolute, relative) in MARGINS.items():
        g, h = graph_m[key], head_m[key]
        if g is None or h is None:
            check(problems, g is None and h is None, f'{key}: graph {g}, headless {h}')
            continue
        check(problems, abs(g - h) <= absolute + relative * abs(h),
              f'{key}: graph {g:.3f} vs headless {h:.3f} (margin {absolute} + '
              f'{relative:.0%})')
    return graph_m, head_m


def _check_odometry(probe, problems):
    # odom (encoder + estimated tilt) against the truth at the same stamps: the step
    # turns the robot on the spot by 2 Rw 5 deg / H of yaw
    common = sorted(set(probe.odom) & set(probe.truth))
    # Only while upright: once on a roller the wheels slide and no odometry can follow.
    fallen = [k for k in common if abs(probe.truth[k][3]) > math.radians(UPRIGHT_DEG)]
    if fallen:
        common = [k for k in common if k < fallen[0]]
    if not check(problems, len(common) > 100, f'{len(common)} odom samples with a truth'):
        return
    worst = max(abs(math.remainder(probe.odom[k][2] - probe.truth[k][2], math.tau))
                for k in common)
    final_yaw = probe.truth[common[-1]][2]
    check(problems, abs(final_yaw) > math.radians(2.0),
          f'the step did not turn the robot: yaw {math.degrees(final_yaw):.2f} deg')
    check(problems, worst <= math.radians(0.5) + 0.05 * abs(final_yaw),
          f'odom yaw off the truth by up to {math.degrees(worst):.2f} deg')
    drift = max(math.hypot(probe.odom[k][0] - probe.truth[k][0],
                           probe.odom[k][1] - probe.truth[k][1]) for k in common)
    check(problems, drift < 0.01, f'odom position off the truth by up to {drift:.4f} m')


def _check_parameters(probe, controller, problems):
    before = probe.ctl_state[-1]
    if controller == 'paper_pd':
        name = 'pd_tilt_kd'
        old = probe.get_param('balance_controller', name)
        new = old * 1.1
        want = new
    else:
        name = 'lqr_tilt_kd'
        old = probe.get_param('balance_controller', name)
        new = [v * 1.1 for v in old]
        want = None   # the scheduled gain at the present stroke
    result = probe.set_param('balance_controller', name, new)
    check(problems, result.successful, f'valid {name} change refused: {result.reason}')
    if want is None:
        want = before['gain_tilt_kd'] * 1.1
    changed = probe.spin_until(
        lambda: math.isclose(probe.ctl_state[-1]['gain_tilt_kd'], want, rel_tol=1e-6), 10.0)
    check(problems, changed,
          f'{name} change not in effect: state gain_tilt_kd {probe.ctl_state[-1]["gain_tilt_kd"]}'
          f', want {want} (was {before["gain_tilt_kd"]})')
    # A number beyond its descriptor's range is refused by rclpy itself, naming the
    # parameter, the range (max_volts: up to the battery's 12 V) and the value.
    for bad_name, bad_value, reason in (
            ('max_volts', 100.0, '12.0'),
            ('controller', 'pid', 'paper_pd'),
            ('pd_tilt_kp', float('nan'), 'nan')):
        previous = probe.get_param('balance_controller', bad_name)
        result = probe.set_param('balance_controller', bad_name, bad_value)
        check(problems, not result.successful, f'invalid {bad_name}={bad_value} accepted')
        check(problems, reason in result.reason,
              f'{bad_name}={bad_value} refused without the reason: {result.reason!r}')
        now = probe.get_param('balance_controller', bad_name)
        check(problems, now == previous or (isinstance(now, float) and math.isnan(previous)
                                            and math.isnan(now)),
              f'{bad_name} changed to {now} although refused')


def _check_estop(probe, problems, spin=None, next_step=True):
    """
    Estop the robot of `probe`; check 0 V from then on (from the next step if `next_step`).

    The next-step check needs the state of the sample just before the estop. A probe
    that lags a lockstep graph on a loaded machine can lose that one from its reader's
    history for good, so a test that only needs the latch passes `next_step=False`.
    """
    spin = spin or probe.spin_until
    response = probe.call(Trigger, 'balance_controller/estop', Trigger.Request())
    check(problems, response is not None and response.success,
          f'{probe.ns} estop failed: {response}')
    # The probe's view may lag the graph: wait for the estop to show, then a bit more.
    spin(lambda: any(s['estopped'] == 1.0 for s in probe.ctl_state[-50:]), 20.0)
    t_seen = probe.sim_time()
    spin(lambda: probe.sim_time() >= t_seen + 0.1, 20.0)

    def sample_before_first_estopped_is_here():
        # On a loaded machine DDS loses a message now and then and repairs it after its
        # next heartbeat (seconds later, out of order): wait for the repair.
        samples = {round(st['t_s'] / PERIOD_S): st['estopped'] for st in probe.ctl_state}
        stopped = [k for k, e in samples.items() if e == 1.0]
        return bool(stopped) and min(stopped) - 1 in samples

    if next_step:
        spin(sample_before_first_estopped_is_here, 15.0)
    states = sorted(probe.ctl_state, key=lambda st: st['t_s'])
    first = next((i for i, s in enumerate(states) if s['estopped'] == 1.0), None)
    if not check(problems, first is not None,
                 f'no estopped state after the estop call ({len(states)} states, last '
                 f'{[(s["t_s"], s["estopped"]) for s in states[-3:]]}, sim {probe.sim_time()})'):
        return
    t_stop = states[first]['t_s']
    check(problems, not next_step or (
        first > 0 and states[first - 1]['estopped'] == 0.0
        and math.isclose(t_stop - states[first - 1]['t_s'], PERIOD_S, abs_tol=1e-6)),
        'estop did not take effect at the next control step: states around it '
        f'{[(s["t_s"], s["estopped"]) for s in states[max(first - 3, 0):first + 2]]}')
    after = [s for s in states if s['t_s'] >= t_stop]
    check(problems, all(s['estopped'] == 1.0 and s['volts_l'] == 0.0 and s['volts_r'] == 0.0
                        for s in after), 'nonzero volts after the estop')
    # wheel_cmd comes from another publisher than the state: on a loaded machine it can
    # arrive later, so wait for the commands of the estopped samples themselves.
    spin(lambda: any(c[0] is not None and c[0] >= t_stop + 0.05 for c in probe.wheel_cmds),
         20.0)
    cmds = [c for c in probe.wheel_cmds if c[0] is not None and c[0] >= t_stop - 1e-9]
    check(problems, cmds and all(c[1] == 0.0 and c[2] == 0.0 for c in cmds),
          f'wheel_cmd after the estop not 0 V: {cmds[:3]}')


def _send_step(probe, problems):
    """Publish the step scenario on wheel_trajectory once the controller listens."""
    scenario = build_scenario('step', default_vehicle_params(), duration_s=STEP_RUN_S)
    pub = probe.node.create_publisher(JointTrajectory, probe.topic('wheel_trajectory'),
                                      qos_for('wheel_trajectory'))
    check(problems, probe.spin_until(lambda: pub.get_subscription_count() > 0, 20.0),
          'balance_controller never subscribed to wheel_trajectory')
    # the sim holds time at 0 until the controller answers: be listening before that
    check(problems, probe.spin_until(lambda: probe.state_sub.get_publisher_count() > 0, 20.0),
          'sim/state never matched')
    check(problems, probe.sim_time() <= 0.0,
          f'sim time {probe.sim_time()} s before the trajectory (wait_for_trajectory)')
    times, pos, rates = reference_points(scenario.wheel_reference, 0.02)
    # stamp 0: "start now", i.e. at the controller's first step (t = 0 of the sim)
    pub.publish(trajectory_msg(stamp_from_ns(0), times, pos, rates))


@pytest.mark.parametrize('composed', [False, True], ids=['processes', 'composed'])
def test_lockstep_step_graph(ros_env, ros_context, tmp_path, composed):
    files = overlay(tmp_path, {
        'balance_controller': {'wait_for_trajectory': True},
        'wheel_trajectory': {'scenario': ''},
    })
    # --scenario '': wheel_trajectory runs, publishing nothing, so the whole graph's
    # topics are checked; the test sends the step itself.
    graph_proc = Bringup(['--sim', '--lockstep', '--scenario', '', '--params', files]
                         + (['--composed'] if composed else []), ros_env)
    probe = Probe(ros_context)
    problems = []
    try:
        _check_topics(probe, problems)
        _send_step(probe, problems)
        ran = probe.spin_until(lambda: probe.sim_time() >= STEP_RUN_S, 60.0)
        assert ran, f'sim time reached only {probe.sim_time()} s\n{graph_proc.output}'
        controller = probe.get_param('balance_controller', 'controller')
        graph_m, head_m = _check_against_headless(probe, controller, problems)
        print(f'step {STEP_RUN_S} s, {controller}, seed 0: graph vs headless '
              + ', '.join(f'{k} {graph_m[k]} / {head_m[k]}' for k in MARGINS))
        _check_odometry(probe, problems)
        _check_parameters(probe, controller, problems)
        _check_estop(probe, problems)
    finally:
        probe.close()
        code = graph_proc.stop()
        print(graph_proc.output[-6000:])
    check(problems, code == 0, f'bringup exit status {code} after SIGINT')
    assert not problems, '\n'.join(problems)


# --- real time: cmd_vel, stale cmd_vel, a killed controller ------------------------

def _travel(probe, radius_m):
    """Return [(t_s, axle travel m, axle speed m/s)] from sim/state's true wheel angles."""
    rows = []
    for t_s, joints in probe.sim_state:
        (left, left_rate), (right, right_rate) = (joints['left_wheel_joint'],
                                                  joints['right_wheel_joint'])
        rows.append((t_s, radius_m * 0.5 * (left + right),
                     radius_m * 0.5 * (left_rate + right_rate)))
    return rows


def _mean_speed(rows, t_from, t_to):
    v = [row[2] for row in rows if t_from <= row[0] <= t_to]
    return float(np.mean(v)) if v else math.nan


def _travel_at(rows, t_s):
    before = [row for row in rows if row[0] <= t_s]
    return before[-1][1] if before else math.nan


def test_realtime_cmd_vel_and_controller_kill(ros_env, ros_context, tmp_path):
    command_timeout = 0.25
    radius = default_vehicle_params().wheel_radius
    files = [graph.default_params_file('sim'), overlay(tmp_path, {
        # Slower than real time: the 2 cores are shared (load 5-8 while this was
        # written) and at 1.0 the graph misses samples and falls (bench_graph.py has
        # the numbers); in simulated time the loop still runs at 200 Hz.
        'sim': {'command_timeout': command_timeout, 'diagnostics_period': 0.1,
                'real_time_factor': REALTIME_TEST_RTF}})]
    commands = bringup.build_commands('sim', files, trajectory=False)
    log = io.StringIO()
    children = bringup.ProcessSet(commands, env=ros_env, out=log, grace_s=5.0)
    probe = Probe(ros_context)
    cmd_pub = probe.node.create_publisher(Twist, '/cmd_vel', qos_for('cmd_vel'))
    problems = []
    try:
        children.start()
        assert probe.spin_until(lambda: probe.sim_time() >= 0.5, 30.0), 'sim did not run'
        # drive forward for DRIVE_S of sim time
        t0 = probe.sim_time()
        drive = Twist()
        drive.linear.x = DRIVE_M_S
        while probe.sim_time() < t0 + DRIVE_S:
            cmd_pub.publish(drive)
            probe.spin_for_sim(0.05, 5.0)
        t1 = probe.sim_time()
        rows = _travel(probe, radius)
        moved = _travel_at(rows, t1) - _travel_at(rows, t0)
        ctl_diag = [d[2] for d in probe.diagnostics if 'control loop' in d[1]][-1:]
        check(problems, moved > 0.05,
              f'cmd_vel {DRIVE_M_S} m/s for {DRIVE_S} s moved the robot {moved:.3f} m '
              f'(controller: {ctl_diag})')
        speed = _mean_speed(rows, t1 - 0.5, t1)
        check(problems, speed > 0.5 * DRIVE_M_S, f'speed at the end of the drive {speed:.3f} m/s')
        # no more cmd_vel: stale after reference_timeout_s, then braked to a stop
        probe.spin_for_sim(3.0, 30.0)
        t2 = probe.sim_time()
        rest = _mean_speed(_travel(probe, radius), t2 - 0.5, t2)
        # the reference stops (the controller dropped the stale command and braked) and
        # the robot with it, up to its balancing sway
        ref_rates = [(st['ref_l_rate'], st['ref_r_rate']) for st in probe.ctl_state[-20:]]
        check(problems, ref_rates and all(r == (0.0, 0.0) for r in ref_rates),
              f'stale cmd_vel: the wheel reference still moves: {ref_rates[-3:]}')
        check(problems, abs(rest) < 0.1, f'stale cmd_vel: still moving at {rest:.3f} m/s')
        tilt = max(abs(j['body_pitch_joint'][0]) for _, j in probe.sim_state)
        check(problems, math.degrees(tilt) < UPRIGHT_DEG,
              f'fell while driving: max tilt {math.degrees(tilt):.1f} deg')
        # kill the controller: the motor side must go to 0 V within its timeout
        timeouts_before = [d for d in probe.diagnostics
                           if 'command timeout' in d[2] and d[0] > t0]
        check(problems, not timeouts_before, f'command timeouts while balancing: '
                                             f'{timeouts_before[:2]}')
        os.kill(children.pids['balance_controller'], signal.SIGKILL)
        t_kill = probe.sim_time()
        seen = probe.spin_until(
            lambda: any('command timeout' in d[2] and d[0] > t_kill for d in probe.diagnostics),
            20.0)
        if check(problems, seen, 'no command timeout reported after the controller died'):
            # The probe's view lags the graph (and loses what a killed writer had not
            # delivered), so the timing is the motor side's own: the command age and
            # the volts it reports at the timeout.
            t_s, _, _, values = next(d for d in probe.diagnostics
                                     if 'command timeout' in d[2] and d[0] > t_kill)
            age = float(values['command_age_s'])
            check(problems, age <= command_timeout + 2 * PERIOD_S,
                  f'motor side went to 0 V {age:.3f} s after the last command (timeout '
                  f'{command_timeout} s)')
            check(problems, float(values['volts_left']) == 0.0
                  and float(values['volts_right']) == 0.0,
                  f'motor side volts at the timeout: {values["volts_left"]}, '
                  f'{values["volts_right"]}')
    finally:
        probe.close()
        codes = children.stop()
        # shown by pytest when the test fails
        print(log.getvalue()[-6000:])
    check(problems, codes.get('sim') == 0, f'sim exit status {codes.get("sim")}')
    assert not problems, '\n'.join(problems)


# --- two robots side by side -------------------------------------------------------------

def test_two_namespaced_robots(ros_env, ros_context):
    robots = {ns: Bringup(['--sim', '--lockstep', '--no-trajectory', '--namespace', ns],
                          ros_env) for ns in ('r1', 'r2')}
    probes = {ns: Probe(ros_context, ns) for ns in robots}
    problems = []

    def spin_all(predicate, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not predicate():
            for p in probes.values():
                p.executor.spin_once(timeout_sec=0.01)
        return predicate()

    try:
        ran = spin_all(lambda: all(p.sim_time() >= 1.0 for p in probes.values()), 60.0)
        assert ran, {ns: p.sim_time() for ns, p in probes.items()}
        names = {name for name, _ in probes['r1'].node.get_topic_names_and_types()}
        for topic in ('wheel_cmd', 'joint_states', 'imu/data', 'sim/state', 'clock', 'odom'):
            check(problems, f'/r1/{topic}' in names and f'/r2/{topic}' in names,
                  f'{topic} missing in a namespace')
            check(problems, f'/{topic}' not in names, f'/{topic} outside the namespaces')

        # discovery is asynchronous: the probe may learn of the controller after the sim did
        def wheel_cmd_publishers():
            return {ns: len(p.node.get_publishers_info_by_topic(f'/{ns}/wheel_cmd'))
                    for ns, p in probes.items()}

        spin_all(lambda: set(wheel_cmd_publishers().values()) == {1}, 20.0)
        for ns, count in wheel_cmd_publishers().items():
            check(problems, count == 1, f'/{ns}/wheel_cmd has {count} publishers')
        # estop robot 1 only: robot 2 keeps running, not estopped
        n2 = len(probes['r2'].wheel_cmds)
        _check_estop(probes['r1'], problems, spin=spin_all, next_step=False)
        spin_all(lambda: probes['r2'].sim_time() >= probes['r1'].sim_time(), 30.0)
        check(problems, len(probes['r2'].wheel_cmds) > n2,
              'r2 stopped commanding after r1 was estopped')
        check(problems, all(st['estopped'] == 0.0 for st in probes['r2'].ctl_state),
              "r1's estop reached r2")
        for ns, p in probes.items():
            tilts = [(t, abs(j['body_pitch_joint'][0])) for t, j in p.sim_state]
            worst = max(tilts, key=lambda row: row[1])
            diag = [d[2] for d in p.diagnostics if 'control loop' in d[1]][-1:]
            check(problems, ns == 'r1' or math.degrees(worst[1]) < UPRIGHT_DEG,
                  f'{ns} not upright: max tilt {math.degrees(worst[1]):.1f} deg at '
                  f'{worst[0]:.3f} s (controller: {diag})')
    finally:
        for p in probes.values():
            p.close()
        codes = {ns: b.stop() for ns, b in robots.items()}
        for ns, b in robots.items():
            print(f'--- {ns} ---\n{b.output[-3000:]}')
    check(problems, codes == {'r1': 0, 'r2': 0}, f'bringup exit statuses {codes}')
    assert not problems, '\n'.join(problems)


@pytest.fixture(autouse=True)
def _no_stray_children():
    """Fail a test that leaves a child of this process running."""
    yield
    mine = [pid for pid in os.listdir('/proc') if pid.isdigit()]
    strays = []
    for pid in mine:
        try:
            with open(f'/proc/{pid}/stat') as stream:
                fields = stream.read().rsplit(')', 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == os.getpid() and fields[0] not in ('Z', 'X'):
            strays.append(pid)
    assert not strays, f'child processes left running: {strays}'


# --- balance_controller against scripted samples (no physics) ---------------------

class ScriptedSensors:
    """Publish hand-made samples to a real balance_controller and collect its answers."""

    def __init__(self, probe):
        """Create the sensor publishers on the probe's node."""
        node = probe.node
        self.probe = probe
        self.joints = node.create_publisher(JointState, '/joint_states', qos_for('joint_states'))
        self.imu = node.create_publisher(Imu, '/imu/data', qos_for('imu/data'))
        self.traj = node.create_publisher(JointTrajectory, '/wheel_trajectory',
                                          qos_for('wheel_trajectory'))
        self.targets = []
        node.create_subscription(Float64, '/payload/target',
                                 lambda m: self.targets.append(m.data), DEEP_QOS)

    def ready(self):
        """Return True once the controller listens to all three inputs."""
        pubs = (self.joints, self.imu, self.traj)
        return all(pub.get_subscription_count() > 0 for pub in pubs)

    def wheels(self, t_s, angle_rad=0.0):
        """Publish the wheels joint_states of sample t_s."""
        self.joints.publish(wheel_joint_state(stamp_from_ns(round(t_s * 1e9)),
                                              (angle_rad, angle_rad), (0.0, 0.0)))

    def tilt(self, t_s, theta_rad=0.0):
        """Publish the imu/data of sample t_s."""
        self.imu.publish(imu_estimate_msg(stamp_from_ns(round(t_s * 1e9)), 'imu_link',
                                          theta_rad, 0.0, 1e-6, 1e-4, (0.0, 0.0, 9.81), 1e-3))

    def sample(self, t_s, theta_rad=0.0):
        """Publish a complete sample."""
        self.wheels(t_s)
        self.tilt(t_s, theta_rad)

    def answers(self, t_s):
        """Return the wheel_cmds received so far for sample t_s."""
        return [c for c in self.probe.wheel_cmds
                if c[0] is not None and abs(c[0] - t_s) < 1e-9]


def test_controller_lockstep_protocol_services_and_parameters(ros_env, ros_context):
    spec = next(s for s in graph.nodes('sim') if s.name == 'balance_controller')
    argv = bringup.resolve_command(spec) + [
        '--ros-args', '-p', 'lockstep:=true', '-p', 'wait_for_trajectory:=true',
        '-p', 'controller:=paper_pd', '-p', 'tilt_source:=imu']
    log = io.StringIO()
    children = bringup.ProcessSet([('balance_controller', argv)], env=ros_env, out=log)
    probe = Probe(ros_context)
    sensors = ScriptedSensors(probe)
    problems = []
    t0 = 100.0
    try:
        children.start()
        assert probe.spin_until(sensors.ready, 30.0), 'controller never subscribed'
        # no answer before a trajectory (the lockstep sim then holds time at 0)
        # (sent twice, as the sim re-offers it: imu/data is best effort)
        for _ in range(2):
            sensors.sample(t0)
            probe.spin_until(lambda: probe.wheel_cmds, 0.5)
        check(problems, not probe.wheel_cmds, f'answered before the trajectory: '
                                              f'{probe.wheel_cmds}')
        scenario = build_scenario('step', default_vehicle_params(), duration_s=2.0)
        sensors.traj.publish(trajectory_msg(stamp_from_ns(0),
                                            *reference_points(scenario.wheel_reference, 0.02)))
        check(problems, probe.spin_until(lambda: sensors.answers(t0), 5.0),
              'the waiting sample was not answered once the trajectory came')
        # one answer per sample, at the sample's stamp; payload/target comes with it
        t1 = t0 + PERIOD_S
        sensors.sample(t1, theta_rad=0.01)
        check(problems, probe.spin_until(lambda: sensors.answers(t1), 5.0), 'no answer to t1')
        probe.spin_until(lambda: len(probe.ctl_state) >= 2, 5.0)
        steps = len(probe.ctl_state)
        first = sensors.answers(t1)[0]
        check(problems, first[1] != 0.0, f'a tilted sample got {first[1]} V (paper_pd)')
        check(problems, sensors.targets, 'no payload/target published')
        # a re-sent sample gets the same command again, without a second step
        sensors.sample(t1, theta_rad=0.01)
        probe.spin_until(lambda: len(sensors.answers(t1)) >= 2, 5.0)
        again = sensors.answers(t1)
        check(problems, len(again) == 2 and again[1] == again[0],
              f're-sent sample answered with {again}')
        probe.spin_until(lambda: False, 0.3)
        check(problems, len(probe.ctl_state) == steps,
              f'a re-sent sample made a second step ({len(probe.ctl_state)} states)')
        # halves of different samples are not a sample
        t2 = t1 + PERIOD_S
        sensors.wheels(t2)
        sensors.tilt(t1)
        probe.spin_until(lambda: sensors.answers(t2), 1.0)
        check(problems, not sensors.answers(t2), 'answered a sample without its imu/data')
        sensors.tilt(t2)
        check(problems, probe.spin_until(lambda: sensors.answers(t2), 5.0),
              'no answer once the sample was complete')
        # enable off: 0 V from the next sample on; on again: commanding
        response = probe.call(SetBool, 'balance_controller/enable', SetBool.Request(data=False))
        check(problems, response is not None and response.success, 'enable(false) failed')
        t3 = t2 + PERIOD_S
        sensors.sample(t3, theta_rad=0.01)
        probe.spin_until(lambda: sensors.answers(t3), 5.0)
        check(problems, [c[1:] for c in sensors.answers(t3)] == [(0.0, 0.0)],
              f'disabled controller commanded {sensors.answers(t3)}')
        response = probe.call(SetBool, 'balance_controller/enable', SetBool.Request(data=True))
        t4 = t3 + PERIOD_S
        sensors.sample(t4, theta_rad=0.01)
        probe.spin_until(lambda: sensors.answers(t4), 5.0)
        check(problems, sensors.answers(t4) and sensors.answers(t4)[0][1] != 0.0,
              f're-enabled controller commanded {sensors.answers(t4)}')
        # parameters: node settings are read-only, loop tunables validated
        result = probe.set_param('balance_controller', 'rate', 100.0)
        check(problems, not result.successful and 'read-only' in result.reason,
              f'rate change: {result.successful} {result.reason!r}')
        result = probe.set_param('balance_controller', 'pd_tilt_kp', 'stiff')
        check(problems, not result.successful, 'a string gain was accepted')
        result = probe.set_param('balance_controller', 'pd_tilt_kp', 200.0)
        check(problems, result.successful, f'pd_tilt_kp 200 refused: {result.reason}')
        t5 = t4 + PERIOD_S
        sensors.sample(t5, theta_rad=0.01)
        probe.spin_until(lambda: probe.ctl_state and probe.ctl_state[-1]['t_s'] >= t5, 5.0)
        check(problems, probe.ctl_state and probe.ctl_state[-1]['gain_tilt_kp'] == 200.0,
              f'pd_tilt_kp not in force: {probe.ctl_state[-1:]}')
    finally:
        probe.close()
        codes = children.stop()
        print(log.getvalue()[-4000:])
    check(problems, codes == {'balance_controller': 0}, f'exit status {codes}')
    assert not problems, '\n'.join(problems)


# --- the robot variant on emulated devices -------------------------------------------

ROBOT_PUBLISHERS = {
    'joint_states': {'md25_driver', 'linear_actuator'},
    'md25/encoder_ticks': {'md25_driver'},
    'imu/data_raw': {'sca3000_imu'},
    'imu/data': {'sca3000_imu'},
    'wheel_cmd': {'balance_controller'},
    'payload/target': {'balance_controller'},
    'odom': {'balance_controller'},
}


@pytest.mark.parametrize('composed', [False, True], ids=['processes', 'composed'])
def test_robot_variant_wiring_on_emulators(ros_env, ros_context, tmp_path, composed):
    files = overlay(tmp_path, {name: {'transport': 'emulator'}
                               for name in ('md25_driver', 'sca3000_imu', 'linear_actuator')})
    graph_proc = Bringup(['--params', files, '--no-trajectory']
                         + (['--composed'] if composed else []), ros_env)
    probe = Probe(ros_context)
    problems = []

    def wired():
        return all(want <= {i.node_name for i in
                            probe.node.get_publishers_info_by_topic(f'/{topic}')}
                   for topic, want in ROBOT_PUBLISHERS.items())

    try:
        check(problems, probe.spin_until(wired, 30.0), 'robot graph not wired: ' + str({
            topic: sorted(i.node_name for i in
                          probe.node.get_publishers_info_by_topic(f'/{topic}'))
            for topic in ROBOT_PUBLISHERS}))
        check(problems, probe.spin_until(lambda: len(probe.wheel_cmds) > 20, 20.0),
              f'{len(probe.wheel_cmds)} wheel_cmds from the controller on the timer')
        for topic in ('/sim/state', '/clock', '/sim/ground_truth'):
            pubs = probe.node.get_publishers_info_by_topic(topic)
            check(problems, not pubs, f'{topic} published in the robot graph by '
                                      f'{[i.node_name for i in pubs]}')
    finally:
        probe.close()
        code = graph_proc.stop()
        print(graph_proc.output[-6000:])
    check(problems, code == 0, f'bringup exit status {code} after SIGINT')
    assert not problems, '\n'.join(problems)


# --- wheel_trajectory as a process ------------------------------------------------------

def test_wheel_trajectory_streams_its_scenarios(ros_env, ros_context):
    spec = next(s for s in graph.nodes('sim') if s.name == 'wheel_trajectory')
    base = bringup.resolve_command(spec) + ['--ros-args', '-p', 'start_delay:=0.0']
    commands = [('payload', base + ['-p', 'scenario:=payload', '-r', '__ns:=/a']),
                ('drive', base + ['-p', 'scenario:=drive', '-r', '__ns:=/b'])]
    log = io.StringIO()
    children = bringup.ProcessSet(commands, env=ros_env, out=log)
    node = rclpy.create_node('traj_probe', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    got = {'traj_a': [], 'traj_b': [], 'setpoint_a': [], 'cmd_b': []}
    node.create_subscription(JointTrajectory, '/a/wheel_trajectory', got['traj_a'].append,
                             qos_for('wheel_trajectory'))
    node.create_subscription(JointTrajectory, '/b/wheel_trajectory', got['traj_b'].append,
                             qos_for('wheel_trajectory'))
    node.create_subscription(Float64, '/a/payload/setpoint',
                             lambda m: got['setpoint_a'].append(m.data), DEEP_QOS)
    node.create_subscription(Twist, '/b/cmd_vel', lambda m: got['cmd_b'].append(m.linear.x),
                             DEEP_QOS)
    problems = []
    try:
        children.start()
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not (
                got['traj_a'] and got['traj_b'] and got['setpoint_a']
                and max(got['setpoint_a']) > 0.005 and max(got['cmd_b'], default=0) > 0.0):
            executor.spin_once(timeout_sec=0.05)
        check(problems, len(got['traj_a']) == 1 and len(got['traj_a'][0].points) == 2,
              f'payload scenario trajectory: {[len(t.points) for t in got["traj_a"]]} points '
              '(want one still-standing reference of 2 knots)')
        check(problems, len(got['traj_b']) == 1 and len(got['traj_b'][0].points) == 1,
              'drive scenario: want a single hold-still point')
        check(problems, got['setpoint_a'] and max(got['setpoint_a']) > 0.005,
              f'payload setpoints never rose: {got["setpoint_a"][-3:]}')
        check(problems, max(got['cmd_b'], default=0.0) == pytest.approx(0.2),
              f'drive cmd_vel never reached 0.2 m/s: max {max(got["cmd_b"], default=None)}')
    finally:
        executor.shutdown()
        node.destroy_node()
        codes = children.stop()
        print(log.getvalue()[-3000:])
    check(problems, codes == {'payload': 0, 'drive': 0}, f'exit statuses {codes}')
    assert not problems, '\n'.join(problems)
