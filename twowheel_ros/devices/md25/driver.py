"""
Driver for the Devantech MD25 dual H-bridge over I2C (smbus2) or serial (pyserial).

`Md25Driver(transport)` holds the device logic (retries, plausibility checks, volts to
speed byte, state it has written); a transport (`Md25I2c`, `Md25Serial`, both in this
module) only moves bytes. The bus or port object is injected, so tests run against
`twowheel_ros.devices.md25.emulator` and the robot runs on `smbus2.SMBus` or `serial.Serial`.
Facts: the Devantech MD25 I2C and serial documentation, and PX4's MD25 driver.

Errors (all `Md25Error`):
- `Md25BusError`: a transaction failed (I2C OSError such as a NACK or a timeout, a short
  or garbled serial reply) on every one of its 1 + `retries` attempts. `.operation`
  names what was being done, `.attempts` how often it was tried.
- `Md25DataError`: a reply arrived but cannot be right (encoder jump faster than the
  wheel can turn, battery below `min_battery_v` or above `max_battery_v`, mode or
  acceleration out of range); the value is not used and not cached.
- `Md25OpenError`: the bus or port does not exist or cannot be opened; names it.
- `Md25UnsupportedError`: the firmware revision or the transport lacks the feature.
Counters of all of it are in `driver.stats` (`Md25Stats`).
"""

import dataclasses
import math
import struct
import time

from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.md25.output import SPEED_MAX
from twowheel_ros.devices.md25.output import SPEED_MIN
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.devices.md25.registers import ADDRESS_SEQUENCE
from twowheel_ros.devices.md25.registers import CMD_REGULATION_OFF
from twowheel_ros.devices.md25.registers import CMD_REGULATION_ON
from twowheel_ros.devices.md25.registers import CMD_RESET_ENCODERS
from twowheel_ros.devices.md25.registers import CMD_TIMEOUT_OFF
from twowheel_ros.devices.md25.registers import CMD_TIMEOUT_ON
from twowheel_ros.devices.md25.registers import DEFAULT_ADDRESS
from twowheel_ros.devices.md25.registers import MAX_ADDRESS
from twowheel_ros.devices.md25.registers import MIN_ADDRESS
from twowheel_ros.devices.md25.registers import NUM_REGISTERS
from twowheel_ros.devices.md25.registers import REG_ACCEL
from twowheel_ros.devices.md25.registers import REG_BATTERY
from twowheel_ros.devices.md25.registers import REG_COMMAND
from twowheel_ros.devices.md25.registers import REG_CURRENT1
from twowheel_ros.devices.md25.registers import REG_CURRENT2
from twowheel_ros.devices.md25.registers import REG_ENC1
from twowheel_ros.devices.md25.registers import REG_MODE
from twowheel_ros.devices.md25.registers import REG_REVISION
from twowheel_ros.devices.md25.registers import REG_SPEED1
from twowheel_ros.devices.md25.registers import REG_SPEED2
from twowheel_ros.devices.md25.registers import SERIAL_CODE
from twowheel_ros.devices.md25.registers import SERIAL_SYNC
from twowheel_ros.devices.md25.registers import TIMEOUT_MIN_REVISION

# The documented minimum is 5 ms between the four address-change writes; 1 ms margin.
ADDRESS_CHANGE_GAP_S = 0.006

# EMG30 no-load speed is 216 rpm = 1296 counts/s at 12 V; 2500 counts/s leaves room for
# a charged battery and a back-driven wheel while still catching a corrupted byte.
DEFAULT_MAX_WHEEL_RATE_COUNTS_S = 2500.0
DEFAULT_ENCODER_JUMP_MARGIN_COUNTS = 20
# A jump refused this many cycles in a row, the readings consistent among themselves,
# is a counter glitch: the counts are offset so the angle carries on from the last one.
DEFAULT_ENCODER_REBASE_AFTER = 3
DEFAULT_MIN_BATTERY_V = 5.0
DEFAULT_MAX_BATTERY_V = 16.0
# PX4 and the Arduino libraries clock the MD25 at 100 kHz; no faster rate is documented.
I2C_CLOCK_HZ = 100_000
# Serial line settings the board is run at (8 data bits, no parity, 2 stop bits).
SERIAL_DEFAULT_BAUD = 38400
SERIAL_DEFAULT_STOPBITS = 2
# What the per-cycle serial queries cost on the line, sent plus received bytes: GET
# ENCODERS (2 + 8), GET MODE (2 + 1), GET ACCELERATION (2 + 1), SET SPEED 1 and 2 (6).
SERIAL_BYTES_PER_CYCLE = 10 + 3 + 3 + 6

SERIAL_GET = {'speed1': SERIAL_CODE['get_speed1'], 'speed2': SERIAL_CODE['get_speed2'],
              'encoders': SERIAL_CODE['get_encoders'], 'battery': SERIAL_CODE['get_volts'],
              'current1': SERIAL_CODE['get_current1'], 'current2': SERIAL_CODE['get_current2'],
              'revision': SERIAL_CODE['get_version'], 'accel': SERIAL_CODE['get_accel'],
              'mode': SERIAL_CODE['get_mode'], 'vi': SERIAL_CODE['get_vi']}
SERIAL_SET_SPEED1 = SERIAL_CODE['set_speed1']
SERIAL_SET_SPEED2 = SERIAL_CODE['set_speed2']
SERIAL_SET_ACCEL = SERIAL_CODE['set_accel']
SERIAL_SET_MODE = SERIAL_CODE['set_mode']
# I2C command-register codes -> the serial command that does the same.
SERIAL_FOR_COMMAND = {CMD_RESET_ENCODERS: SERIAL_CODE['reset_encoders'],
                      CMD_REGULATION_OFF: SERIAL_CODE['regulation_off'],
                      CMD_REGULATION_ON: SERIAL_CODE['regulation_on'],
                      CMD_TIMEOUT_OFF: SERIAL_CODE['timeout_off'],
                      CMD_TIMEOUT_ON: SERIAL_CODE['timeout_on']}
I2C_REGISTER = {'speed1': REG_SPEED1, 'speed2': REG_SPEED2, 'battery': REG_BATTERY,
                'current1': REG_CURRENT1, 'current2': REG_CURRENT2,
                'revision': REG_REVISION, 'accel': REG_ACCEL, 'mode': REG_MODE}


class Md25Error(Exception):
    """Base of every MD25 driver error."""


class Md25BusError(Md25Error):
    """A bus transaction failed on every attempt (NACK, timeout, bad serial reply)."""

    def __init__(self, message, operation=None, attempts=None):
        """Record the failed operation and the number of attempts made."""
        super().__init__(message)
        self.operation = operation
        self.attempts = attempts


class Md25ReplyError(Md25Error):
    """A serial reply was short or had stray bytes (a transport error; retried)."""


class Md25DataError(Md25Error):
    """A reply that cannot be right: flagged and not used."""


class Md25OpenError(Md25Error):
    """The I2C bus or serial port does not exist or cannot be opened."""


class Md25UnsupportedError(Md25Error):
    """The firmware revision or the transport does not have this feature."""


@dataclasses.dataclass
class Md25Stats:
    """
    Counters of the driver's bus traffic and its failures.

    operations: transport calls attempted (a retry counts again); retries: attempts
    after a failed one; io_errors: failed attempts; bus_errors: operations that failed
    on every attempt (raised as Md25BusError); data_errors: implausible replies
    (raised as Md25DataError); deadline_misses: operations given up because the next
    attempt would not fit in the cycle's deadline; resets_detected: board resets or
    brown-outs seen (mode or acceleration read back changed, battery below the
    minimum); reinitialisations: full initialisations run after one; encoder_rebases:
    encoder jumps taken as a new baseline after being refused `encoder_rebase_after`
    cycles in a row (the counts offset so the angle does not jump).
    """

    operations: int = 0
    retries: int = 0
    io_errors: int = 0
    bus_errors: int = 0
    data_errors: int = 0
    deadline_misses: int = 0
    resets_detected: int = 0
    reinitialisations: int = 0
    encoder_rebases: int = 0

    def as_dict(self):
        """Return the counters as a plain dict."""
        return dataclasses.asdict(self)


def _wrap32(value):
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & 0x80000000 else value


def _check_address(address):
    address = int(address)
    if 0xB0 <= address <= 0xBE:
        raise ValueError(f'MD25 address {address:#x} is the 8-bit form; smbus2 needs the '
                         f'7-bit address {address >> 1:#x}')
    if not MIN_ADDRESS <= address <= MAX_ADDRESS:
        raise ValueError(f'MD25 7-bit I2C address must be 0x58..0x5F, got {address:#x}')
    return address


def line_budget(transport, rate_hz):
    """
    Return the bus load of MD25 cycles at `rate_hz` on `transport`: a dict of figures.

    bits_per_cycle (transport.bits_per_cycle), line_bits_per_s, cycle_s (the bus
    time of one cycle), utilisation (fraction of the line) and max_rate_hz.
    """
    if not rate_hz > 0:
        raise ValueError(f'cycle rate must be positive, got {rate_hz}')
    bits = transport.bits_per_cycle()
    line = transport.line_bits_per_s
    return {'bits_per_cycle': bits, 'line_bits_per_s': line, 'cycle_s': bits / line,
            'utilisation': bits * rate_hz / line, 'max_rate_hz': line / bits}


def check_cycle_budget(transport, rate_hz, deadline_s=None):
    """Raise ValueError, with the figures, if cycles at `rate_hz` cannot fit the line."""
    budget = line_budget(transport, rate_hz)
    where = f'{transport.name} at {transport.line_description}'
    if budget['utilisation'] > 1.0:
        raise ValueError(
            f'MD25 cycle rate {rate_hz:.0f} Hz does not fit on {where}: a cycle is '
            f'{budget["bits_per_cycle"] / 8:.0f} bytes, {budget["cycle_s"] * 1e3:.2f} ms '
            f'of line time, {budget["utilisation"] * 100:.0f} % of the line; at most '
            f'{math.floor(budget["max_rate_hz"])} Hz (or a faster line)')
    if deadline_s is not None and budget['cycle_s'] > deadline_s:
        raise ValueError(
            f'MD25 cycle deadline {deadline_s * 1e3:.2f} ms is shorter than '
            f'one cycle on {where} ({budget["cycle_s"] * 1e3:.2f} ms)')
    if deadline_s is not None and deadline_s > 1.0 / rate_hz:
        raise ValueError(
            f'MD25 cycle deadline {deadline_s * 1e3:.2f} ms is longer than the '
            f'cycle period {1e3 / rate_hz:.2f} ms')
    return budget


class Md25I2c:
    """
    MD25 transport over an smbus2.SMBus-like bus.

    Reads are register write + repeated start + read (read_i2c_block_data /
    read_byte_data). Speeds go as two single-register writes by default (the documented
    transaction); `block_speed_write=True` sends both in one auto-incrementing write,
    which the documentation does not confirm for writes.
    """

    name_prefix = 'I2C'

    def __init__(self, bus, address=DEFAULT_ADDRESS, block_speed_write=False, name=None,
                 clock_hz=I2C_CLOCK_HZ):
        """Use bus (smbus2-like) to talk to the board at 7-bit address."""
        if not 0 < clock_hz <= I2C_CLOCK_HZ:
            raise ValueError(f'MD25 I2C clock must be 1..{I2C_CLOCK_HZ} Hz (the fastest rate '
                             f'the board is known to run at), got {clock_hz}')
        self.bus = bus
        self.address = _check_address(address)
        self.block_speed_write = bool(block_speed_write)
        self.clock_hz = clock_hz
        self._name = name

    @property
    def line_bits_per_s(self):
        """Return the bus clock: bits per second on the wire."""
        return float(self.clock_hz)

    @property
    def line_description(self):
        """Describe the bus speed for budget messages."""
        return f'{self.clock_hz / 1e3:.0f} kHz I2C'

    def bits_per_cycle(self):
        """
        Return the bus bits of one cycle: the 17-register burst read and the speed write.

        Every I2C byte is 9 clocks (8 bits and the acknowledge), start, repeated start
        and stop one each: the read is address, register, address again and 17 data
        bytes; each speed write is address, register and data.
        """
        read_bits = 9 * (3 + NUM_REGISTERS) + 3
        write_bits = 9 * 4 + 2 if self.block_speed_write else 2 * (9 * 3 + 2)
        return read_bits + write_bits

    def read_cycle(self):
        """Read registers 0..16 in one burst (latches both encoders); return the state."""
        data = bytes(self.bus.read_i2c_block_data(self.address, REG_SPEED1, NUM_REGISTERS))
        if len(data) != NUM_REGISTERS:
            raise Md25ReplyError(f'register burst returned {len(data)} of {NUM_REGISTERS} '
                                 f'bytes')
        return {'encoders': data[REG_ENC1:REG_ENC1 + 8], 'mode': data[REG_MODE],
                'accel': data[REG_ACCEL], 'battery': data[REG_BATTERY],
                'currents': (data[REG_CURRENT1], data[REG_CURRENT2]),
                'revision': data[REG_REVISION]}

    @property
    def name(self):
        """Describe the bus and address for error messages."""
        where = self._name or type(self.bus).__name__
        return f'I2C {where} address {self.address:#04x}'

    def read_encoders_raw(self):
        """Read 8 bytes from register 2 (latches both counters); return bytes."""
        data = bytes(self.bus.read_i2c_block_data(self.address, REG_ENC1, 8))
        if len(data) != 8:
            raise Md25ReplyError(f'encoder read returned {len(data)} of 8 bytes')
        return data

    def read_value(self, name):
        """Read one named byte register."""
        return int(self.bus.read_byte_data(self.address, I2C_REGISTER[name])) & 0xFF

    def read_vi(self):
        """Read battery, current 1, current 2 (registers 10..12) in one transaction."""
        data = bytes(self.bus.read_i2c_block_data(self.address, REG_BATTERY, 3))
        if len(data) != 3:
            raise Md25ReplyError(f'volts/current read returned {len(data)} of 3 bytes')
        return data

    def write_speeds(self, byte1, byte2):
        """Write the two speed registers (raw bytes)."""
        if self.block_speed_write:
            self.bus.write_i2c_block_data(self.address, REG_SPEED1, [byte1, byte2])
        else:
            self.bus.write_byte_data(self.address, REG_SPEED1, byte1)
            self.bus.write_byte_data(self.address, REG_SPEED2, byte2)

    def write_speed(self, index, byte):
        """Write one speed register (index 0 or 1)."""
        self.bus.write_byte_data(self.address, REG_SPEED1 + index, byte)

    def write_accel(self, value):
        """Write the acceleration register."""
        self.bus.write_byte_data(self.address, REG_ACCEL, value)

    def write_mode(self, value):
        """Write the mode register."""
        self.bus.write_byte_data(self.address, REG_MODE, value)

    def command(self, code):
        """Write one byte to the command register."""
        self.bus.write_byte_data(self.address, REG_COMMAND, code)

    def address_command(self, code):
        """Write one byte of the address-change sequence to the command register."""
        self.command(code)

    def close(self):
        """Close the bus if it can be closed."""
        close = getattr(self.bus, 'close', None)
        if close is not None:
            close()


class Md25Serial:
    """
    MD25 transport over a serial.Serial-like port (the serial command set).

    Before each query stale input is discarded; a reply shorter than expected (the
    port's timeout ran out) or followed by stray bytes raises Md25ReplyError, which
    the driver retries. The port's `timeout` (s) bounds each wait.
    """

    def __init__(self, port, name=None):
        """Use port (serial-like: read, write, in_waiting, reset_input_buffer)."""
        self.port = port
        self._name = name

    @property
    def line_bits_per_s(self):
        """Return the payload bytes per second the line carries, in bits (8 per byte)."""
        baud = float(getattr(self.port, 'baudrate', SERIAL_DEFAULT_BAUD))
        return 8.0 * baud / self._bits_per_byte()

    def _bits_per_byte(self):
        # Start bit, 8 data bits, no parity, the stop bits.
        return 9.0 + float(getattr(self.port, 'stopbits', SERIAL_DEFAULT_STOPBITS))

    @property
    def line_description(self):
        """Describe the line settings for budget messages."""
        baud = getattr(self.port, 'baudrate', SERIAL_DEFAULT_BAUD)
        stopbits = getattr(self.port, 'stopbits', SERIAL_DEFAULT_STOPBITS)
        return f'{baud} baud 8N{stopbits:g} ({self._bits_per_byte():g} bits a byte)'

    def bits_per_cycle(self):
        """Return the line bits of one cycle (queries, replies and the speed write)."""
        return 8 * SERIAL_BYTES_PER_CYCLE

    def read_cycle(self):
        """Query encoders, mode and acceleration (no burst exists over serial)."""
        return {'encoders': self.read_encoders_raw(), 'mode': self.read_value('mode'),
                'accel': self.read_value('accel'), 'battery': None, 'currents': None,
                'revision': None}

    @property
    def name(self):
        """Describe the port for error messages."""
        where = self._name or getattr(self.port, 'port', None) or type(self.port).__name__
        return f'serial {where}'

    def _query(self, command, length):
        self.port.reset_input_buffer()
        self.port.write(bytes([SERIAL_SYNC, command]))
        data = self.port.read(length)
        if len(data) != length:
            raise Md25ReplyError(f'short reply to serial command {command:#04x}: '
                                 f'{len(data)} of {length} bytes')
        if self.port.in_waiting:
            self.port.reset_input_buffer()
            raise Md25ReplyError(f'stray bytes after the reply to serial command '
                                 f'{command:#04x}')
        return bytes(data)

    def _send(self, command, *data):
        self.port.write(bytes([SERIAL_SYNC, command, *data]))

    def read_encoders_raw(self):
        """Send GET ENCODERS; return its 8 bytes."""
        return self._query(SERIAL_GET['encoders'], 8)

    def read_value(self, name):
        """Send the GET command for one named value; return the byte."""
        return self._query(SERIAL_GET[name], 1)[0]

    def read_vi(self):
        """Send GET VI; return battery, current 1, current 2."""
        return self._query(SERIAL_GET['vi'], 3)

    def write_speeds(self, byte1, byte2):
        """Send SET SPEED 1 and SET SPEED 2 in one write."""
        self.port.write(bytes([SERIAL_SYNC, SERIAL_SET_SPEED1, byte1,
                               SERIAL_SYNC, SERIAL_SET_SPEED2, byte2]))

    def write_speed(self, index, byte):
        """Send SET SPEED 1 or 2."""
        self._send(SERIAL_SET_SPEED1 + index, byte)

    def write_accel(self, value):
        """Send SET ACCELERATION."""
        self._send(SERIAL_SET_ACCEL, value)

    def write_mode(self, value):
        """Send SET MODE."""
        self._send(SERIAL_SET_MODE, value)

    def command(self, code):
        """Send the serial command equivalent to an I2C command-register code."""
        if code not in SERIAL_FOR_COMMAND:
            raise Md25UnsupportedError(f'command {code:#04x} has no serial equivalent')
        self._send(SERIAL_FOR_COMMAND[code])

    def address_command(self, code):
        """Refuse: the I2C address cannot be changed over the serial interface."""
        raise Md25UnsupportedError('the MD25 I2C address can only be changed over I2C')

    def close(self):
        """Close the port if it can be closed."""
        close = getattr(self.port, 'close', None)
        if close is not None:
            close()


class Md25Driver:
    """
    The MD25 device logic over one transport (Md25I2c or Md25Serial).

    Left is motor 1, right motor 2. `invert_left` / `invert_right` mirror a side: its
    voltage command and its encoder count change sign, so callers always see positive
    = forward. The driver remembers what it wrote or read (`mode`, `accel`,
    `regulation_enabled`, `timeout_enabled`, `speed_registers`, `revision`,
    `battery_v`); None means not known yet. `clock` (s, monotonic) times the encoder
    plausibility check; `sleep(s)` spaces the address-change writes.
    """

    def __init__(self, transport, retries=3, invert_left=False, invert_right=False,
                 max_wheel_rate_counts_s=DEFAULT_MAX_WHEEL_RATE_COUNTS_S,
                 encoder_jump_margin_counts=DEFAULT_ENCODER_JUMP_MARGIN_COUNTS,
                 min_battery_v=DEFAULT_MIN_BATTERY_V, max_battery_v=DEFAULT_MAX_BATTERY_V,
                 clock=time.monotonic, sleep=time.sleep, cycle_rate_hz=None,
                 cycle_deadline_s=None, encoder_rebase_after=DEFAULT_ENCODER_REBASE_AFTER):
        """
        Wrap transport; retries = extra attempts after a failed transaction.

        `cycle_rate_hz`, when given, is checked against the bus: a rate whose cycles
        do not fit on the line is refused with the figures (`line_budget`).
        `cycle_deadline_s` bounds the retries between `begin_cycle` and `end_cycle`.
        """
        retries = int(retries)
        if retries < 0:
            raise ValueError(f'retries must be >= 0, got {retries}')
        if not max_wheel_rate_counts_s > 0:
            raise ValueError('max_wheel_rate_counts_s must be positive, got '
                             f'{max_wheel_rate_counts_s}')
        if not 0 < min_battery_v < max_battery_v:
            raise ValueError(f'need 0 < min_battery_v < max_battery_v, got {min_battery_v}, '
                             f'{max_battery_v}')
        if int(encoder_rebase_after) < 1:
            raise ValueError(f'encoder_rebase_after must be >= 1, got {encoder_rebase_after}')
        self.encoder_rebase_after = int(encoder_rebase_after)
        self.last_rebase_reason = ''
        if cycle_deadline_s is not None and not cycle_deadline_s > 0:
            raise ValueError(f'cycle_deadline_s must be positive, got {cycle_deadline_s}')
        self.transport = transport
        self.retries = retries
        self.cycle_deadline_s = cycle_deadline_s
        if cycle_rate_hz is not None:
            self._check_budget(cycle_rate_hz)
        self.invert_left = bool(invert_left)
        self.invert_right = bool(invert_right)
        self.max_wheel_rate_counts_s = float(max_wheel_rate_counts_s)
        self.encoder_jump_margin_counts = float(encoder_jump_margin_counts)
        self.min_battery_v = float(min_battery_v)
        self.max_battery_v = float(max_battery_v)
        self._clock = clock
        self._sleep = sleep
        self.stats = Md25Stats()
        self.revision = None
        self.mode = None
        self.accel = None
        self.regulation_enabled = None
        self.timeout_enabled = None
        self.speed_registers = None
        self.battery_v = None
        self._encoder_ref = None
        # Counts carried over a board reset, so that the wheel angles stay continuous.
        self._count_offset = (0, 0)
        self._last_counts = None
        self._last_raw = None
        self._rebase_counts = False
        # (counts, time, cycles in a row) of the refused readings since the last accepted.
        self._jump_run = None
        self._deadline_s = None
        # What initialise() set up; a read-back that differs means the board reset.
        self.configured = None
        self.board_state = None
        self.last_reset_reason = ''
        self._reinit_needed = False

    # -- opening -------------------------------------------------------------------------

    @classmethod
    def open_i2c(cls, bus, address=DEFAULT_ADDRESS, block_speed_write=False, **kwargs):
        """Open I2C bus (a number N or '/dev/i2c-N') with smbus2; return a driver."""
        import smbus2
        if isinstance(bus, bool) or not isinstance(bus, (int, str)):
            raise ValueError(f'I2C bus must be a bus number or a /dev/i2c-N path, got {bus!r}')
        path = f'/dev/i2c-{bus}' if isinstance(bus, int) else bus
        address = _check_address(address)
        try:
            smbus = smbus2.SMBus(bus)
        except OSError as exc:
            raise Md25OpenError(f'cannot open I2C bus {path}: {exc.strerror or exc}') from exc
        transport = Md25I2c(smbus, address, block_speed_write=block_speed_write, name=path)
        return cls(transport, **kwargs)

    @classmethod
    def open_serial(cls, port, baudrate=38400, stopbits=2, timeout_s=0.1, **kwargs):
        """Open serial port (8 data bits, no parity, `stopbits`) with pyserial."""
        import serial
        if not isinstance(port, str) or not port:
            raise ValueError(f'serial port must be a device path, got {port!r}')
        try:
            handle = serial.Serial(port, baudrate=int(baudrate), bytesize=serial.EIGHTBITS,
                                   parity=serial.PARITY_NONE, stopbits=stopbits,
                                   timeout=timeout_s)
        except OSError as exc:
            # serial.SerialException is an OSError; bad line settings stay ValueError.
            raise Md25OpenError(f'cannot open serial port {port}: {exc}') from exc
        return cls(Md25Serial(handle, name=port), **kwargs)

    def close(self):
        """Close the transport's bus or port."""
        self.transport.close()

    # -- plumbing ------------------------------------------------------------------------

    def line_budget(self, rate_hz):
        """Return the bus load of cycles at `rate_hz` (see `line_budget`)."""
        return line_budget(self.transport, rate_hz)

    def _check_budget(self, rate_hz):
        check_cycle_budget(self.transport, rate_hz, self.cycle_deadline_s)

    def begin_cycle(self):
        """Start a cycle: retries until `end_cycle` must fit in `cycle_deadline_s`."""
        if self.cycle_deadline_s is not None:
            self._deadline_s = self._clock() + self.cycle_deadline_s

    def end_cycle(self):
        """End the cycle: later operations retry without a deadline."""
        self._deadline_s = None

    def _call(self, operation, func, *args, retry=True):
        attempts = 1 + (self.retries if retry else 0)
        last = None
        made = 0
        started_s = self._clock()
        for attempt in range(attempts):
            if attempt and self._deadline_s is not None:
                # An attempt takes about as long as the last one did: start it only if it fits.
                now_s = self._clock()
                if now_s + (now_s - started_s) / attempt > self._deadline_s:
                    self.stats.deadline_misses += 1
                    self.stats.bus_errors += 1
                    raise Md25BusError(
                        f'MD25 {operation} on {self.transport.name} failed {made} time(s) '
                        f'and the cycle deadline ({self.cycle_deadline_s * 1e3:.1f} ms) '
                        f'leaves no time for another attempt: {last}',
                        operation=operation, attempts=made) from last
            self.stats.operations += 1
            made += 1
            if attempt:
                self.stats.retries += 1
            try:
                return func(*args)
            except (OSError, Md25ReplyError) as exc:
                self.stats.io_errors += 1
                last = exc
        self.stats.bus_errors += 1
        raise Md25BusError(f'MD25 {operation} on {self.transport.name} failed after '
                           f'{attempts} attempt(s): {last}',
                           operation=operation, attempts=attempts) from last

    def _write(self, operation, state, func, *args):
        # A failed write may or may not have reached the board: forget that state.
        try:
            self._call(operation, func, *args)
        except Md25BusError:
            setattr(self, state, None)
            raise

    def forget_state(self):
        """Mark everything the driver knows about the board as unknown (after a reset)."""
        self.mode = None
        self.accel = None
        self.regulation_enabled = None
        self.timeout_enabled = None
        self.speed_registers = None
        self._encoder_ref = None

    def _data_error(self, message):
        self.stats.data_errors += 1
        return Md25DataError(message)

    # -- reads ---------------------------------------------------------------------------

    def read_revision(self):
        """Read the firmware revision (register 13)."""
        self.revision = self._call('read revision', self.transport.read_value, 'revision')
        return self.revision

    def read_mode(self):
        """Read the mode register (0..3)."""
        mode = self._call('read mode', self.transport.read_value, 'mode')
        if mode > 3:
            raise self._data_error(f'MD25 mode register read {mode}, not 0..3: not used')
        self.mode = mode
        return mode

    def read_accel(self):
        """Read the acceleration register (1..10)."""
        accel = self._call('read acceleration', self.transport.read_value, 'accel')
        if not 1 <= accel <= 10:
            raise self._data_error(f'MD25 acceleration read {accel}, not 1..10: not used')
        self.accel = accel
        return accel

    def read_speed_registers(self):
        """Read the raw bytes of the two speed registers."""
        first = self._call('read speed 1', self.transport.read_value, 'speed1')
        second = self._call('read speed 2', self.transport.read_value, 'speed2')
        self.speed_registers = (first, second)
        return self.speed_registers

    def read_counters(self):
        """
        Read both counters with mode and acceleration (one burst on I2C): (enc1, enc2).

        A mode or acceleration that differs from what `initialise` set means the board
        reset: it is counted, the next speed write re-initialises first, and if the
        counters restarted at 0 the counts carry on from the last reading instead.
        """
        state = self._call('read encoders', self.transport.read_cycle)
        self.board_state = state
        now = self._clock()
        if state['battery'] is not None:
            self._note_battery(state['battery'])
        if self.configured is not None and not self._reinit_needed:
            changed = [f'{name} {state[name]} (set {want})'
                       for name, want in self.configured.items() if state[name] != want]
            if changed:
                self._reset_detected('board reads ' + ', '.join(changed))
        raw = struct.unpack('>ii', state['encoders'])
        if self._rebase_counts:
            self._rebase_counts = False
            self._encoder_ref = None
            last = self._last_raw
            if last is not None and not self._within_reach(raw, last[0], now - last[1]):
                # The counters restarted at 0 with the board: continue from the last counts.
                self._count_offset = self._last_counts
        counts = tuple(_wrap32(c + o) for c, o in zip(raw, self._count_offset))
        ref = self._encoder_ref
        if ref is not None and not self._within_reach(counts, ref[0], now - ref[1]):
            counts = self._refuse_or_rebase(counts, ref, now)
        self._jump_run = None
        self._encoder_ref = (counts, now)
        self._last_counts = counts
        self._last_raw = (raw, now)
        return counts

    def _refuse_or_rebase(self, counts, ref, now):
        # Refuse an implausible jump; once the same jumped counts have come back
        # consistently `encoder_rebase_after` times, offset them onto the last accepted.
        dt_s = max(0.0, now - ref[1])
        jumps = [_wrap32(counts[i] - ref[0][i]) for i in (0, 1)]
        run = self._jump_run
        if run is not None and self._within_reach(counts, run[0], now - run[1]):
            in_row = run[2] + 1
        else:
            in_row = 1
        self._jump_run = (counts, now, in_row)
        index = 0 if abs(jumps[0]) >= abs(jumps[1]) else 1
        if in_row <= self.encoder_rebase_after:
            raise self._data_error(
                f'MD25 encoder {index + 1} jumped {jumps[index]} counts in {dt_s:.4f} s (at '
                f'most {self._reach(dt_s):.0f} possible): reading not used')
        limit = self._reach(dt_s)
        shift = tuple(-j if abs(j) > limit else 0 for j in jumps)
        self._count_offset = tuple(
            _wrap32(o + d) for o, d in zip(self._count_offset, shift))
        self.stats.encoder_rebases += 1
        self.last_rebase_reason = (
            f'encoder {index + 1} jumped {jumps[index]} counts and stayed there for '
            f'{self.encoder_rebase_after} readings: taken as the new baseline, offset by '
            f'{shift[index]} counts')
        return tuple(_wrap32(c + d) for c, d in zip(counts, shift))

    def _reach(self, dt_s):
        return self.max_wheel_rate_counts_s * max(0.0, dt_s) + self.encoder_jump_margin_counts

    def _within_reach(self, counts, ref_counts, dt_s):
        limit = self._reach(dt_s)
        return all(abs(_wrap32(c - r)) <= limit for c, r in zip(counts, ref_counts))

    def _reset_detected(self, reason):
        self.stats.resets_detected += 1
        self.last_reset_reason = reason
        self._reinit_needed = True
        self._rebase_counts = True
        self.forget_state()

    @property
    def cycle_currents_a(self):
        """Return the motor currents (A) the last cycle's burst read, or None (serial)."""
        state = self.board_state
        if state is None or state.get('currents') is None:
            return None
        return state['currents'][0] / 10.0, state['currents'][1] / 10.0

    def read_encoders(self):
        """Read both encoders in one latched transaction: (left, right) counts, + forward."""
        enc1, enc2 = self.read_counters()
        left = _wrap32(-enc1) if self.invert_left else enc1
        right = _wrap32(-enc2) if self.invert_right else enc2
        return left, right

    def resync_encoders(self):
        """Accept the next encoder reading whatever it is (after a known board reset)."""
        self._encoder_ref = None

    def _note_battery(self, raw):
        # Cache a plausible reading; so low a supply may have reset the board.
        volts = raw / 10.0
        if volts < self.min_battery_v and not self._reinit_needed:
            self._reset_detected(f'battery {volts:.1f} V below {self.min_battery_v:.1f} V')
        if self.min_battery_v <= volts <= self.max_battery_v:
            self.battery_v = volts
        return volts

    def _check_battery(self, raw):
        volts = self._note_battery(raw)
        if not self.min_battery_v <= volts <= self.max_battery_v:
            raise self._data_error(
                f'MD25 battery reading {volts:.1f} V is outside {self.min_battery_v:.1f}..'
                f'{self.max_battery_v:.1f} V: not used')
        self.battery_v = volts
        return volts

    def read_battery_v(self):
        """Read the battery voltage (V); it is cached for set_voltages."""
        raw = self._call('read battery', self.transport.read_value, 'battery')
        return self._check_battery(raw)

    def read_currents_a(self):
        """Read the motor currents (A, about 0.1 A per count): (left, right)."""
        first = self._call('read current 1', self.transport.read_value, 'current1')
        second = self._call('read current 2', self.transport.read_value, 'current2')
        return first / 10.0, second / 10.0

    def read_power(self):
        """Read battery (V, cached) and both currents (A) in one transaction."""
        raw = self._call('read volts and currents', self.transport.read_vi)
        volts = self._check_battery(raw[0])
        return volts, raw[1] / 10.0, raw[2] / 10.0

    # -- writes --------------------------------------------------------------------------

    def _encode_speed(self, value):
        if isinstance(value, bool) or int(value) != value \
                or not SPEED_MIN <= value <= SPEED_MAX:
            raise ValueError(f'MD25 signed speed must be an integer {SPEED_MIN}..{SPEED_MAX}, '
                             f'got {value!r}')
        value = int(value)
        if self.mode in (0, 2):
            return value + 128
        return value & 0xFF

    def write_speeds(self, speed1, speed2):
        """
        Write both speed registers from signed values (-128..127, 0 = stop).

        Encoded for the present mode: offset by 128 in modes 0/2, two's complement in
        modes 1/3 (in modes 2/3 the values are speed and turn). Reads the mode first if
        it is not known.
        """
        if self.mode is None:
            self.read_mode()
        bytes_out = (self._encode_speed(speed1), self._encode_speed(speed2))
        self._write('write speeds', 'speed_registers', self.transport.write_speeds,
                    *bytes_out)
        self.speed_registers = bytes_out
        return bytes_out

    def set_voltages(self, left_v, right_v, battery_v=None):
        """
        Command motor voltages; return the signed speed values written (motor 1, 2).

        Each voltage becomes speed = volts / battery_v * 127 (md25_output.volts_to_speed),
        clamped to -128..127 and rounded to the nearest integer (Python round: exact
        halves go to the even value), so the error is within half a step, battery_v/254.
        battery_v defaults to the last good reading (read_battery_v or read_power; read
        now if there is none). Needs mode 0 or 1.
        """
        for name, value in (('left_v', left_v), ('right_v', right_v)):
            if not math.isfinite(value):
                raise ValueError(f'MD25 voltage command {name} must be finite, got {value}')
        if battery_v is None:
            battery_v = self.battery_v if self.battery_v is not None else self.read_battery_v()
        if not battery_v > 0:
            raise ValueError(f'battery_v must be positive, got {battery_v}')
        self.reinitialise_if_reset()
        if self.mode is None:
            self.read_mode()
        if self.mode not in (0, 1):
            raise Md25Error(f'voltage commands need MD25 mode 0 or 1, the board is in mode '
                            f'{self.mode} (call initialise())')
        left_v = -left_v if self.invert_left else left_v
        right_v = -right_v if self.invert_right else right_v
        speeds = (volts_to_speed(left_v, battery_v), volts_to_speed(right_v, battery_v))
        self.write_speeds(*speeds)
        return speeds

    def stop(self):
        """
        Command zero speed on both motors (and zero turn in modes 2/3), in any mode.

        The mode is read first, never assumed: after a reset the board is in mode 0,
        where the signed stop (0) is full reverse.
        """
        self.read_mode()
        self.write_speeds(0, 0)

    def reinitialise_if_reset(self):
        """Run the whole initialisation again if a board reset was detected; True if so."""
        if not self._reinit_needed or self.configured is None:
            return False
        self.initialise(accel=self.configured['accel'])
        self.stats.reinitialisations += 1
        return True

    def hardware_timeout_report(self):
        """Say what is known of the board's 2 s no-traffic timeout (for diagnostics)."""
        if self.timeout_enabled is None:
            if self.revision is not None and self.revision < TIMEOUT_MIN_REVISION:
                return (f'unverifiable: firmware revision {self.revision} has no timeout '
                        f'commands (needs >= {TIMEOUT_MIN_REVISION}); only the node command '
                        f'timeout is certain')
            return 'unknown'
        return 'on (2 s)' if self.timeout_enabled else 'off'

    def set_mode(self, mode):
        """Write the mode register (0..3)."""
        if isinstance(mode, bool) or mode not in (0, 1, 2, 3):
            raise ValueError(f'MD25 mode must be 0..3, got {mode!r}')
        mode = int(mode)
        self._write('write mode', 'mode', self.transport.write_mode, mode)
        self.mode = mode

    def set_accel(self, accel):
        """Write the acceleration register (1..10 units per 25 ms)."""
        if isinstance(accel, bool) or accel not in range(1, 11):
            raise ValueError(f'MD25 acceleration must be an integer 1..10, got {accel!r}')
        accel = int(accel)
        self._write('write acceleration', 'accel', self.transport.write_accel, accel)
        self.accel = accel

    def reset_encoders(self):
        """Zero both encoder counters."""
        try:
            self._call('reset encoders', self.transport.command, CMD_RESET_ENCODERS)
        except Md25BusError:
            self._encoder_ref = None
            raise
        self._count_offset = (0, 0)
        self._last_counts = None
        self._last_raw = None
        self._jump_run = None
        self._encoder_ref = ((0, 0), self._clock())

    def set_regulation(self, enabled):
        """Turn the board's automatic speed regulation on or off."""
        code = CMD_REGULATION_ON if enabled else CMD_REGULATION_OFF
        self._write('set regulation', 'regulation_enabled', self.transport.command, code)
        self.regulation_enabled = bool(enabled)

    def set_timeout(self, enabled):
        """Turn the 2 s no-traffic motor timeout on or off (firmware revision >= 2)."""
        if self.revision is None:
            self.read_revision()
        if self.revision < TIMEOUT_MIN_REVISION:
            raise Md25UnsupportedError(
                f'MD25 firmware revision {self.revision} cannot switch the 2 s timeout '
                f'(needs revision >= {TIMEOUT_MIN_REVISION}); it is always on')
        code = CMD_TIMEOUT_ON if enabled else CMD_TIMEOUT_OFF
        self._write('set timeout', 'timeout_enabled', self.transport.command, code)
        self.timeout_enabled = bool(enabled)

    def change_address(self, new_address):
        """
        Move the board to a new 7-bit I2C address (0x58..0x5F); I2C only.

        Sends 0xA0, 0xAA, 0xA5 and the new 8-bit address to the command register, each
        its own transaction, ADDRESS_CHANGE_GAP_S apart (the board needs >= 5 ms) and
        never retried (a repeated byte would break the sequence), then reads the revision
        at the new address to confirm. Only this board may be on the bus. On an error
        the board's address is unknown: power-cycle it.
        """
        new_address = _check_address(new_address)
        codes = ADDRESS_SEQUENCE + (new_address << 1,)
        for index, code in enumerate(codes):
            if index:
                self._sleep(ADDRESS_CHANGE_GAP_S)
            self._call(f'address change byte {index + 1} of 4',
                       self.transport.address_command, code, retry=False)
        self._sleep(ADDRESS_CHANGE_GAP_S)
        old_address = self.transport.address
        self.transport.address = new_address
        try:
            self.read_revision()
        except Md25BusError as exc:
            self.transport.address = old_address
            raise Md25Error(f'MD25 address change {old_address:#04x} -> {new_address:#04x} '
                            f'not confirmed: no reply at the new address ({exc})') from exc

    # -- start-up ------------------------------------------------------------------------

    def initialise(self, accel=ACCEL_MAX):
        """
        Bring the board to the state the balance loop needs; return what was found.

        Reads the revision; selects mode 1 (signed) and writes stop at once (a board at
        power-up holds 128, the mode-0 stop, which mode 1 reads as full reverse; the
        acceleration is set to 1 across that switch so that the window can move the
        output by at most one unit); disables speed regulation; sets `accel`; enables
        the 2 s timeout where the revision allows (older revisions: timeout_enabled
        None, unknown); reads back mode, acceleration and battery. Every later encoder
        read compares mode and acceleration with these. Returns a dict with revision,
        mode, accel, battery_v, timeout_enabled.
        """
        if isinstance(accel, bool) or accel not in range(1, 11):
            raise ValueError(f'MD25 acceleration must be an integer 1..10, got {accel!r}')
        revision = self.read_revision()
        self.set_accel(1)
        self.set_mode(1)
        # The mode was just written: the signed stop goes at once, with no read between.
        self.write_speeds(0, 0)
        self.set_regulation(False)
        self.set_accel(accel)
        if revision >= TIMEOUT_MIN_REVISION:
            self.set_timeout(True)
        else:
            # Older firmware has no command to switch or confirm the timeout: unknown.
            self.timeout_enabled = None
        mode = self.read_mode()
        read_accel = self.read_accel()
        if mode != 1 or read_accel != accel:
            raise Md25Error(f'MD25 did not take the settings: mode {mode} (wanted 1), '
                            f'acceleration {read_accel} (wanted {accel})')
        battery_v = self.read_battery_v()
        self.resync_encoders()
        self.configured = {'mode': 1, 'accel': accel}
        self._reinit_needed = False
        return {'revision': revision, 'mode': mode, 'accel': read_accel,
                'battery_v': battery_v, 'timeout_enabled': self.timeout_enabled}
