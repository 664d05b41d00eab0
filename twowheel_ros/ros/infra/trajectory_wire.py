"""
Read a serialized trajectory_msgs/JointTrajectory point by point, without rclpy.

rclpy turns a message into Python objects in one call that cannot be split: about
30 us per point here, so 100 000 points hold the executor (and the control loop
sharing it) for seconds. The balance controller subscribes to `wheel_trajectory`
raw instead, and `CdrTrajectorySource` reads the CDR bytes (the encapsulation
header, then the fields in order, each aligned to its size from the end of the
header): the header and the point count at once, the points only when asked,
which is what control/trajectory_intake.py needs to bound the work per period.
`MessageTrajectorySource` offers the same interface over a deserialized message.
"""

import struct

from twowheel_ros.control.trajectory_intake import MAX_JOINT_NAMES

_ENDIAN = {0x00: '>', 0x01: '<'}  # CDR_BE, CDR_LE (plain CDR, as the rmw writes it)


class CdrTrajectorySource:
    """The header and points of a serialized JointTrajectory (bytes from a raw take)."""

    def __init__(self, data):
        """Parse up to the point count; raise ValueError for a malformed message."""
        self._buf = memoryview(data)
        if len(data) < 4 or data[1] not in _ENDIAN:
            raise ValueError('wheel_trajectory: not a CDR message')
        self._end = _ENDIAN[data[1]]
        self._structs = {}
        self._pos = 4
        sec, nanosec = self._unpack('iI', 4)
        self.stamp_ns = sec * 1_000_000_000 + nanosec
        self._string()  # frame_id
        count = self._count(5)
        if count > MAX_JOINT_NAMES:
            raise ValueError(f'wheel_trajectory: {count} joint names, more than '
                             f'{MAX_JOINT_NAMES}')
        self.joint_names = [self._string() for _ in range(count)]
        self.point_count = self._count(24)

    def _align(self, size):
        offset = (self._pos - 4) % size
        if offset:
            self._pos += size - offset

    def _unpack(self, fmt, align):
        self._align(align)
        layout = self._structs.get(fmt)
        if layout is None:
            layout = self._structs[fmt] = struct.Struct(self._end + fmt)
        if self._pos + layout.size > len(self._buf):
            raise ValueError('wheel_trajectory: message ends inside a field')
        values = layout.unpack_from(self._buf, self._pos)
        self._pos += layout.size
        return values

    def _count(self, min_item_bytes):
        (count,) = self._unpack('I', 4)
        # A sequence cannot hold more items than the bytes left could encode.
        if count * min_item_bytes > len(self._buf) - self._pos:
            raise ValueError(f'wheel_trajectory: a sequence of {count} items does not fit '
                             f'in the {len(self._buf)}-byte message')
        return count

    def _string(self):
        (length,) = self._unpack('I', 4)
        if self._pos + length > len(self._buf):
            raise ValueError('wheel_trajectory: message ends inside a string')
        text = bytes(self._buf[self._pos:self._pos + max(length - 1, 0)])
        self._pos += length
        try:
            return text.decode('utf-8')
        except UnicodeDecodeError:
            raise ValueError('wheel_trajectory: a joint name is not UTF-8') from None

    def _doubles(self):
        count = self._count(8)
        if not count:
            return ()
        return self._unpack(f'{count}d', 8)

    def next_point(self):
        """Return (time_from_start_s, positions, velocities) of the next point."""
        positions = self._doubles()
        velocities = self._doubles()
        self._doubles()  # accelerations
        self._doubles()  # effort
        sec, nanosec = self._unpack('iI', 4)
        return sec + nanosec * 1e-9, positions, velocities


class MessageTrajectorySource:
    """The same interface over a deserialized JointTrajectory."""

    def __init__(self, msg):
        """Wrap `msg`."""
        self.stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.joint_names = list(msg.joint_names)
        self.point_count = len(msg.points)
        self._points = iter(msg.points)

    def next_point(self):
        """Return (time_from_start_s, positions, velocities) of the next point."""
        point = next(self._points)
        t = point.time_from_start
        return t.sec + t.nanosec * 1e-9, point.positions, point.velocities
