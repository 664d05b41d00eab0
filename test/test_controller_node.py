"""
Tests of the balance_controller node on its own: parameters, input limits, timing.

The parameters a user sees and sets over the parameter services, and the input
limits that keep the loop's deadline.

Inputs are handed to the node's subscription callbacks serialized, exactly as the
executor hands them over; what is checked is counted work (points read, messages
accepted, deadline misses from an injected clock), never the machine's speed.
"""

import math
import time

from geometry_msgs.msg import Twist
import pytest
from rcl_interfaces.srv import DescribeParameters
from rcl_interfaces.srv import GetParameters
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.trajectory_wire import CdrTrajectorySource
from twowheel_ros.ros.infra.trajectory_wire import MessageTrajectorySource
from twowheel_ros.ros.wheel_trajectory_node import trajectory_msg


def _node(context, **values):
    return BalanceControllerNode(
        context=context, use_global_arguments=False,
        parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def _call(context, node, srv_type, service, request):
    client_node = Node('param_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client_node)
    try:
        client = client_node.create_client(srv_type, f'/balance_controller/{service}')
        deadline = time.monotonic() + 10.0
        while not client.service_is_ready() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert future.done(), f'{service} did not answer'
        return future.result()
    finally:
        executor.remove_node(node)
        client_node.destroy_node()
        executor.shutdown()


def test_describe_shows_range_and_unit_of_a_loop_tunable(ros_context):
    node = _node(ros_context)
    try:
        request = DescribeParameters.Request(names=['pd_tilt_kp', 'lqr_tilt_kp', 'controller'])
        desc = _call(ros_context, node, DescribeParameters, 'describe_parameters',
                     request).descriptors
        kp, lqr, controller = desc
        assert (kp.floating_point_range[0].from_value, kp.floating_point_range[0].to_value) \
            == (-1000.0, 1000.0)
        assert '[V/rad]' in kp.description and 'paper_pd tilt gain' in kp.description
        assert lqr.additional_constraints == '[-1000, 1000] V/rad'
        assert 'one of paper_pd, lqr' in controller.description
    finally:
        node.destroy_node()


def test_every_declared_parameter_has_a_schema_descriptor(ros_context):
    # The list comes from the live node, not from the schema it is checked against.
    node = _node(ros_context)
    try:
        names = sorted(set(node._parameters) - {'use_sim_time', 'start_type_description_service'})
        assert len(names) > 70
        for name, desc in zip(names, node.describe_parameters(names)):
            value = node.get_parameter(name).value
            assert desc.description, name
            free_text = isinstance(value, str) and not desc.additional_constraints
            if isinstance(value, bool) or free_text:
                continue
            ranged = desc.floating_point_range or desc.integer_range
            assert ranged or desc.additional_constraints, f'{name}: no range'
            if not isinstance(value, str):
                assert '[' in desc.description, f'{name}: no unit'
    finally:
        node.destroy_node()


def test_a_refused_value_names_parameter_value_range_and_keeps_the_old(ros_context):
    node = _node(ros_context)
    try:
        before = node.get_parameter('pd_tilt_kp').value
        request = SetParameters.Request(
            parameters=[Parameter('pd_tilt_kp', value=1e30).to_parameter_msg()])
        result = _call(ros_context, node, SetParameters, 'set_parameters', request).results[0]
        # rclpy checks the descriptor's range first, with its own wording.
        assert not result.successful
        for part in ('pd_tilt_kp', '1e+30', '-1000', '1000'):
            assert part in result.reason, result.reason
        got = _call(ros_context, node, GetParameters, 'get_parameters',
                    GetParameters.Request(names=['pd_tilt_kp'])).values[0].double_value
        assert got == before == node.loop.params['pd_tilt_kp']
        # A cross-check of the loop (the schedules) refuses too, naming the parameter.
        # Lists have no rcl range: the schema's reason, with the unit.
        result = node.set_parameters([Parameter('lqr_tilt_kp', value=[1.0, 2e3])])[0]
        assert result.reason == ("parameter 'lqr_tilt_kp': item 1 = 2000.0 is above the "
                                 'maximum 1000 (allowed: [-1000, 1000] V/rad)')
        # A cross-check of the loop (the schedules) refuses too, naming the parameter.
        result = node.set_parameters([Parameter('lqr_tilt_kp', value=[1.0, 2.0])])[0]
        assert not result.successful and 'lqr_tilt_kp has 2 entries' in result.reason
        assert node.set_parameters([Parameter('pd_tilt_kp', value=70.0)])[0].successful
        assert node.loop.params['pd_tilt_kp'] == 70.0
    finally:
        node.destroy_node()


def _trajectory(positions, stamp_ns=0):
    times = [0.01 * k for k in range(len(positions))]
    return serialize_message(trajectory_msg(conversions.stamp_from_ns(stamp_ns), times,
                                            positions, None))


def test_absurd_and_huge_trajectories_are_refused_and_counted(ros_context):
    node = _node(ros_context)
    try:
        node._on_trajectory(_trajectory([[0.0, 0.0], [1e30, 1e30]]))
        node._on_timer()
        assert node.intake.refused == 1 and not node.loop.trajectory.active
        assert 'trajectory_max_position_rad' in node.intake.last_refusal
        # 100 000 points: refused from the header, no point read.
        msg = JointTrajectory()
        msg.joint_names = ['left_wheel_joint', 'right_wheel_joint']
        point = JointTrajectoryPoint(positions=[0.0, 0.0])
        msg.points = [point] * 100_000
        node._on_trajectory(serialize_message(msg))
        node._on_timer()
        assert node.intake.refused == 2 and node.intake.points_read == 2
        assert '100000 points' in node.intake.last_refusal
        status = node._inputs_status()
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == conversions.DIAG_WARN
        assert values['wheel_trajectory refused'] == '2'
        assert '100000 points' in values['last refusal']
    finally:
        node.destroy_node()


def test_a_large_trajectory_is_read_a_bounded_number_of_points_per_step(ros_context):
    node = _node(ros_context, trajectory_points_per_step=100)
    try:
        node._on_trajectory(_trajectory([[0.001 * k, 0.0] for k in range(1000)]))
        reads = []
        while node.intake.busy:
            before = node.intake.points_read
            node._on_timer()  # no sensor data yet: the timer only reads points
            reads.append(node.intake.points_read - before)
        assert reads == [100] * 10 and node.loop.trajectory.active
    finally:
        node.destroy_node()


def test_a_cmd_vel_flood_is_rate_limited_with_counted_drops(ros_context):
    # Stepping on samples, the node's time is the newest sample stamp: with none yet,
    # time stands still and only the burst passes, however fast the flood comes.
    node = _node(ros_context, compute_on_sample=True, input_burst=10)
    try:
        data = serialize_message(Twist())
        for _ in range(20_000):
            node._on_cmd_vel(data)
        limit = node.limits['cmd_vel']
        assert (limit.accepted, limit.dropped) == (10, 19_990)
        values = {kv.key: kv.value for kv in node._inputs_status().values}
        assert values['cmd_vel dropped (rate limit)'] == '19990'
    finally:
        node.destroy_node()


class _FakeWall:
    """A wall clock that advances by one control period per reading, with set delays."""

    def __init__(self, period_s, late_steps):
        self.t = 0.0
        self.readings = 0
        self.period_s = period_s
        self.late = late_steps

    def __call__(self):
        self.readings += 1
        if self.readings % 2:  # a step's start
            step = self.readings // 2
            self.t += self.period_s * (3.0 if step in self.late else 1.0)
        else:
            self.t += 1e-4
        return self.t


def test_deadline_misses_are_counted_and_reported(ros_context):
    node = _node(ros_context)
    try:
        node._wall_clock = _FakeWall(node.timing.period_s, late_steps={5, 9})
        stamp = conversions.stamp_from_ns(10 ** 9)
        node._on_joint_states(conversions.wheel_joint_state(stamp, (0.0, 0.0), (0.0, 0.0)))
        node._on_imu(conversions.imu_estimate_msg(stamp, 'imu', 0.0, 0.0, 1e-6, 1e-6))
        for _ in range(20):
            node._on_timer()
        assert node.timing.steps == 20 and node.timing.misses == 2
        report = node.timing.report()
        assert report['deadline_misses'] == 2
        # From a step's start to the next: its compute reading (0.1 ms) + 3 periods.
        assert math.isclose(report['period_max_ms'], 3e3 * node.timing.period_s + 0.1)
    finally:
        node.destroy_node()


def test_the_cdr_reader_reads_what_rclpy_wrote():
    msg = JointTrajectory()
    msg.header.stamp = conversions.stamp_from_ns(7_000_000_005)
    msg.header.frame_id = 'odd_length'
    msg.joint_names = ['payload_joint', 'right_wheel_joint', 'left_wheel_joint']
    for k in range(5):
        msg.points.append(JointTrajectoryPoint(
            positions=[0.5, 0.1 * k, -0.1 * k], velocities=[0.0, 1.0, 2.0 + k],
            accelerations=[1.0] * (k % 2), effort=[3.0] * (k % 3)))
        msg.points[-1].time_from_start.sec = k
        msg.points[-1].time_from_start.nanosec = 250_000_000
    data = serialize_message(msg)
    wire, parsed = CdrTrajectorySource(data), MessageTrajectorySource(msg)
    assert (wire.stamp_ns, wire.joint_names, wire.point_count) == (
        parsed.stamp_ns, parsed.joint_names, parsed.point_count)
    for _ in range(5):
        t_wire, pos_wire, vel_wire = wire.next_point()
        t_msg, pos_msg, vel_msg = parsed.next_point()
        assert (t_wire, list(pos_wire), list(vel_wire)) == (t_msg, list(pos_msg), list(vel_msg))
    # A message cut short, or claiming more points than its bytes hold, is refused.
    with pytest.raises(ValueError, match='3 items does not fit in the 40-byte message'):
        CdrTrajectorySource(data[:40])
    header_end = CdrTrajectorySource(data)._pos
    claimed = bytearray(data)
    claimed[header_end - 4:header_end] = (10 ** 6).to_bytes(4, 'little')
    with pytest.raises(ValueError, match='1000000 items does not fit'):
        CdrTrajectorySource(bytes(claimed))
    short = CdrTrajectorySource(data[:len(data) // 2])
    with pytest.raises(ValueError, match='does not fit|ends inside'):
        for _ in range(5):
            short.next_point()


def _sample(node, t_s, theta_rad=0.0):
    stamp = conversions.stamp_from_ns(round(t_s * 1e9))
    node._on_joint_states(conversions.wheel_joint_state(stamp, (0.0, 0.0), (0.0, 0.0)))
    node._on_imu(conversions.imu_estimate_msg(stamp, 'imu_link', theta_rad, 0.0, 1e-6, 1e-4,
                                              (0.0, 0.0, 9.81), 1e-3))


def test_a_restarted_sensor_side_finds_the_controller_latched_at_0_v(ros_context):
    node = _node(ros_context, compute_on_sample=True, tilt_source='imu')
    try:
        for k in range(1, 41):
            _sample(node, 0.005 * k)
        assert node.steps == 40 and not node.last_output.status['tripped']
        # The sim started again: its time begins at 0.
        for k in range(3):
            _sample(node, 0.005 * k)
        status = node.last_output.status
        assert status['tripped'] and 'restarted' in status['trip_reason']
        assert (node.last_output.volts_l, node.last_output.volts_r) == (0.0, 0.0)
        assert node.pairing.restarts == 1
    finally:
        node.destroy_node()


def test_a_long_sample_gap_starts_the_estimate_again_and_a_short_one_does_not(ros_context):
    node = _node(ros_context, compute_on_sample=True)
    try:
        for k in range(1, 41):
            _sample(node, 0.005 * k)
        _sample(node, 0.005 * 43)     # two samples lost: predicted over, no restart
        assert node.gaps == 0 and node.steps == 41
        _sample(node, 0.005 * 143)    # 0.5 s without a sample
        assert node.gaps == 1 and node.steps == 42
    finally:
        node.destroy_node()
