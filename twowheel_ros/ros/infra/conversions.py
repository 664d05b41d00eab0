"""
Conversions between ROS messages and the plain values of the core.

Every builder takes the stamp explicitly (a `builtin_interfaces/Time`, normally
`node.get_clock().now().to_msg()`, see `stamp_now`), so that `use_sim_time` and
the sim's own time both work. Every parser raises ValueError naming the message
field and the reason when a message is malformed.

Joint names, frames and the `wheel_cmd` sample-stamp rule (used by the sim's
lockstep mode) are defined here and nowhere else; see doc/architecture.md,
section "ROS graph rules".
"""

import math
import re

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Int32MultiArray
from std_msgs.msg import MultiArrayDimension

from twowheel_ros.model import joints
from twowheel_ros.ros.infra.cdr_writer import JointStateWire

LEFT_WHEEL_JOINT = joints.LEFT_WHEEL_JOINT
RIGHT_WHEEL_JOINT = joints.RIGHT_WHEEL_JOINT
PAYLOAD_JOINT = joints.PAYLOAD_JOINT
BODY_PITCH_JOINT = joints.BODY_PITCH_JOINT
WHEEL_JOINTS = joints.WHEEL_JOINTS

BASE_FRAME = 'base_link'
FOOTPRINT_FRAME = 'base_footprint'
ODOM_FRAME = 'odom'
IMU_FRAME = 'imu_link'

# Variance reported for an axis the estimate says nothing about (roll and yaw of
# the pitch-only estimate): large, so that a fusing filter ignores it.
UNOBSERVED_VARIANCE = 1.0e6

NS_PER_S = 1_000_000_000

# wheel_cmd's layout.dim[0].label: 'volts' alone, or 'volts@<sec>.<nanosec>' where the
# stamp is that of the sensor sample (joint_states / imu/data) the command was
# computed from. The sim's lockstep mode advances only on a command whose stamp
# equals the stamp of the sample it last published.
WHEEL_CMD_LABEL = 'volts'
_STAMP_LABEL_RE = re.compile(r'^volts@(\d+)\.(\d{9})$')

DIAG_OK = DiagnosticStatus.OK
DIAG_WARN = DiagnosticStatus.WARN
DIAG_ERROR = DiagnosticStatus.ERROR
DIAG_STALE = DiagnosticStatus.STALE


# --- time -----------------------------------------------------------------------

def stamp_now(node):
    """Return the node clock's current time as a message stamp."""
    return node.get_clock().now().to_msg()


def stamp_from_ns(t_ns):
    """Return a `builtin_interfaces/Time` for an integer time in nanoseconds (>= 0)."""
    t_ns = int(t_ns)
    if t_ns < 0:
        raise ValueError(f'stamp time {t_ns} ns is negative')
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def stamp_from_s(t_s):
    """Return a `builtin_interfaces/Time` for a time in seconds (>= 0)."""
    return stamp_from_ns(round(float(t_s) * NS_PER_S))


def stamp_to_ns(stamp):
    """Return a `builtin_interfaces/Time` as an integer number of nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def clock_msg(t_ns):
    """Return a `rosgraph_msgs/Clock` for a simulated time in nanoseconds."""
    return Clock(clock=stamp_from_ns(t_ns))


# --- joint states ---------------------------------------------------------------

def joint_state_msg(stamp, names, positions, velocities, efforts=None):
    """Return a JointState; positions in rad or m, velocities in rad/s or m/s."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    msg.velocity = [float(v) for v in velocities]
    if efforts is not None:
        msg.effort = [float(v) for v in efforts]
    if not len(msg.name) == len(msg.position) == len(msg.velocity):
        raise ValueError(
            f'joint state: {len(msg.name)} names, {len(msg.position)} positions and '
            f'{len(msg.velocity)} velocities must have the same length')
    return msg


def wheel_joint_state(stamp, angles_rad, rates_rad_s, msg=None):
    """
    Return the wheels' JointState: encoder angles relative to the body (l, r).

    `msg`, a message this function returned before, is filled again instead of a
    new one being built (a publisher at the sample rate reuses one message).
    """
    if msg is None:
        return joint_state_msg(stamp, WHEEL_JOINTS, angles_rad, rates_rad_s)
    msg.header.stamp = stamp
    msg.position = [float(angles_rad[0]), float(angles_rad[1])]
    msg.velocity = [float(rates_rad_s[0]), float(rates_rad_s[1])]
    return msg


def wheel_joint_state_wire():
    """Return the CDR writer of wheel_joint_state's message (`pack(stamp, angles, rates)`)."""
    return JointStateWire('', WHEEL_JOINTS)


def payload_joint_state(stamp, position_m, rate_m_s):
    """Return the payload's JointState: actuator position Q (m) and rate (m/s)."""
    return joint_state_msg(stamp, (PAYLOAD_JOINT,), (position_m,), (rate_m_s,))


def joint_values(msg):
    """
    Return {name: (position, velocity or None)} of a JointState.

    Raises ValueError if the names and positions differ in length, a velocity
    list is present with another length, or a value is not finite.
    """
    names = list(msg.name)
    positions = list(msg.position)
    velocities = list(msg.velocity)
    if len(names) != len(positions):
        raise ValueError(
            f'joint_states: {len(names)} names but {len(positions)} positions')
    if velocities and len(velocities) != len(names):
        raise ValueError(
            f'joint_states: {len(names)} names but {len(velocities)} velocities')
    result = {}
    for i, name in enumerate(names):
        pos = float(positions[i])
        vel = float(velocities[i]) if velocities else None
        if not math.isfinite(pos) or (vel is not None and not math.isfinite(vel)):
            raise ValueError(f'joint_states: joint {name!r} has a non-finite value')
        result[name] = (pos, vel)
    return result


def wheel_angles_from_joint_state(msg):
    """
    Return ((left_rad, right_rad), (left_rad_s, right_rad_s)) or None.

    None when the message does not hold both wheel joints (a payload-only
    message from linear_actuator). Rates missing from the message are None.
    """
    values = joint_values(msg)
    if LEFT_WHEEL_JOINT not in values or RIGHT_WHEEL_JOINT not in values:
        return None
    left = values[LEFT_WHEEL_JOINT]
    right = values[RIGHT_WHEEL_JOINT]
    return (left[0], right[0]), (left[1], right[1])


def payload_from_joint_state(msg):
    """Return (Q_m, rate_m_s or None) of payload_joint, or None if absent."""
    return joint_values(msg).get(PAYLOAD_JOINT)


# --- encoder ticks --------------------------------------------------------------

def encoder_ticks_msg(left_counts, right_counts):
    """Return md25/encoder_ticks: Int32MultiArray [left, right] raw counts."""
    msg = Int32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='left_right', size=2, stride=2)]
    msg.data = [_int32(left_counts, 'left'), _int32(right_counts, 'right')]
    return msg


def _int32(value, what):
    value = int(value)
    if not -2 ** 31 <= value < 2 ** 31:
        raise ValueError(f'encoder count {what} = {value} does not fit in int32')
    return value


# --- wheel_cmd ------------------------------------------------------------------

def wheel_cmd_msg(left_v, right_v, sample_stamp=None, msg=None):
    """
    Return wheel_cmd: Float64MultiArray [left_v, right_v] in volts.

    `sample_stamp` is the stamp of the sensor sample the command was computed
    from (the lockstep correlation, see the module docstring); None leaves the
    label plain. `msg`, a message this function returned before, is filled again
    instead of a new one being built.
    """
    label = wheel_cmd_label(sample_stamp)
    if msg is None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=label, size=2, stride=2)]
    else:
        msg.layout.dim[0].label = label
    msg.data = [float(left_v), float(right_v)]
    return msg


def wheel_cmd_label(sample_stamp=None):
    """Return wheel_cmd's layout label for the sample stamp (None: the plain label)."""
    if sample_stamp is None:
        return WHEEL_CMD_LABEL
    return f'{WHEEL_CMD_LABEL}@{int(sample_stamp.sec)}.{int(sample_stamp.nanosec):09d}'


def wheel_cmd_volts(msg, max_abs_v):
    """
    Return (left_v, right_v) of a wheel_cmd, validated.

    Raises ValueError with the reason unless the message holds exactly two
    finite values with |v| <= max_abs_v (volts).
    """
    data = list(msg.data)
    if len(data) != 2:
        raise ValueError(f'wheel_cmd must hold exactly 2 values [left, right], got {len(data)}')
    volts = []
    for side, value in zip(('left', 'right'), data):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'wheel_cmd {side} value {value} is not finite')
        if abs(value) > max_abs_v:
            raise ValueError(
                f'wheel_cmd {side} value {value:.3f} V exceeds the limit of {max_abs_v:.3f} V')
        volts.append(value)
    return volts[0], volts[1]


def wheel_cmd_sample_ns(msg):
    """
    Return the sample stamp (ns) a wheel_cmd carries in its label, or None.

    A label that is neither plain nor a valid stamp raises ValueError.
    """
    dims = list(msg.layout.dim)
    if not dims:
        return None
    label = dims[0].label
    if label in ('', WHEEL_CMD_LABEL):
        return None
    match = _STAMP_LABEL_RE.match(label)
    if match is None:
        raise ValueError(
            f'wheel_cmd layout label {label!r} is neither {WHEEL_CMD_LABEL!r} nor '
            f'{WHEEL_CMD_LABEL!r}@<sec>.<9-digit nanosec>')
    return int(match.group(1)) * NS_PER_S + int(match.group(2))


# --- IMU ------------------------------------------------------------------------

def pitch_quaternion(theta_rad):
    """Return (x, y, z, w) of a rotation by theta about +y (REP 103 pitch)."""
    half = 0.5 * float(theta_rad)
    return 0.0, math.sin(half), 0.0, math.cos(half)


def yaw_pitch_quaternion(yaw_rad, pitch_rad):
    """Return (x, y, z, w) of yaw about z, then pitch about the new y (Z-Y order)."""
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    return -sy * sp, cy * sp, sy * cp, cy * cp


def pitch_from_quaternion(q):
    """Return the pitch (rad) of a geometry_msgs Quaternion (REP 103, about +y)."""
    sin_p = 2.0 * (q.w * q.y - q.z * q.x)
    return math.asin(max(-1.0, min(1.0, sin_p)))


def _set_diagonal(covariance, x, y, z):
    covariance[0] = x
    covariance[4] = y
    covariance[8] = z


def imu_raw_msg(stamp, frame_id, specific_force_mps2, accel_variance, msg=None):
    """
    Return imu/data_raw: specific force (m/s^2) only.

    REP 145: orientation and angular velocity are not reported
    (covariance[0] = -1); the acceleration covariance is diagonal. `msg`, a
    message this function returned before, is filled again instead of a new one.
    """
    if msg is None:
        msg = Imu()
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity_covariance[0] = -1.0
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    acc = msg.linear_acceleration
    acc.x, acc.y, acc.z = (float(v) for v in specific_force_mps2)
    var = float(accel_variance)
    _set_diagonal(msg.linear_acceleration_covariance, var, var, var)
    return msg


def imu_estimate_msg(stamp, frame_id, theta_rad, rate_rad_s, theta_var, rate_var,
                     specific_force_mps2=None, accel_variance=None, msg=None):
    """
    Return imu/data: the tilt estimate.

    orientation = rotation by the pitch theta about +y, angular_velocity.y = the
    tilt rate; roll and yaw are unobserved (variance UNOBSERVED_VARIANCE). The
    specific force is copied in when given, else marked not reported (-1). `msg`,
    a message this function returned before, is filled again instead of a new one.
    """
    if msg is None:
        msg = Imu()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    values = imu_estimate_values(theta_rad, rate_rad_s, theta_var, rate_var,
                                 specific_force_mps2, accel_variance)
    orientation = msg.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = values[0:4]
    msg.orientation_covariance[:] = values[4:13]
    rate = msg.angular_velocity
    rate.x, rate.y, rate.z = values[13:16]
    msg.angular_velocity_covariance[:] = values[16:25]
    acc = msg.linear_acceleration
    acc.x, acc.y, acc.z = values[25:28]
    msg.linear_acceleration_covariance[:] = values[28:37]
    return msg


def imu_estimate_values(theta_rad, rate_rad_s, theta_var, rate_var,
                        specific_force_mps2=None, accel_variance=None):
    """
    Return the 37 numbers of imu/data after its header, in message order.

    orientation (x, y, z, w) and its covariance, angular velocity and its covariance,
    linear acceleration and its covariance (row-major 3x3): what imu_estimate_msg
    fills and cdr_writer.ImuWire packs.
    """
    big = UNOBSERVED_VARIANCE
    if specific_force_mps2 is None:
        acc = (0.0, 0.0, 0.0)
        acc_cov = (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    else:
        acc = tuple(float(v) for v in specific_force_mps2)
        var = float(accel_variance if accel_variance is not None else 0.0)
        acc_cov = (var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var)
    return (pitch_quaternion(theta_rad)
            + (big, 0.0, 0.0, 0.0, float(theta_var), 0.0, 0.0, 0.0, big)
            + (0.0, float(rate_rad_s), 0.0)
            + (big, 0.0, 0.0, 0.0, float(rate_var), 0.0, 0.0, 0.0, big)
            + acc + acc_cov)


def tilt_from_imu(msg):
    """
    Return (theta_rad, rate_rad_s, theta_var, rate_var) of an imu/data estimate.

    Raises ValueError if the orientation is not a finite unit quaternion.
    """
    q = msg.orientation
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ValueError(f'imu/data orientation is not a unit quaternion (norm {norm})')
    rate = float(msg.angular_velocity.y)
    if not math.isfinite(rate):
        raise ValueError('imu/data angular_velocity.y is not finite')
    return (pitch_from_quaternion(q), rate, float(msg.orientation_covariance[4]),
            float(msg.angular_velocity_covariance[4]))


# --- odometry -------------------------------------------------------------------

def odometry_msg(stamp, x_m, y_m, yaw_rad, pitch_rad=0.0, v_m_s=0.0, yaw_rate_rad_s=0.0,
                 pitch_rate_rad_s=0.0, frame_id=ODOM_FRAME, child_frame_id=FOOTPRINT_FRAME,
                 pose_variance=None, twist_variance=None):
    """
    Return a nav_msgs/Odometry of a planar pose (x, y, yaw) with a pitch.

    The twist is in the child frame: linear.x forward speed, angular.z yaw
    rate, angular.y pitch rate. Variances are 6-element diagonals (x, y, z,
    roll, pitch, yaw) or None for zeros (unknown).
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(x_m)
    msg.pose.pose.position.y = float(y_m)
    qx, qy, qz, qw = yaw_pitch_quaternion(float(yaw_rad), float(pitch_rad))
    msg.pose.pose.orientation.x = qx
    msg.pose.pose.orientation.y = qy
    msg.pose.pose.orientation.z = qz
    msg.pose.pose.orientation.w = qw
    msg.twist.twist.linear.x = float(v_m_s)
    msg.twist.twist.angular.y = float(pitch_rate_rad_s)
    msg.twist.twist.angular.z = float(yaw_rate_rad_s)
    if pose_variance is not None:
        msg.pose.covariance = _diagonal6(pose_variance, 'pose_variance')
    if twist_variance is not None:
        msg.twist.covariance = _diagonal6(twist_variance, 'twist_variance')
    return msg


def _diagonal6(variances, what):
    values = [float(v) for v in variances]
    if len(values) != 6:
        raise ValueError(
            f'{what} needs 6 variances (x, y, z, roll, pitch, yaw), got {len(values)}')
    cov = [0.0] * 36
    for i, v in enumerate(values):
        cov[7 * i] = v
    return cov


# --- diagnostics ----------------------------------------------------------------

def diagnostic_status(name, hardware_id, level, message, values=None):
    """Return a DiagnosticStatus; `values` is a mapping shown as key/value strings."""
    if level not in (DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE):
        raise ValueError(f'diagnostic level {level!r} is not OK, WARN, ERROR or STALE')
    status = DiagnosticStatus()
    status.level = level
    status.name = str(name)
    status.hardware_id = str(hardware_id)
    status.message = str(message)
    status.values = [KeyValue(key=str(k), value=_format_value(v))
                     for k, v in (values or {}).items()]
    return status


def _format_value(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def diagnostic_array(stamp, statuses):
    """Return a DiagnosticArray of the given statuses."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


# --- labelled arrays (balance_controller/state, sim/totals) ---------------------

def labelled_array_msg(fields):
    """
    Return a Float64MultiArray of (name, value) pairs, names in layout.dim[0].label.

    The label is the comma-separated list of names in the order of `data`, so that a
    plotting tool can read the message without knowing the layout in advance.
    """
    names = [name for name, _ in fields]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(names), size=len(names),
                                          stride=len(names))]
    msg.data = [float(value) for _, value in fields]
    return msg


def labelled_fields(msg):
    """Return {name: value} of a labelled Float64MultiArray (`labelled_array_msg`)."""
    if not msg.layout.dim:
        raise ValueError('labelled array without a layout')
    names = msg.layout.dim[0].label.split(',')
    if len(names) != len(msg.data):
        raise ValueError(f'labelled array: {len(names)} names for {len(msg.data)} values')
    return dict(zip(names, msg.data))
