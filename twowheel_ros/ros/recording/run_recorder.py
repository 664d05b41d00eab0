"""
A recorder node for scored runs of the ROS graph.

It subscribes (raw CDR) to the topics a scored run needs, writes every message it
receives into an MCAP bag (`mcap_bag.McapBag`), and assembles one `RunLog` row per
control sample k from the messages stamped t_k: the ground truth of `sim/state`, the
estimate of `imu/data`, the naive tilt of `imu/data_raw`, the references, volts and
payload values of `balance_controller/state`, the plant totals of `sim/totals`, and
the encoder angles of `joint_states`. The report scores that log with the same
`metrics.compute_metrics` as the headless runner.
"""

import math
import struct
import time

from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.scenarios.run_log import RUN_LOG_COLUMNS
from twowheel_ros.scenarios.run_log import RunLog

# (topic, ROS type, python type or None when only bagged, QoS source topic).
RECORDED_TOPICS = (
    ('sim/state', 'sensor_msgs/msg/JointState', JointState, 'sim/state'),
    ('imu/data', 'sensor_msgs/msg/Imu', Imu, 'imu/data'),
    ('imu/data_raw', 'sensor_msgs/msg/Imu', Imu, 'imu/data_raw'),
    ('joint_states', 'sensor_msgs/msg/JointState', JointState, 'joint_states'),
    ('balance_controller/state', 'std_msgs/msg/Float64MultiArray', Float64MultiArray,
     'balance_controller/state'),
    ('sim/totals', 'std_msgs/msg/Float64MultiArray', Float64MultiArray, 'sim/totals'),
    ('wheel_cmd', 'std_msgs/msg/Float64MultiArray', None, 'wheel_cmd'),
    ('payload/target', 'std_msgs/msg/Float64', None, 'payload/target'),
    ('payload/setpoint', 'std_msgs/msg/Float64', None, 'payload/setpoint'),
    ('wheel_trajectory', 'trajectory_msgs/msg/JointTrajectory', None, 'wheel_trajectory'),
    ('cmd_vel', 'geometry_msgs/msg/Twist', None, 'cmd_vel'),
    ('odom', 'nav_msgs/msg/Odometry', None, 'odom'),
    ('diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', None, 'diagnostics'),
)

# What a scored run needs from its first sample on: a message that goes out before the
# recorder is matched to its publisher is lost (volatile durability).
SCORED_TOPICS = ('sim/state', 'sim/totals', 'imu/data', 'balance_controller/state',
                 'wheel_cmd')

# balance_controller/state field -> RunLog column.
_STATE_COLUMNS = {
    'ref_l_rad': 'ref_left_rad', 'ref_r_rad': 'ref_right_rad',
    'ref_l_rate': 'ref_left_rate_rad_s', 'ref_r_rate': 'ref_right_rate_rad_s',
    'volts_l': 'volts_left', 'volts_r': 'volts_right',
    'payload_setpoint_m': 'payload_setpoint_m', 'payload_target_m': 'payload_target_m',
}
# sim/totals field -> RunLog column.
_TOTALS_COLUMNS = {
    'energy_j': 'energy_j', 'lost_steps': 'lost_steps',
    'roller_contact_s': 'roller_contact_s', 'on_roller': 'on_roller',
    'disturbance_force_n': 'disturbance_force_n',
}
# Columns held over from the previous sample when a sample's message was not received
# (best-effort streams may drop one); the count of such gaps is reported. The tilt
# estimates are not: a lost one stays nan and the estimator score leaves it out, where
# a held-over one would score the recorder's losses as estimator error.
_HELD_COLUMNS = ('enc_left_counts', 'enc_right_counts') + tuple(_STATE_COLUMNS.values()) \
    + tuple(_TOTALS_COLUMNS.values())


class RunRecorder(GraphNode):
    """Record a scored run: an MCAP bag of the graph's topics and the RunLog rows."""

    def __init__(self, bag=None, node_name='run_recorder', vehicle=None, deferred=False,
                 **kwargs):
        """
        Subscribe to RECORDED_TOPICS; `bag` is an McapBag or None (no bag).

        `vehicle` (VehicleParams, default: the default vehicle file) gives the encoder
        resolution of the logged counts. With `deferred` a message is only kept as it
        arrives (so that the recorder keeps up with a lockstep graph on a loaded
        machine); `finish()` bags and reads them after the run. `received` and
        `last_truth_s` are live either way.
        """
        super().__init__(node_name, **kwargs)
        self._bag = bag
        vehicle = default_vehicle_params() if vehicle is None else vehicle
        self._counts_per_rad = vehicle.encoder_counts_per_rad
        self._deferred = deferred
        self._pending = []
        self._rows = {}
        self.received = dict.fromkeys(topic for topic, _, _, _ in RECORDED_TOPICS)
        for key in self.received:
            self.received[key] = 0
        self.bad_messages = 0
        self.last_truth_s = -math.inf
        self._first_truth = None
        self._last_truth_wall_s = None
        self._recorded_subs = {}
        for topic, type_name, py_type, qos_topic in RECORDED_TOPICS:
            profile = qos_for(qos_topic)
            # A deep queue: the recorder must not drop samples while the graph races in
            # lockstep; reliability follows the publisher so that the QoS matches.
            # At least as deep as the writer's history: a reliable reader's history
            # drops unread samples too.
            qos = QoSProfile(depth=max(profile.depth, 2000), reliability=profile.reliability,
                             durability=profile.durability, history=profile.history)
            msg_type = _ros_type(type_name)
            full = self.resolve_topic_name(topic)
            if bag is not None:
                bag.add_topic(full, type_name)
            self._recorded_subs[topic] = self.create_subscription(
                msg_type, topic,
                lambda raw, t=topic, f=full, p=py_type: self._on_raw(t, f, p, raw),
                qos, raw=True)

    def unmatched(self, topics=SCORED_TOPICS):
        """Return those of `topics` that no publisher is matched to yet."""
        return [topic for topic in topics
                if self._recorded_subs[topic].get_publisher_count() == 0]

    def _on_raw(self, topic, full_name, py_type, raw):
        now_ns = self.get_clock().now().nanoseconds
        self.received[topic] += 1
        if self._deferred:
            self._pending.append((topic, full_name, py_type, raw, now_ns))
            if topic == 'sim/state':
                self._note_truth(_header_stamp_ns(raw) * 1e-9)
            return
        self._record(topic, full_name, py_type, raw, now_ns)

    def finish(self):
        """Bag and read the messages a deferred recorder kept; return how many."""
        pending, self._pending = self._pending, []
        for topic, full_name, py_type, raw, now_ns in pending:
            self._record(topic, full_name, py_type, raw, now_ns)
        return len(pending)

    def _note_truth(self, t_s):
        self.last_truth_s = t_s
        self._last_truth_wall_s = time.monotonic()
        if self._first_truth is None:
            self._first_truth = (self.last_truth_s, self._last_truth_wall_s)

    def _record(self, topic, full_name, py_type, raw, now_ns):
        if self._bag is not None:
            self._bag.write(full_name, raw, now_ns)
        if py_type is None:
            return
        try:
            self._ingest(topic, deserialize_message(raw, py_type))
        except (ValueError, KeyError, IndexError) as exc:
            self.bad_messages += 1
            self.get_logger().warning(f'{topic}: message not used: {exc}',
                                      throttle_duration_sec=5.0)

    def _row(self, t_ns):
        return self._rows.setdefault(int(t_ns), {})

    def _ingest(self, topic, msg):
        if topic == 'sim/state':
            values = conversions.joint_values(msg)
            row = self._row(conversions.stamp_to_ns(msg.header.stamp))
            for joint, prefix, unit, rate_unit in (
                    (conversions.LEFT_WHEEL_JOINT, 'true_left', '_rad', '_rate_rad_s'),
                    (conversions.RIGHT_WHEEL_JOINT, 'true_right', '_rad', '_rate_rad_s'),
                    (conversions.BODY_PITCH_JOINT, 'true_theta', '_rad', '_rate_rad_s'),
                    (conversions.PAYLOAD_JOINT, 'true_payload', '_m', '_rate_m_s')):
                position, velocity = values[joint][:2]
                row[prefix + unit] = position
                row[prefix + rate_unit] = velocity
            if not self._deferred:
                self._note_truth(conversions.stamp_to_ns(msg.header.stamp) * 1e-9)
        elif topic == 'imu/data':
            theta, rate = conversions.tilt_from_imu(msg)[:2]
            row = self._row(conversions.stamp_to_ns(msg.header.stamp))
            row['est_theta_rad'] = theta
            row['est_theta_rate_rad_s'] = rate
        elif topic == 'imu/data_raw':
            acc = msg.linear_acceleration
            row = self._row(conversions.stamp_to_ns(msg.header.stamp))
            row['naive_theta_rad'] = math.atan2(-acc.x, acc.z)
        elif topic == 'joint_states':
            wheels = conversions.wheel_angles_from_joint_state(msg)
            if wheels is not None:
                row = self._row(conversions.stamp_to_ns(msg.header.stamp))
                row['enc_left_counts'] = round(wheels[0][0] * self._counts_per_rad)
                row['enc_right_counts'] = round(wheels[0][1] * self._counts_per_rad)
        elif topic == 'balance_controller/state':
            fields = conversions.labelled_fields(msg)
            row = self._row(round(fields['t_s'] * 1e9))
            for field, column in _STATE_COLUMNS.items():
                row[column] = fields[field]
            row['status'] = 'tripped' if fields.get('tripped', 0.0) > 0.5 else (
                'enabled' if fields.get('enabled', 0.0) > 0.5 else 'disabled')
        elif topic == 'sim/totals':
            fields = conversions.labelled_fields(msg)
            row = self._row(round(fields['t_s'] * 1e9))
            for field, column in _TOTALS_COLUMNS.items():
                row[column] = fields[field]

    def real_time_factor(self):
        """Return simulated s per wall s between the first and last ground-truth sample."""
        if self._first_truth is None or self._last_truth_wall_s <= self._first_truth[1]:
            return math.nan
        return ((self.last_truth_s - self._first_truth[0])
                / (self._last_truth_wall_s - self._first_truth[1]))

    def supervisor_tripped(self):
        """Return True if any recorded controller state reported a supervisor trip."""
        return any(row.get('status') == 'tripped' for row in self._rows.values())

    def run_log(self, t_end_s=math.inf):
        """
        Return (RunLog, gaps) of the samples with ground truth up to t_end_s.

        `gaps` counts the values held over from the previous sample because the
        message of that sample was not received.
        """
        log = RunLog()
        gaps = 0
        previous = {}
        for t_ns in sorted(self._rows):
            row = self._rows[t_ns]
            if 'true_theta_rad' not in row or t_ns * 1e-9 > t_end_s + 1e-9:
                continue
            values = {name: math.nan for name in RUN_LOG_COLUMNS}
            values['status'] = ''
            values.update(row)
            values['t_s'] = t_ns * 1e-9
            for column in _HELD_COLUMNS:
                if column not in row and column in previous:
                    values[column] = previous[column]
                    gaps += 1
            previous = values
            log.append(**values)
        return log, gaps


def _header_stamp_ns(cdr_bytes):
    """Return the header stamp (ns) of a CDR message whose first field is a Header."""
    # A 4-byte encapsulation header, then builtin_interfaces/Time: int32 sec, uint32 nanosec.
    encapsulation = bytes(cdr_bytes[:2])
    order = '<' if encapsulation in (b'\x00\x01', b'\x00\x03') else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', cdr_bytes, 4)
    return sec * 1_000_000_000 + nanosec


def _ros_type(type_name):
    package, _, name = type_name.partition('/msg/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return getattr(module, name)
