"""
The serial protocol between the node and the step-generating microcontroller (v2.0).

Spec for firmware authors: doc/stepper_protocol.md. Every frame, both ways::

    START 0xA5 | LEN | SEQ | TYPE | DATA (LEN bytes) | CRC

LEN is the number of DATA bytes (0..32), SEQ the host's sequence number (a reply
carries the SEQ of the command it answers), CRC the CRC-8/SMBUS (polynomial 0x07,
initial value 0, no reflection, no final XOR) of LEN, SEQ, TYPE and DATA.
Multi-byte fields are little-endian (the ATmega's own order). Every command is
answered by one ACK (type 0x80, DATA = command type then the command's reply
fields) or one NAK (type 0x81, DATA = command type, error code).

This module holds the constants, the CRC, frame encoding, a byte-wise
`FrameParser` shared by the link and the emulator, and the DATA layouts.
"""

import dataclasses
import struct

PROTOCOL_MAJOR = 2
PROTOCOL_MINOR = 0

START = 0xA5
MAX_DATA = 32
HEADER_LEN = 4  # START, LEN, SEQ, TYPE
FRAME_OVERHEAD = HEADER_LEN + 1  # plus CRC

# Commands (host -> device).
CMD_GET_VERSION = 0x01
CMD_GET_STATUS = 0x02
CMD_MOVE_TO = 0x10
CMD_STOP = 0x11
CMD_HOME = 0x12
CMD_CLEAR_FAULTS = 0x13
CMD_CONFIGURE = 0x14
COMMAND_NAMES = {
    CMD_GET_VERSION: 'GET_VERSION', CMD_GET_STATUS: 'GET_STATUS', CMD_MOVE_TO: 'MOVE_TO',
    CMD_STOP: 'STOP', CMD_HOME: 'HOME', CMD_CLEAR_FAULTS: 'CLEAR_FAULTS',
    CMD_CONFIGURE: 'CONFIGURE',
}
# Queries are always executed; the others are not repeated for a duplicate frame.
QUERY_COMMANDS = (CMD_GET_VERSION, CMD_GET_STATUS)

# Replies (device -> host).
REPLY_ACK = 0x80
REPLY_NAK = 0x81

# NAK error codes.
ERR_BAD_CRC = 0x01
ERR_BAD_LENGTH = 0x02
ERR_UNKNOWN_COMMAND = 0x03
ERR_BAD_ARGUMENT = 0x04
ERR_OUT_OF_RANGE = 0x05
ERR_FAULT_ACTIVE = 0x06
ERR_NOT_HOMED = 0x07
ERR_BUSY = 0x08
ERROR_NAMES = {
    ERR_BAD_CRC: 'BAD_CRC', ERR_BAD_LENGTH: 'BAD_LENGTH',
    ERR_UNKNOWN_COMMAND: 'UNKNOWN_COMMAND', ERR_BAD_ARGUMENT: 'BAD_ARGUMENT',
    ERR_OUT_OF_RANGE: 'OUT_OF_RANGE', ERR_FAULT_ACTIVE: 'FAULT_ACTIVE',
    ERR_NOT_HOMED: 'NOT_HOMED', ERR_BUSY: 'BUSY',
}

# Device states.
STATE_IDLE = 0
STATE_MOVING = 1
STATE_HOMING = 2
STATE_STOPPING = 3
STATE_FAULT = 4
STATE_NAMES = {STATE_IDLE: 'IDLE', STATE_MOVING: 'MOVING', STATE_HOMING: 'HOMING',
               STATE_STOPPING: 'STOPPING', STATE_FAULT: 'FAULT'}

# Fault bits (latched until CLEAR_FAULTS).
FAULT_STALL = 0x01
FAULT_LOST_STEPS = 0x02
FAULT_HOME_FAILED = 0x04
FAULT_HOST_LOST = 0x08
FAULT_NAMES = {FAULT_STALL: 'STALL', FAULT_LOST_STEPS: 'LOST_STEPS',
               FAULT_HOME_FAILED: 'HOME_FAILED', FAULT_HOST_LOST: 'HOST_LOST'}

# Host-loss watchdog at power-up: a move is braked when no valid frame came for this long.
DEFAULT_WATCHDOG_MS = 500

# Flag bits.
FLAG_HOMED = 0x01
FLAG_HOME_SWITCH = 0x02

STOP_RAMP = 0
STOP_IMMEDIATE = 1

# DATA layouts (little-endian).
MOVE_TO_FORMAT = '<iHH'       # target steps, rate steps/s, accel steps/s^2
STOP_FORMAT = '<B'            # mode
HOME_FORMAT = '<H'            # homing rate steps/s
CONFIGURE_FORMAT = '<iHHH'    # max steps, max rate, max accel, watchdog ms (0 = off)
VERSION_FORMAT = '<BBB'       # protocol major, minor, max DATA length
STATUS_FORMAT = '<iihBBBH'    # position, target, velocity, state, faults, flags, lost
NAK_FORMAT = '<BB'            # command, error code

COMMAND_DATA_LEN = {
    CMD_GET_VERSION: 0, CMD_GET_STATUS: 0, CMD_MOVE_TO: struct.calcsize(MOVE_TO_FORMAT),
    CMD_STOP: struct.calcsize(STOP_FORMAT), CMD_HOME: struct.calcsize(HOME_FORMAT),
    CMD_CLEAR_FAULTS: 0, CMD_CONFIGURE: struct.calcsize(CONFIGURE_FORMAT),
}


def _crc8_bitwise(data, crc=0x00):
    """Return the CRC-8/SMBUS of `data` bit by bit (the definition; builds the table)."""
    for byte in bytes(data):
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


# One entry per byte value: the bit loop costs ~9 us per frame, and the sim and the
# stepper link check two frames every control sample.
_CRC8_TABLE = tuple(_crc8_bitwise(bytes([value])) for value in range(256))


def crc8(data, crc=0x00):
    """Return the CRC-8/SMBUS (poly 0x07, init 0, no reflection) of `data`."""
    table = _CRC8_TABLE
    for byte in bytes(data):
        crc = table[crc ^ byte]
    return crc


def encode_frame(seq, frame_type, data=b''):
    """Return the bytes of one frame: START, LEN, SEQ, TYPE, DATA, CRC."""
    data = bytes(data)
    if len(data) > MAX_DATA:
        raise ValueError(f'frame DATA is {len(data)} bytes, the limit is {MAX_DATA}')
    for name, value in (('sequence number', seq), ('frame type', frame_type)):
        if not isinstance(value, int) or not 0 <= value <= 0xFF:
            raise ValueError(f'{name} must be a byte, got {value!r}')
    body = bytes([len(data), seq, frame_type]) + data
    return bytes([START]) + body + bytes([crc8(body)])


@dataclasses.dataclass(frozen=True)
class Frame:
    """One received frame: sequence number, type, DATA, and whether its CRC matched."""

    seq: int
    frame_type: int
    data: bytes
    crc_ok: bool = True


class FrameParser:
    """
    Byte-wise frame parser: feed it bytes, collect whole frames.

    Bytes before a START byte are skipped. A LEN above MAX_DATA means the START
    was noise: it is dropped and the search goes on from the next byte. A frame
    whose CRC does not match is returned with `crc_ok=False` (the device NAKs it
    with BAD_CRC) and only its START byte is dropped: the search goes on from the
    byte after it, so a damaged LEN cannot swallow the frames behind it. `expire()`
    gives up a partial frame the same way (the firmware does that after an
    inter-byte gap) and returns whatever whole frames the rest still holds.
    """

    def __init__(self):
        """Start with an empty buffer."""
        self._buffer = bytearray()
        self.crc_errors = 0
        self.dropped_bytes = 0

    def reset(self):
        """Drop any partial frame and everything behind it."""
        self.dropped_bytes += len(self._buffer)
        self._buffer.clear()

    def expire(self):
        """Give up the partial frame byte by byte; return the whole frames found behind it."""
        frames = []
        while self._buffer:
            self.dropped_bytes += 1
            del self._buffer[:1]
            frames.extend(self.feed(b''))
        return frames

    @property
    def pending(self):
        """Return the number of buffered bytes of an unfinished frame."""
        return len(self._buffer)

    def feed(self, data):
        """Add bytes; return the list of complete `Frame`s they finish."""
        self._buffer.extend(data)
        frames = []
        buf = self._buffer
        while True:
            start = buf.find(START)
            if start < 0:
                self.dropped_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.dropped_bytes += start
                del buf[:start]
            if len(buf) < 2:
                break
            length = buf[1]
            if length > MAX_DATA:
                self.dropped_bytes += 1
                del buf[:1]
                continue
            total = FRAME_OVERHEAD + length
            if len(buf) < total:
                break
            body = bytes(buf[1:total - 1])
            if crc8(body) != buf[total - 1]:
                self.crc_errors += 1
                frames.append(Frame(body[1], body[2], body[3:], False))
                self.dropped_bytes += 1
                del buf[:1]
                continue
            frames.append(Frame(body[1], body[2], body[3:], True))
            del buf[:total]
        return frames


@dataclasses.dataclass(frozen=True)
class StepperStatus:
    """The device's report: positions in steps, velocity steps/s, state, faults, flags."""

    position_steps: int
    target_steps: int
    velocity_steps_s: int
    state: int
    faults: int
    flags: int
    lost_steps: int

    @property
    def state_name(self):
        """Return the state as text (IDLE, MOVING, HOMING, STOPPING, FAULT)."""
        return STATE_NAMES.get(self.state, f'UNKNOWN({self.state})')

    @property
    def fault_names(self):
        """Return the names of the latched fault bits."""
        return tuple(name for bit, name in FAULT_NAMES.items() if self.faults & bit)

    @property
    def homed(self):
        """Return True once the device has found its home switch."""
        return bool(self.flags & FLAG_HOMED)

    @property
    def home_switch(self):
        """Return True while the home switch is closed."""
        return bool(self.flags & FLAG_HOME_SWITCH)

    @property
    def moving(self):
        """Return True while the device is moving, homing or braking."""
        return self.state in (STATE_MOVING, STATE_HOMING, STATE_STOPPING)

    def pack(self):
        """Return the 15 status DATA bytes."""
        return struct.pack(STATUS_FORMAT, self.position_steps, self.target_steps,
                           _clamp(self.velocity_steps_s, -32768, 32767), self.state,
                           self.faults, self.flags, _clamp(self.lost_steps, 0, 0xFFFF))

    @classmethod
    def unpack(cls, data):
        """Decode the 15 status DATA bytes."""
        if len(data) != struct.calcsize(STATUS_FORMAT):
            raise ValueError(f'status DATA must be {struct.calcsize(STATUS_FORMAT)} bytes, '
                             f'got {len(data)}')
        return cls(*struct.unpack(STATUS_FORMAT, bytes(data)))


def _clamp(value, low, high):
    return min(max(int(value), low), high)


def _check_u16(value, name, minimum=0):
    if isinstance(value, bool) or int(value) != value or not minimum <= value <= 0xFFFF:
        raise ValueError(f'{name} must be a whole number {minimum}..65535, got {value!r}')
    return int(value)


def _check_i32(value, name):
    if isinstance(value, bool) or int(value) != value or not -2**31 <= value < 2**31:
        raise ValueError(f'{name} must be a whole 32-bit signed number, got {value!r}')
    return int(value)


def pack_move_to(target_steps, rate_steps_s, accel_steps_s2):
    """Return MOVE_TO DATA: int32 target, uint16 rate (steps/s), uint16 accel (steps/s^2)."""
    return struct.pack(MOVE_TO_FORMAT, _check_i32(target_steps, 'target'),
                       _check_u16(rate_steps_s, 'step rate (steps/s)'),
                       _check_u16(accel_steps_s2, 'step acceleration (steps/s^2)'))


def pack_home(rate_steps_s):
    """Return HOME DATA: uint16 homing rate (steps/s)."""
    return struct.pack(HOME_FORMAT, _check_u16(rate_steps_s, 'homing rate (steps/s)'))


def pack_stop(immediate=False):
    """Return STOP DATA: 0 to brake on the ramp, 1 to stop at once."""
    return struct.pack(STOP_FORMAT, STOP_IMMEDIATE if immediate else STOP_RAMP)


def pack_configure(max_steps, max_rate_steps_s, max_accel_steps_s2,
                   watchdog_ms=DEFAULT_WATCHDOG_MS):
    """Return CONFIGURE DATA: int32 max steps, uint16 max rate, max accel, watchdog ms."""
    return struct.pack(CONFIGURE_FORMAT, _check_i32(max_steps, 'max steps'),
                       _check_u16(max_rate_steps_s, 'max step rate (steps/s)'),
                       _check_u16(max_accel_steps_s2, 'max step acceleration (steps/s^2)'),
                       _check_u16(watchdog_ms, 'watchdog (ms, 0 = off)'))


def pack_version(max_data=MAX_DATA):
    """Return GET_VERSION reply fields: protocol major, minor, max DATA length."""
    return struct.pack(VERSION_FORMAT, PROTOCOL_MAJOR, PROTOCOL_MINOR, max_data)


def command_name(command):
    """Return a command's name (or its hex code if unknown)."""
    return COMMAND_NAMES.get(command, f'0x{command:02X}')


def error_name(code):
    """Return a NAK error code's name (or its hex code if unknown)."""
    return ERROR_NAMES.get(code, f'0x{code:02X}')
