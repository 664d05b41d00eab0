"""
The three hardware nodes against their device emulators, in-process, on a private domain.

Each node is built with `transport: emulator` and the test's own emulator injected, so
the test drives the physical side (encoder counts, faults) and reads what the node
did to the device (motor speed registers), while a tester node talks to it over DDS.
One subprocess test checks the SIGTERM path of node_main.run_node.
"""

import math
import os
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Int32MultiArray
from std_srvs.srv import Trigger

from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.node_main import make_executor
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.linear_actuator_node import LinearActuatorNode
from twowheel_ros.ros.md25_driver_node import Md25DriverNode
from twowheel_ros.ros.sca3000_imu_node import Sca3000ImuNode
from twowheel_ros.ros.wheel_trajectory_node import trajectory_msg
import yaml


class Harness:
    """A node under test, a tester node and an executor spinning both."""

    def __init__(self, context, node):
        """Attach a tester node on the same context."""
        self.node = node
        self.tester = Node('tester', context=context)
        # The nodes' own executor: their polled inputs are taken at their ticks.
        self.executor = make_executor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.tester)
        self.received = {}

    def listen(self, msg_type, topic):
        """Record every message on `topic` in self.received[topic]."""
        self.received[topic] = []
        self.tester.create_subscription(
            msg_type, topic, self.received[topic].append, qos_for(topic))

    def spin_until(self, condition, timeout_s=5.0):
        """Spin until condition() is true; return whether it became true in time."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if condition():
                return True
        return False

    def spin_for(self, duration_s):
        """Spin for a fixed time."""
        self.spin_until(lambda: False, duration_s)

    def call(self, srv_type, name):
        """Call a Trigger-like service and return the response."""
        client = self.tester.create_client(srv_type, name)
        assert self.spin_until(lambda: client.service_is_ready(), 5.0), f'{name} not up'
        future = client.call_async(srv_type.Request())
        assert self.spin_until(future.done, 5.0), f'{name} did not answer'
        return future.result()

    def close(self):
        """Shut the node down the way run_node does."""
        self.node.on_shutdown()
        self.executor.shutdown()
        self.node.destroy_node()
        self.tester.destroy_node()


def _overrides(**values):
    return [Parameter(name, value=value) for name, value in values.items()]


def _diag_messages(harness):
    return [status.message for array in harness.received['diagnostics']
            for status in array.status]


def _md25_harness(context, emulator, **params):
    values = {'transport': 'emulator', 'reconnect_period': 0.1, 'diagnostics_period': 0.1}
    values.update(params)
    node = Md25DriverNode(emulator=emulator, context=context,
                          parameter_overrides=_overrides(**values))
    harness = Harness(context, node)
    harness.listen(JointState, 'joint_states')
    harness.listen(Int32MultiArray, 'md25/encoder_ticks')
    harness.listen(DiagnosticArray, 'diagnostics')
    return harness


def test_md25_publishes_wheel_angles_and_ticks(ros_context):
    emulator = Md25Emulator()
    emulator.set_encoders(90, -180)
    h = _md25_harness(ros_context, emulator)
    try:
        assert h.spin_until(lambda: h.received['joint_states'] and h.received[
            'md25/encoder_ticks'])
        msg = h.received['joint_states'][-1]
        assert list(msg.name) == ['left_wheel_joint', 'right_wheel_joint']
        assert msg.position[0] == 90 * 2 * math.pi / 360
        assert msg.position[1] == -math.pi
        assert conversions.stamp_to_ns(msg.header.stamp) > 0
        assert list(h.received['md25/encoder_ticks'][-1].data) == [90, -180]
    finally:
        h.close()


def test_md25_takes_the_encoder_resolution_from_the_vehicle_file(ros_context, tmp_path):
    data = default_vehicle_params().to_yaml_dict()
    data['wheel']['encoder_counts_per_rev'] = 720
    vehicle = tmp_path / 'vehicle.yaml'
    vehicle.write_text(yaml.safe_dump(data), encoding='utf-8')
    emulator = Md25Emulator()
    emulator.set_encoders(90, 0)
    h = _md25_harness(ros_context, emulator, vehicle_params_file=str(vehicle))
    try:
        assert h.node.io.settings['counts_per_rev'] == 720
        assert h.spin_until(lambda: h.received['joint_states'])
        assert h.received['joint_states'][-1].position[0] == 90 * (2.0 * math.pi / 720)
    finally:
        h.close()
    # A node parameter that disagrees with the file is refused, naming both.
    with pytest.raises(ValueError, match='counts_per_rev 360 disagrees with '
                       'wheel.encoder_counts_per_rev 720'):
        Md25DriverNode(emulator=Md25Emulator(), context=ros_context,
                       parameter_overrides=_overrides(transport='emulator', counts_per_rev=360,
                                                      vehicle_params_file=str(vehicle)))


def test_md25_applies_wheel_cmd_and_keeps_the_hardware_timeout(ros_context):
    emulator = Md25Emulator()
    h = _md25_harness(ros_context, emulator)
    pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
    try:
        want = (volts_to_speed(3.0, emulator.battery_v), volts_to_speed(-6.0, emulator.battery_v))
        ok = h.spin_until(lambda: (pub.publish(conversions.wheel_cmd_msg(3.0, -6.0)) or
                                   emulator.motor_targets() == want))
        assert ok, f'targets {emulator.motor_targets()} never became {want}'
        assert emulator.timeout_enabled
        assert emulator.mode == 1
        assert not emulator.regulation_enabled
    finally:
        h.close()
    assert emulator.motor_targets() == (0, 0), 'shutdown must set 0 V'


def test_md25_rejects_malformed_commands_and_keeps_running(ros_context):
    emulator = Md25Emulator()
    h = _md25_harness(ros_context, emulator, command_timeout=5.0)
    pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
    try:
        good = (volts_to_speed(2.0, emulator.battery_v),) * 2
        assert h.spin_until(lambda: (pub.publish(conversions.wheel_cmd_msg(2.0, 2.0)) or
                                     emulator.motor_targets() == good))
        for data in ([1.0], [math.nan, 0.0], [20.0, 0.0], [1.0, 2.0, 3.0]):
            pub.publish(Float64MultiArray(data=data))
        assert h.spin_until(lambda: h.node.io.rejected_commands == 4)
        h.spin_for(0.1)
        assert emulator.motor_targets() == good, 'the last valid command stays in force'
        count = len(h.received['joint_states'])
        assert h.spin_until(lambda: len(h.received['joint_states']) > count + 5)
    finally:
        h.close()


def test_md25_command_timeout_zeroes_and_reports(ros_context):
    emulator = Md25Emulator()
    # Motors on the board: driven, they draw current (0 A at 4 V is a lead off, which
    # latches its own safe stop).
    emulator.set_currents(0.5, 0.5)
    h = _md25_harness(ros_context, emulator, command_timeout=0.1)
    pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
    try:
        want = (volts_to_speed(4.0, emulator.battery_v),) * 2
        assert h.spin_until(lambda: (pub.publish(conversions.wheel_cmd_msg(4.0, 4.0)) or
                                     emulator.motor_targets() == want))
        assert h.spin_until(lambda: emulator.motor_targets() == (0, 0), 2.0)
        # Zeroed by the node's own timeout (node clock), not by the board's 2 s one.
        assert not emulator.timed_out
        age_s = h.node.now_s() - h.node.io._cmd_time_s
        assert age_s > 0.1
        assert h.spin_until(
            lambda: any('command timeout' in m for m in _diag_messages(h)), 2.0)
        assert h.node.io.command_timeouts == 1
    finally:
        h.close()


def test_md25_bus_fault_escalates_to_safe_stop_then_reconnects(ros_context):
    emulator = Md25Emulator()
    h = _md25_harness(ros_context, emulator, error_limit=3, bus_retries=1)
    try:
        assert h.spin_until(lambda: h.received['joint_states'])
        emulator.set_stuck(True)
        assert h.spin_until(lambda: h.node.io.faulted, 3.0)
        assert h.spin_until(lambda: any(m.startswith('safe stop') for m in _diag_messages(h)))
        levels = [s.level for a in h.received['diagnostics'] for s in a.status]
        assert conversions.DIAG_ERROR in levels
        count = len(h.received['joint_states'])
        h.spin_for(0.3)
        assert len(h.received['joint_states']) == count, 'no samples while the bus is down'
        emulator.set_stuck(False)
        assert h.spin_until(lambda: not h.node.io.faulted, 3.0)
        assert h.node.io.reconnects >= 1
        assert h.spin_until(lambda: len(h.received['joint_states']) > count)
        assert h.node.io.total_errors >= 3
    finally:
        h.close()


def test_md25_reset_encoders_service(ros_context):
    emulator = Md25Emulator()
    emulator.set_encoders(500, 700)
    h = _md25_harness(ros_context, emulator)
    try:
        assert h.spin_until(lambda: h.received['md25/encoder_ticks'])
        response = h.call(Trigger, 'md25_driver/reset_encoders')
        assert response.success, response.message
        assert h.spin_until(lambda: list(h.received['md25/encoder_ticks'][-1].data) == [0, 0])
    finally:
        h.close()


def test_md25_refuses_invalid_parameter_changes(ros_context):
    h = _md25_harness(ros_context, Md25Emulator())
    try:
        result = h.node.set_parameters([Parameter('command_timeout', value=-1.0)])[0]
        assert not result.successful
        result = h.node.set_parameters([Parameter('transport', value='serial')])[0]
        assert not result.successful and 'read-only' in result.reason
        result = h.node.set_parameters([Parameter('command_timeout', value=0.5)])[0]
        assert result.successful
        assert h.node.io.settings['command_timeout'] == 0.5
    finally:
        h.close()


def test_md25_without_a_bus_starts_in_safe_stop_without_crashing(ros_context):
    node = Md25DriverNode(context=ros_context, parameter_overrides=_overrides(
        transport='i2c', i2c_bus='/dev/i2c-does-not-exist', reconnect_period=0.1,
        diagnostics_period=0.1))
    h = Harness(ros_context, node)
    h.listen(DiagnosticArray, 'diagnostics')
    try:
        assert node.io.faulted
        assert h.spin_until(lambda: any('i2c-does-not-exist' in m for m in _diag_messages(h)))
        h.spin_for(0.3)
    finally:
        h.close()


def _imu_harness(context, emulator, **params):
    values = {'transport': 'emulator', 'diagnostics_period': 0.1, 'reconnect_period': 0.1}
    values.update(params)
    node = Sca3000ImuNode(emulator=emulator, context=context,
                          parameter_overrides=_overrides(**values))
    harness = Harness(context, node)
    harness.listen(Imu, 'imu/data_raw')
    harness.listen(Imu, 'imu/data')
    harness.listen(DiagnosticArray, 'diagnostics')
    return harness


@pytest.mark.parametrize('tilt', [0.0, 0.1])
def test_imu_raw_and_estimate_from_a_tilted_sensor(ros_context, tilt):
    emulator = Sca3000Emulator('d01')
    # Specific force of a body pitched by +tilt at rest: (-g sin, 0, g cos) in counts.
    emulator.set_sample(round(-math.sin(tilt) * 1333), 0, round(math.cos(tilt) * 1333))
    h = _imu_harness(ros_context, emulator)
    pub = h.tester.create_publisher(JointState, 'joint_states', qos_for('joint_states'))
    try:
        def feed_and_check():
            stamp = h.tester.get_clock().now().to_msg()
            pub.publish(conversions.wheel_joint_state(stamp, (-tilt, -tilt), (0.0, 0.0)))
            return len(h.received['imu/data']) > 100
        assert h.spin_until(feed_and_check, 10.0)
        raw = h.received['imu/data_raw'][-1]
        assert raw.orientation_covariance[0] == -1.0
        assert abs(raw.linear_acceleration.z - 9.80665 * math.cos(tilt)) < 0.02
        assert abs(raw.linear_acceleration.x + 9.80665 * math.sin(tilt)) < 0.02
        est = h.received['imu/data'][-1]
        theta, rate, theta_var, _ = conversions.tilt_from_imu(est)
        if tilt == 0.0:
            assert abs(theta) < 0.01, theta
            assert abs(rate) < 0.05, rate
        else:
            # A body held still at a tilt is not a motion the model allows (it would
            # fall), so only the sign and the rough size are the node's to get right.
            assert 0.05 < theta < 0.5, theta
        assert 0.0 < theta_var < 1e-2
        assert h.node.io.estimate.ok
    finally:
        h.close()


def test_imu_sensor_fault_reports_and_recovers(ros_context):
    emulator = Sca3000Emulator('d01')
    emulator.set_sample(0, 0, 1333)
    h = _imu_harness(ros_context, emulator, error_limit=2)
    try:
        assert h.spin_until(lambda: h.received['imu/data_raw'])
        emulator.set_miso(0xFF)
        assert h.spin_until(lambda: h.node.io.faulted, 3.0)
        assert h.spin_until(lambda: any('sensor fault' in m for m in _diag_messages(h)))
        count = len(h.received['imu/data'])
        assert h.spin_until(lambda: len(h.received['imu/data']) > count + 5), \
            'the estimate keeps running on the encoders'
        emulator.set_miso(None)
        assert h.spin_until(lambda: not h.node.io.faulted, 3.0)
        assert h.node.io.reconnects >= 1
    finally:
        h.close()


def _actuator_harness(context, emulator, **params):
    values = {'transport': 'emulator', 'diagnostics_period': 0.1, 'rate': 100.0}
    values.update(params)
    node = LinearActuatorNode(emulator=emulator, context=context,
                              parameter_overrides=_overrides(**values))
    harness = Harness(context, node)
    harness.listen(JointState, 'joint_states')
    harness.listen(DiagnosticArray, 'diagnostics')
    return harness


def _payload(h):
    for msg in reversed(h.received['joint_states']):
        value = conversions.payload_from_joint_state(msg)
        if value is not None:
            return value
    return None


def test_actuator_homes_moves_to_target_and_clamps(ros_context):
    params = default_vehicle_params()
    emulator = StepperEmulator(MotionLimits.from_params(params), position_steps=300)
    h = _actuator_harness(ros_context, emulator)
    pub = h.tester.create_publisher(Float64, 'payload/target', qos_for('payload/target'))
    try:
        assert h.spin_until(lambda: h.node.io.status is not None and h.node.io.status.homed,
                            10.0), 'homing on start'
        target = 0.010
        step = params.step_length_m
        assert h.spin_until(lambda: (pub.publish(Float64(data=target)) or
                                     _payload(h) is not None and _payload(h)[1] == 0.0 and
                                     abs(_payload(h)[0] - target) <= step / 2),
                            10.0), _payload(h)
        pub.publish(Float64(data=1.0))
        stroke = params.stroke_steps * step
        assert h.spin_until(lambda: abs((_payload(h) or (0, 0))[0] - stroke) < step, 10.0)
        assert h.node.io.clamped_targets >= 1
        assert h.spin_until(lambda: any('clamped' in m for m in _diag_messages(h)))
        pub.publish(Float64(data=math.nan))
        assert h.spin_until(lambda: h.node.io.rejected_targets == 1)
        pub.publish(Float64(data=1e308))
        assert h.spin_until(lambda: h.node.io.rejected_targets == 2)
        assert h.spin_until(lambda: any('2 targets rejected' in m for m in _diag_messages(h)))
        assert h.node.io.target_m == 1.0, 'a refused target leaves the last good one'
    finally:
        h.close()


def test_actuator_stall_fault_on_diagnostics_and_home_service_clears_it(ros_context):
    params = default_vehicle_params()
    emulator = StepperEmulator(MotionLimits.from_params(params), position_steps=0)
    h = _actuator_harness(ros_context, emulator)
    try:
        assert h.spin_until(lambda: h.node.io.status is not None and h.node.io.status.homed,
                            10.0)
        emulator.inject_stall()
        assert h.spin_until(lambda: any('STALL' in m for m in _diag_messages(h)), 5.0)
        response = h.call(Trigger, 'linear_actuator/home')
        assert response.success, response.message
        assert h.spin_until(lambda: h.node.io.status.faults == 0 and h.node.io.status.homed,
                            10.0)
    finally:
        h.close()


_SIGTERM_SCRIPT = r"""
import sys
import rclpy.node
from twowheel_ros.ros.infra.node_main import run_node

class Probe(rclpy.node.Node):
    def __init__(self):
        super().__init__('probe')
        sys.stdout.write('ready\n')
        sys.stdout.flush()

    def on_shutdown(self):
        with open(sys.argv[1], 'w') as out:
            out.write('on_shutdown ran')

sys.exit(run_node(Probe, args=[]))
"""


def test_run_node_calls_on_shutdown_on_sigterm(tmp_path, ros_env):
    marker = tmp_path / 'marker'
    proc = subprocess.Popen([sys.executable, '-c', _SIGTERM_SCRIPT, str(marker)],
                            env=ros_env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert os.path.exists(marker)
    assert marker.read_text() == 'on_shutdown ran'


_SIGTERM_MD25_SCRIPT = r"""
import sys
from std_msgs.msg import Float64MultiArray
from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.md25_driver_node import Md25DriverNode
from rclpy.parameter import Parameter


class Probe(Md25DriverNode):
    def __init__(self):
        self.board = Md25Emulator()
        super().__init__(emulator=self.board, parameter_overrides=[
            Parameter('transport', value='emulator'), Parameter('rate', value=500.0)])
        # Its own controller at 1 kHz: the executor is always busy when the signal lands.
        self.cmd = self.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
        self.create_timer(0.001, self.command)
        self.announced = False

    def command(self):
        self.cmd.publish(conversions.wheel_cmd_msg(3.0, -3.0))
        if self.board.motor_targets() != (0, 0) and not self.announced:
            self.announced = True
            sys.stdout.write('driving\n')
            sys.stdout.flush()

    def on_shutdown(self):
        super().on_shutdown()
        with open(sys.argv[1], 'a') as out:
            out.write(f'on_shutdown {self.board.motor_targets()}\n')


sys.exit(run_node(Probe, args=[]))
"""


def test_run_node_exits_cleanly_on_sigterm_every_time(tmp_path, ros_env):
    # The race of rclpy's signal handler with the executor's wait set once gave
    # exit 1 (RCLError 'context is not valid'): ten starts, SIGTERM at a different
    # moment after the motors run each time, always exit 0, one on_shutdown, 0 V.
    for attempt in range(10):
        marker = tmp_path / f'marker_{attempt}'
        proc = subprocess.Popen([sys.executable, '-c', _SIGTERM_MD25_SCRIPT, str(marker)],
                                env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == 'driving', proc.stderr.read()
            time.sleep(0.003 * attempt)
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(timeout=15)
            assert code == 0, f'start {attempt}: exit {code}\n{proc.stderr.read()}'
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert marker.read_text() == 'on_shutdown (0.0, 0.0)\n', f'start {attempt}'


def _sim_harness(context, **params):
    from twowheel_ros.ros.sim_node import SimNode
    values = {'diagnostics_period': 0.1}
    values.update(params)
    node = SimNode(context=context, parameter_overrides=_overrides(**values))
    harness = Harness(context, node)
    for msg_type, topic in ((JointState, 'joint_states'), (Imu, 'imu/data'),
                            (Imu, 'imu/data_raw'), (JointState, 'sim/state'),
                            (Int32MultiArray, 'md25/encoder_ticks'),
                            (DiagnosticArray, 'diagnostics')):
        harness.listen(msg_type, topic)
    return harness


class _Responder:
    """A stand-in controller: answers every wheels sample with volts = gain * stamp count."""

    def __init__(self, harness, volts_of=lambda n: 0.0):
        self.pub = harness.tester.create_publisher(Float64MultiArray, 'wheel_cmd',
                                                   qos_for('wheel_cmd'))
        self.answered = []
        self._volts_of = volts_of
        harness.tester.create_subscription(JointState, 'joint_states', self.on_joint_states,
                                           qos_for('joint_states'))

    def on_joint_states(self, msg):
        if conversions.wheel_angles_from_joint_state(msg) is None:
            return
        volts = self._volts_of(len(self.answered))
        self.answered.append(conversions.stamp_to_ns(msg.header.stamp))
        self.pub.publish(conversions.wheel_cmd_msg(volts, volts, msg.header.stamp))


def test_sim_lockstep_advances_exactly_one_period_per_matching_command(ros_context):
    h = _sim_harness(ros_context, lockstep=True, lockstep_timeout=0.2)
    try:
        responder = _Responder(h)
        assert h.spin_until(lambda: h.node.steps >= 40, 20.0), h.node.steps
        node = h.node
        assert node.sim_time_s() == pytest.approx(node.steps * 0.005, abs=1e-9)
        # A command with a stale stamp does not step the sim.
        responder.pub.publish(conversions.wheel_cmd_msg(0.0, 0.0, conversions.stamp_from_ns(1)))
        assert h.spin_until(lambda: node.unmatched_commands >= 1, 5.0)

        def sim_status():
            return [st for a in h.received['diagnostics'] for st in a.status
                    if st.name == 'sim: simulator']
        assert h.spin_until(lambda: any(
            {kv.key: kv.value for kv in st.values}.get('unmatched_commands') == '1'
            for st in sim_status()), 5.0)
        assert sim_status()[-1].message.startswith('lockstep')
        # Every sample's messages share one stamp, and the stamps are the sim's times.
        stamps = {conversions.stamp_to_ns(m.header.stamp) for m in h.received['imu/data']}
        wheel_stamps = {conversions.stamp_to_ns(m.header.stamp)
                        for m in h.received['joint_states']
                        if conversions.wheel_angles_from_joint_state(m) is not None}
        assert len(stamps & wheel_stamps) >= 30
        assert all(s % 5_000_000 == 0 for s in wheel_stamps)
    finally:
        h.close()


def test_sim_lockstep_waits_without_a_controller_and_reoffers_the_sample(ros_context):
    h = _sim_harness(ros_context, lockstep=True, lockstep_timeout=0.1)
    try:
        h.spin_for(0.6)
        assert h.node.steps == 0
        assert h.node.sim_time_s() == 0.0
        assert h.node.republished_samples >= 2
        assert all(conversions.stamp_to_ns(m.header.stamp) == 0
                   for m in h.received['joint_states'])
    finally:
        h.close()


def _lockstep_run(context, steps, push_n=0.0):
    h = _sim_harness(context, lockstep=True, lockstep_timeout=0.2, seed=7,
                     initial_pitch=0.02)
    states = []
    try:
        disturbance = h.tester.create_publisher(WrenchStamped, 'sim/disturbance',
                                                qos_for('sim/disturbance'))
        if push_n:
            msg = WrenchStamped()
            msg.wrench.force.x = push_n
            h.node.values['disturbance_hold'] = 10.0
            disturbance.publish(msg)
            assert h.spin_until(lambda: h.node._disturbance is not None, 5.0)
        _Responder(h, volts_of=lambda n: 2.0 * math.sin(0.05 * n))
        assert h.spin_until(lambda: h.node.steps >= steps, 30.0)
        states = [(conversions.stamp_to_ns(m.header.stamp), tuple(m.position))
                  for m in h.received['sim/state']]
    finally:
        h.close()
    return [s for s in states if s[0] <= steps * 5_000_000]


def test_sim_lockstep_is_reproducible_and_disturbance_acts(ros_context):
    first = _lockstep_run(ros_context, 60)
    second = _lockstep_run(ros_context, 60)
    assert len(first) >= 55
    assert first == second, 'same seed, same commands: the same run bit for bit'
    pushed = _lockstep_run(ros_context, 60, push_n=3.0)
    assert pushed[-1][0] == first[-1][0]
    assert pushed[-1][1][2] != first[-1][1][2], 'the push changes the pitch'


def test_sim_real_time_publishes_clock_truth_and_serves_the_hardware_services(ros_context):
    h = _sim_harness(ros_context, real_time_factor=2.0)
    h.listen(Clock, 'clock')
    h.listen(Odometry, 'sim/ground_truth')
    try:
        assert h.spin_until(lambda: len(h.received['sim/state']) > 50, 10.0)
        state = h.received['sim/state'][-1]
        assert list(state.name) == ['left_wheel_joint', 'right_wheel_joint',
                                    'body_pitch_joint', 'payload_joint']
        clocks = [conversions.stamp_to_ns(m.clock) for m in h.received['clock']]
        assert clocks == sorted(clocks) and clocks[-1] > clocks[0]
        assert h.received['sim/ground_truth']
        assert h.received['imu/data_raw'][-1].orientation_covariance[0] == -1.0
        assert h.call(Trigger, 'md25_driver/reset_encoders').success
        assert h.call(Trigger, 'linear_actuator/home').success
        assert h.node.set_parameters([Parameter('real_time_factor', value=4.0)])[0].successful
        assert h.node._timer.timer_period_ns == 1_250_000
        steps = h.node.steps
        assert h.spin_until(lambda: h.node.steps > steps + 20, 5.0)
        assert not h.node.set_parameters(
            [Parameter('real_time_factor', value=0.0)])[0].successful
    finally:
        h.close()


_CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           'config')


@pytest.mark.parametrize('filename, node_name, module, cls', [
    ('robot.yaml', 'md25_driver', 'md25_driver_node', 'Md25DriverNode'),
    ('robot.yaml', 'sca3000_imu', 'sca3000_imu_node', 'Sca3000ImuNode'),
    ('robot.yaml', 'linear_actuator', 'linear_actuator_node', 'LinearActuatorNode'),
    ('sim.yaml', 'sim', 'sim_node', 'SimNode'),
])
def test_config_files_cover_every_parameter_and_apply_in_a_namespace(
        ros_context, filename, node_name, module, cls):
    import importlib

    import yaml
    path = os.path.join(_CONFIG_DIR, filename)
    with open(path) as stream:
        text = stream.read()
    section = yaml.safe_load(text)[f'/**/{node_name}']['ros__parameters']
    # The payload the tilt filter is built for defaults to the vehicle file's: the file
    # shows it in a commented `/**` section, which tells the controller too.
    assert '# /**:\n#   ros__parameters:\n#     payload_mass_kg: ' in text
    node_class = getattr(importlib.import_module(f'twowheel_ros.ros.{module}'), cls)
    # The robot file names real devices that do not exist here: the node must come up
    # in its safe fault state rather than crash.
    node = node_class(context=ros_context, use_global_arguments=False,
                      cli_args=['--ros-args', '--params-file', path, '-r', '__ns:=/robot7'])
    try:
        assert node.get_fully_qualified_name() == f'/robot7/{node_name}'
        declared = set(node._parameters) - {'use_sim_time', 'start_type_description_service'}
        assert set(section) - {'use_sim_time'} == declared - {'payload_mass_kg'}, \
            'file and node must agree'
        for name, value in section.items():
            got = node.get_parameter(name).value
            assert (list(got) if isinstance(got, (list, tuple)) else got) == value, name
    finally:
        node.on_shutdown()
        node.destroy_node()


def test_md25_honours_use_sim_time_and_its_namespace(ros_context):
    emulator = Md25Emulator()
    node = Md25DriverNode(emulator=emulator, context=ros_context, namespace='/robot3',
                          parameter_overrides=_overrides(transport='emulator',
                                                         use_sim_time=True))
    h = Harness(ros_context, node)
    got = []
    h.tester.create_subscription(JointState, '/robot3/joint_states', got.append,
                                 qos_for('joint_states'))
    clock_pub = h.tester.create_publisher(Clock, '/clock', qos_for('clock'))
    sim_ns = [100 * 10 ** 9]

    def tick():
        sim_ns[0] += 5_000_000
        clock_pub.publish(conversions.clock_msg(sim_ns[0]))
        return len(got) >= 5

    try:
        assert h.spin_until(tick, 10.0)
        stamps = [conversions.stamp_to_ns(m.header.stamp) for m in got]
        assert all(100 * 10 ** 9 < s <= sim_ns[0] for s in stamps), stamps
        assert h.call(Trigger, '/robot3/md25_driver/reset_encoders').success
    finally:
        h.close()


def test_sim_command_timeout_in_sim_time_and_a_runtime_fault_switch(ros_context):
    h = _sim_harness(ros_context, real_time_factor=2.0, command_timeout=0.2,
                     reconnect_period=0.1, error_limit=2)
    pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
    rig = h.node.rig
    try:
        want = (volts_to_speed(3.0, rig.md25.battery_v),) * 2
        assert h.spin_until(lambda: (pub.publish(conversions.wheel_cmd_msg(3.0, 3.0)) or
                                     rig.md25.motor_targets() == want), 5.0)
        assert h.spin_until(lambda: rig.md25.motor_targets() == (0, 0), 5.0)
        # Measured from the last command the sim received (queued ones count too).
        age_s = h.node.sim_time_s() - h.node.md25._cmd_time_s
        # One tick of the real-time pacing may run up to 10 periods before the check.
        assert 0.2 <= age_s <= 0.2 + 11 * 0.005, f'zeroed {age_s:.3f} s after the last command'
        assert h.spin_until(lambda: any('command timeout' in m for m in _diag_messages(h)))
        assert h.node.set_parameters([Parameter('fault_md25_stuck', value=True)])[0].successful
        assert h.spin_until(lambda: h.node.md25.faulted, 5.0)
        assert h.spin_until(lambda: any(m.startswith('safe stop') for m in _diag_messages(h)))
        assert h.node.set_parameters([Parameter('fault_md25_stuck', value=False)])[0].successful
        assert h.spin_until(lambda: not h.node.md25.faulted, 5.0)
    finally:
        h.close()


def test_sim_lockstep_takes_the_payload_target_sent_with_the_command(ros_context):
    h = _sim_harness(ros_context, lockstep=True, lockstep_timeout=0.2)
    node = h.node
    seen = []
    original = node.actuator.on_target

    def on_target(msg):
        seen.append((node.steps, msg.data))
        original(msg)

    node.actuator.on_target = on_target
    target_pub = h.tester.create_publisher(Float64, 'payload/target', qos_for('payload/target'))
    cmd_pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
    answered = []

    def on_joint_states(msg):
        if conversions.wheel_angles_from_joint_state(msg) is None:
            return
        answered.append(msg)
        # Like the controller: payload/target first, then the wheel_cmd of the sample.
        target_pub.publish(Float64(data=0.001 * len(answered)))
        cmd_pub.publish(conversions.wheel_cmd_msg(0.0, 0.0, msg.header.stamp))

    h.tester.create_subscription(JointState, 'joint_states', on_joint_states,
                                 qos_for('joint_states'))
    try:
        assert h.spin_until(lambda: node.steps >= 30, 20.0)
        first_step = seen[0][0]
        # Each target is handled before the step its wheel_cmd triggers, never after.
        for index, (steps, value) in enumerate(seen[:25]):
            assert steps == first_step + index, seen[:index + 1]
            assert value == pytest.approx(0.001 * (index + 1))
    finally:
        h.close()


def test_a_bad_parameter_stops_the_node_with_the_reason(ros_env):
    proc = subprocess.run(
        [sys.executable, '-m', 'twowheel_ros.ros.md25_driver_node', '--ros-args',
         '-p', 'transport:=usb'], env=ros_env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert "parameter 'transport': 'usb' is not one of i2c, serial, emulator" in proc.stderr


def test_md25_over_a_real_serial_port(ros_context):
    emulator = Md25Emulator()
    emulator.set_encoders(36, 72)
    link = emulator.serial_frontend().open_pty()
    try:
        # 200 Hz does not fit a 38400-baud line with the state read back every cycle.
        h = _md25_harness(ros_context, emulator, transport='serial', serial_port=link.device,
                          rate=100.0)
        pub = h.tester.create_publisher(Float64MultiArray, 'wheel_cmd', qos_for('wheel_cmd'))
        try:
            assert not h.node.io.faulted, h.node.io.fault_reason
            assert h.spin_until(lambda: h.received['md25/encoder_ticks'])
            assert list(h.received['md25/encoder_ticks'][-1].data) == [36, 72]
            want = (volts_to_speed(-3.0, emulator.battery_v),) * 2
            assert h.spin_until(lambda: (pub.publish(conversions.wheel_cmd_msg(-3.0, -3.0)) or
                                         emulator.motor_targets() == want), 5.0)
            assert h.node.io.hardware_id.startswith('MD25 serial')
        finally:
            h.close()
        # The pty thread hands the board the last bytes asynchronously.
        deadline = time.monotonic() + 5.0
        while emulator.motor_targets() != (0, 0) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert emulator.motor_targets() == (0, 0), 'shutdown must set 0 V over serial too'
    finally:
        link.close()


def test_actuator_over_a_real_serial_port(ros_context):
    params = default_vehicle_params()
    emulator = StepperEmulator(MotionLimits.from_params(params), position_steps=0, homed=True)
    link = emulator.open_pty()
    try:
        h = _actuator_harness(ros_context, None, transport='serial', serial_port=link.device,
                              home_on_start=False)
        try:
            assert not h.node.io.faulted, h.node.io.fault_reason
            assert h.spin_until(lambda: _payload(h) is not None, 5.0)
            assert _payload(h) == (0.0, 0.0)
            assert h.node.io.link.protocol_version is not None
        finally:
            h.close()
    finally:
        link.close()


def _graph_path_run(context, duration_s, tilt_from_imu, controller='paper_pd', **sim_params):
    """
    Close the loop over the sim node's own I/O path, in-process, for `duration_s`.

    Per sample k: the sim node's published sample (encoder angles, specific force,
    payload, and its ImuIo estimate = imu/data) goes into a BalanceLoop as the
    balance_controller builds it; its command goes back as a stamped wheel_cmd
    (payload/target first), which steps the lockstep sim. Return the list of
    (imu estimate, loop estimate, true theta) per sample.
    """
    from twowheel_ros.control.control_loop import BalanceLoop
    from twowheel_ros.control.control_loop import Measurement
    from twowheel_ros.ros.sim_node import SimNode
    from twowheel_ros.scenarios.catalogue import build_scenario
    from twowheel_ros.scenarios.runner import _load_trajectory as load_trajectory
    params = default_vehicle_params()
    node = SimNode(context=context,
                   parameter_overrides=_overrides(lockstep=True, **sim_params))
    rows = []
    try:
        loop = BalanceLoop(params, {'controller': controller}, period_s=0.005)
        scenario = build_scenario('step', params, duration_s=duration_s)
        # The headless runner's own reference loading, so both follow the same path.
        load_trajectory(loop, scenario, 0.005)
        loop.enable(True)
        for k in range(round(duration_s / 0.005) + 1):
            assert node.steps == k
            t_s = node.sim_time_s()
            status = node.actuator.status
            imu = node.imu.estimate
            meas = Measurement(
                wheel_rel_rad=node.md25.angles_rad if node._sample_had_wheels else None,
                accel_mps2=node.imu.accel_mps2,
                payload_q_m=node.actuator.scale.to_m(status.position_steps),
                tilt=imu if tilt_from_imu else None)
            loop.set_payload_setpoint(scenario.payload_setpoint_m(t_s))
            out = loop.step(t_s, meas)
            rows.append((imu, loop.estimate, node.rig.true_state().q[2]))
            node.actuator.on_target(Float64(data=float(out.payload_target_m)))
            node.md25.on_wheel_cmd(conversions.wheel_cmd_msg(
                out.volts_l, out.volts_r, conversions.stamp_from_ns(node._sample_ns)))
    finally:
        node.on_shutdown()
        node.destroy_node()
    return rows


def test_sim_imu_estimate_equals_the_loop_estimator_and_the_headless_run(ros_context):
    from twowheel_ros.scenarios.catalogue import build_scenario
    from twowheel_ros.scenarios.runner import run_scenario
    duration_s = 2.0
    rows = _graph_path_run(ros_context, duration_s, tilt_from_imu=False)
    assert len(rows) == 401
    # A start away from upright too: both filters must start from the same tilt.
    tilted = _graph_path_run(ros_context, 0.5, tilt_from_imu=False, initial_pitch=0.03, seed=3)
    for k, (imu, own, _) in enumerate(rows + tilted):
        # imu/data (ImuIo's TiltEstimator) and the loop's own filter: the same numbers.
        assert (imu.theta_rad, imu.rate_rad_s, imu.theta_var, imu.rate_var, imu.ok) == (
            own.theta_rad, own.rate_rad_s, own.theta_var, own.rate_var, own.ok), k
    params = default_vehicle_params()
    head = run_scenario(build_scenario('step', params, duration_s=duration_s), params,
                        controller='paper_pd', io='rig', seed=0)
    head_theta = list(head.log.column('true_theta_rad'))
    assert [row[2] for row in rows] == head_theta, 'graph path = headless runner, bit for bit'
    # Controlling on imu/data gives the same run (it is the same estimate).
    on_imu = _graph_path_run(ros_context, duration_s, tilt_from_imu=True)
    assert [row[2] for row in on_imu] == head_theta
    assert max(abs(t) for t in head_theta) > 0.005, 'the step must move the robot'


def test_controller_keeps_a_running_trajectory_when_it_is_sent_again(ros_context):
    # wheel_trajectory re-sends its trajectory whenever a subscriber joins late; a
    # "start now" (stamp 0) re-send must not restart the one in force.
    node = BalanceControllerNode(context=ros_context, use_global_arguments=False)
    try:
        times, pos = [0.0, 2.0], [[0.0, 0.0], [0.1, -0.1]]
        raw = serialize_message(trajectory_msg(conversions.stamp_from_ns(0), times, pos, None))
        for _ in range(2):
            node._on_trajectory(raw)
            node._on_timer()
        assert (node.intake.accepted, node.intake.duplicates) == (1, 1)
        # Another stamp (or other points) is a new trajectory and replaces it.
        node._on_trajectory(serialize_message(trajectory_msg(
            conversions.stamp_from_ns(5 * 10 ** 9), times, pos, None)))
        node._on_timer()
        assert (node.intake.accepted, node.intake.duplicates) == (2, 1)
    finally:
        node.destroy_node()


_RUN_NODES_SCRIPT = r"""
import sys
import rclpy.node
from twowheel_ros.ros.infra.node_main import run_nodes


class Probe(rclpy.node.Node):
    def __init__(self, name):
        super().__init__(name)
        self.log_name = name
        if name == sys.argv[2]:
            raise RuntimeError(f'{name} cannot start')
        if name == 'third':
            sys.stdout.write('ready\n')
            sys.stdout.flush()

    def on_shutdown(self):
        with open(sys.argv[1], 'a') as out:
            out.write(self.log_name + '\n')


sys.exit(run_nodes([lambda n=n: Probe(n) for n in ('first', 'second', 'third')], args=[]))
"""


@pytest.mark.parametrize('failing, code, stopped', [
    ('none', 0, 'third\nsecond\nfirst\n'), ('second', 1, 'first\n')])
def test_run_nodes_stops_every_built_node_last_first(tmp_path, ros_env, failing, code,
                                                     stopped):
    marker = tmp_path / 'marker'
    proc = subprocess.Popen([sys.executable, '-c', _RUN_NODES_SCRIPT, str(marker), failing],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        if failing == 'none':
            assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
            time.sleep(0.2)
            proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == code
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert marker.read_text() == stopped
    if failing != 'none':
        assert 'second cannot start' in proc.stderr.read()
