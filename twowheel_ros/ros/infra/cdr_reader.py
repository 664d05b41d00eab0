"""
The graph's per-sample inputs read from their CDR bytes, without rclpy message objects.

A take that builds the rclpy message object costs several times a raw take of the
same bytes (`bench/perf/bench_take_cost.py`). The inputs a node takes every sample (joint_states,
imu/data, wheel_cmd) are therefore taken raw and read here into plain objects with
the message's field names (`header.stamp.sec`, `name`, `position`,
`orientation.w`, `layout.dim[0].label`, `data`, ...), which is all the conversions
functions read; arrays come back as tuples. `raw_reader(callback, reader, log)`
wraps an input's callback so that the executor and `PolledInputs` hand it the view.

Each reader keeps the structure of the messages it has read (`_Layout`: the bytes
that are not values, and where the values lie); a message of a structure seen before
is read in one unpack instead of field by field.

Bytes that are not a message of the type (too short, a length past the end, a string
that is not UTF-8) raise ValueError naming the field; the wrapper logs that (once a
second) and drops the message. `test_cdr_reader.py` checks every field against
rclpy's deserialization.
"""

import struct
from types import SimpleNamespace

_ENDIAN = {0x00: '>', 0x01: '<'}  # CDR_BE, CDR_LE (plain CDR)
_HEADER_BYTES = 4
# Layouts kept per reader, by message length: a topic's messages have one or two.
_LAYOUTS_KEPT = 8


_STRUCTS = {}


def _struct(fmt):
    layout = _STRUCTS.get(fmt)
    if layout is None:
        layout = _STRUCTS[fmt] = struct.Struct(fmt)
    return layout


class _Cdr:
    """
    A cursor over one message's CDR bytes (alignment from the end of the header).

    It notes where each value lies (`values`: position, struct code, a string or
    not), so that a message of the same structure can be read in one unpack.
    """

    __slots__ = ('_buf', 'end', '_pos', '_what', '_uint32', '_stamp', 'values')

    def __init__(self, data, what):
        if len(data) < _HEADER_BYTES or data[1] not in _ENDIAN:
            raise ValueError(f'{what}: not a CDR message')
        self._buf = data
        self.end = _ENDIAN[data[1]]
        self._pos = _HEADER_BYTES
        self._what = what
        self._uint32 = _struct(self.end + 'I')
        self._stamp = _struct(self.end + 'iI')
        self.values = []

    def _at(self, size, align):
        """Return the aligned position of a field of `size` bytes and move past it."""
        pos = self._pos
        pos += -(pos - _HEADER_BYTES) % align
        if pos + size > len(self._buf):
            raise ValueError(f'{self._what}: message ends inside a field')
        self._pos = pos + size
        return pos

    def uint32(self):
        return self._uint32.unpack_from(self._buf, self._at(4, 4))[0]

    def doubles(self, count):
        # Fast CDR aligns an array only when it has elements.
        pos = self._at(8 * count, 8 if count else 1)
        self.values.append((pos, f'{count}d', False))
        return _struct(f'{self.end}{count}d').unpack_from(self._buf, pos)

    def count(self, item_bytes):
        count = self.uint32()
        if count * item_bytes > len(self._buf) - self._pos:
            raise ValueError(f'{self._what}: a sequence of {count} items does not fit in '
                             f'the {len(self._buf)}-byte message')
        return count

    def string(self):
        length = self.uint32()
        pos = self._pos
        if pos + length > len(self._buf):
            raise ValueError(f'{self._what}: message ends inside a string')
        self._pos = pos + length
        # The text without its terminating NUL.
        self.values.append((pos, f'{max(length - 1, 0)}s', True))
        return _utf8(self._buf[pos:pos + max(length - 1, 0)], self._what)

    def double_sequence(self):
        return self.doubles(self.count(8))

    def stamp(self):
        pos = self._at(8, 4)
        self.values.append((pos, 'iI', False))
        return self._stamp.unpack_from(self._buf, pos)

    def header(self):
        self.stamp()
        self.string()


def _utf8(data, what):
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError:
        raise ValueError(f'{what}: a string is not UTF-8') from None


class _Layout:
    """
    The structure of a message read before: the bytes that are not values, and a builder.

    Two messages of one length whose bytes agree everywhere but in the values (the
    stamp, the doubles, the strings' text) have the same counts and lengths, so the
    checks of the full read hold for both and their values lie at the same places:
    one unpack reads them all.
    """

    __slots__ = ('fixed', 'unpack', 'texts', 'build')

    def __init__(self, data, end, values, build):
        fmt = [end]
        self.fixed = []
        self.texts = []
        done = 0
        index = 0
        for pos, code, text in values:
            if pos > done:
                self.fixed.append((done, pos, bytes(data[done:pos])))
                fmt.append(f'{pos - done}x')
            fmt.append(code)
            done = pos + struct.calcsize('<' + code)
            if text:
                self.texts.append(index)
                index += 1
            else:
                index += 2 if code == 'iI' else int(code[:-1])
        self.unpack = struct.Struct(''.join(fmt)).unpack_from
        self.build = build

    def matches(self, data):
        """Return True if `data` (of the layout's length) has the layout's structure."""
        for start, stop, fixed in self.fixed:
            if data[start:stop] != fixed:
                return False
        return True

    def read(self, data, what):
        """Return the view of `data`, a message that `matches`."""
        values = self.unpack(data)
        if self.texts:
            values = list(values)
            for i in self.texts:
                values[i] = _utf8(values[i], what)
        return self.build(values)


def _reader(parse, what, doc):
    """
    Return a reader of `what` messages from `parse(cdr)`, which returns the view's builder.

    `parse` reads one message through the cursor (which checks it) and returns a
    function of the message's values, in order, that builds its view. The first
    message of each structure is read in full; the next ones of that structure in one
    unpack.
    """
    layouts = {}

    def read(data):
        layout = layouts.get(len(data))
        if layout is None or not layout.matches(data):
            cdr = _Cdr(data, what)
            build = parse(cdr)
            if len(layouts) >= _LAYOUTS_KEPT:
                layouts.clear()
            layout = layouts[len(data)] = _Layout(data, cdr.end, cdr.values, build)
        return layout.read(data, what)
    read.__doc__ = doc
    return read


def _stamp(sec, nanosec):
    return SimpleNamespace(sec=sec, nanosec=nanosec)


def _joint_state(cdr):
    """Read a sensor_msgs/JointState through `cdr`; return the builder of its view."""
    cdr.header()
    count = cdr.count(5)
    for _ in range(count):
        cdr.string()
    # Values: sec, nanosec, frame_id, the names, then the three sequences.
    names_end = 3 + count
    position_end = names_end + len(cdr.double_sequence())
    velocity_end = position_end + len(cdr.double_sequence())
    cdr.double_sequence()

    def build(v):
        return SimpleNamespace(
            header=SimpleNamespace(stamp=_stamp(v[0], v[1]), frame_id=v[2]),
            name=tuple(v[3:names_end]), position=tuple(v[names_end:position_end]),
            velocity=tuple(v[position_end:velocity_end]), effort=tuple(v[velocity_end:]))
    return build


def _imu(cdr):
    """Read a sensor_msgs/Imu through `cdr`; return the builder of its view."""
    cdr.header()
    for count in (4, 9, 3, 9, 3, 9):
        cdr.doubles(count)

    def build(v):
        return SimpleNamespace(
            header=SimpleNamespace(stamp=_stamp(v[0], v[1]), frame_id=v[2]),
            orientation=SimpleNamespace(x=v[3], y=v[4], z=v[5], w=v[6]),
            orientation_covariance=tuple(v[7:16]),
            angular_velocity=SimpleNamespace(x=v[16], y=v[17], z=v[18]),
            angular_velocity_covariance=tuple(v[19:28]),
            linear_acceleration=SimpleNamespace(x=v[28], y=v[29], z=v[30]),
            linear_acceleration_covariance=tuple(v[31:40]))
    return build


def _float64_multi_array(cdr):
    """Read a std_msgs/Float64MultiArray through `cdr`; return the builder of its view."""
    # The sizes and strides are no values of the layout: they are part of its structure.
    sizes = []
    for _ in range(cdr.count(12)):
        cdr.string()
        sizes.append((cdr.uint32(), cdr.uint32()))
    data_offset = cdr.uint32()
    cdr.double_sequence()
    dims_end = len(sizes)

    def build(v):
        dims = [SimpleNamespace(label=label, size=size, stride=stride)
                for label, (size, stride) in zip(v[:dims_end], sizes)]
        return SimpleNamespace(layout=SimpleNamespace(dim=dims, data_offset=data_offset),
                               data=tuple(v[dims_end:]))
    return build


joint_state = _reader(_joint_state, 'joint_states',
                      "Return a sensor_msgs/JointState's fields from its CDR bytes.")
imu = _reader(_imu, 'imu/data', "Return a sensor_msgs/Imu's fields from its CDR bytes.")
float64_multi_array = _reader(_float64_multi_array, 'Float64MultiArray',
                              "Return a std_msgs/Float64MultiArray's fields from its CDR bytes.")


def raw_reader(callback, reader, log):
    """
    Return a raw-subscription callback that hands `callback` the message `reader` reads.

    Bytes `reader` refuses are logged on `log` (an rclpy logger, throttled to once a
    second) and dropped.
    """
    def on_bytes(data):
        try:
            view = reader(data)
        except ValueError as exc:
            log.warning(f'message dropped: {exc}', throttle_duration_sec=1.0)
            return None
        return callback(view)
    return on_bytes
