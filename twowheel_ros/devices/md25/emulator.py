"""
Register-level emulator of the Devantech MD25 dual H-bridge, with I2C and serial front ends.

The register map, modes, command register, encoder latch and serial command set follow
the Devantech MD25 documentation. Where the documentation is silent the emulator makes a
choice and says so here, so that a test against it is a test against these choices:

- Speed registers power up at 128 (the mode-0 stop value). Switching to mode 1 without
  writing the speeds reinterprets that 128 as -128 (full reverse), exactly as a pure
  register device would; the driver's initialise() guards against it.
- Writes auto-increment like reads (the 24C04-EEPROM-like protocol); reads or writes
  past register 16 read 0 and are ignored. Writes to read-only registers are ignored
  (counted in `ignored_writes`); out-of-range mode (> 3) or acceleration (not 1..10)
  writes are ignored as well.
- Any transaction addressed to the board (read or write, I2C or serial) re-arms the
  2 s timeout. When it fires the outputs ramp to stop and stay stopped until a speed
  register is written again; the speed registers keep their values.
- Revision < 2: the timeout is always on and commands 0x32/0x33 are ignored.
- Address change: 0xA0, 0xAA, 0xA5, new 8-bit address (0xB0..0xBE, even), each a write
  to register 16 at least 5 ms apart in emulator time (`advance`); a shorter gap, any
  other write or command in between (reads are allowed), or a bad new address aborts
  the sequence (counted in `address_change_aborts`). The new address applies at once.
- Turn mix (modes 2, 3): speed at or above stop counts as forward. When one motor would
  leave the range, both are shifted to keep the requested difference, then clamped.
- Speed regulation is a flag only (`regulation_enabled`); `motor_volts()` is the output
  stage value (regulation off, as the balance controller runs it).
- A brown-out below `LOGIC_RESET_V` resets the board to its power-up state: mode 0,
  speeds 128, acceleration 5, regulation on, timeout on, counters 0.
- I2C: a bus clocked above 100 kHz (`I2C_MAX_CLOCK_HZ`) gives garbage in strict mode
  (the default): writes are lost, read bytes garbled.
- Serial: the board runs at 9600 or 38400 baud (jumper). In strict mode (the default)
  a host end of a serial_pipe at another rate gets nothing: the bytes are framing
  errors (`framing_errors`) and no command runs.

Physical side: `advance(dt_s)`, `motor_volts()`, `set_encoders(c1, c2)` (the shaft
positions in counts; the board's counters hold shaft - shaft at the last reset, modulo
2**32), `battery_v`, `set_currents(i1_a, i2_a)`. Faults: `inject_nack(n, after)`,
`set_stuck(on)`, `inject_brownout(volts)`, `inject_serial_garble(n, kind)`.
All state is guarded by one lock: front ends may run on other threads (pty_link).
"""

import errno
import threading

from twowheel_ros.devices.links.pty_link import PtyLink
from twowheel_ros.devices.md25.output import Md25OutputStage
from twowheel_ros.devices.md25.output import SPEED_MAX
from twowheel_ros.devices.md25.output import SPEED_MIN
from twowheel_ros.devices.md25.registers import ADDRESS_SEQUENCE
from twowheel_ros.devices.md25.registers import CMD_REGULATION_OFF
from twowheel_ros.devices.md25.registers import CMD_REGULATION_ON
from twowheel_ros.devices.md25.registers import CMD_RESET_ENCODERS
from twowheel_ros.devices.md25.registers import CMD_TIMEOUT_OFF
from twowheel_ros.devices.md25.registers import CMD_TIMEOUT_ON
from twowheel_ros.devices.md25.registers import REG_ACCEL
from twowheel_ros.devices.md25.registers import REG_BATTERY
from twowheel_ros.devices.md25.registers import REG_COMMAND
from twowheel_ros.devices.md25.registers import REG_CURRENT1
from twowheel_ros.devices.md25.registers import REG_CURRENT2
from twowheel_ros.devices.md25.registers import REG_ENC1
from twowheel_ros.devices.md25.registers import REG_ENC2
from twowheel_ros.devices.md25.registers import REG_MODE
from twowheel_ros.devices.md25.registers import REG_REVISION
from twowheel_ros.devices.md25.registers import REG_SPEED1
from twowheel_ros.devices.md25.registers import REG_SPEED2
from twowheel_ros.devices.md25.registers import SERIAL_COMMANDS
from twowheel_ros.devices.md25.registers import SERIAL_SYNC


TIMEOUT_S = 2.0
ADDRESS_GAP_S = 0.005
DEFAULT_ACCEL = 5
POWER_UP_SPEED = 128
# Below this the on-board 5 V regulator drops out and the PIC resets (emulator choice).
LOGIC_RESET_V = 6.0
# smbus2 / the kernel limit an I2C block transfer to 32 bytes.
I2C_BLOCK_MAX = 32
# Drivers clock the board at 100 kHz; no faster rate is documented (strict: garbage above).
I2C_MAX_CLOCK_HZ = 100_000

GARBLE_KINDS = ('drop', 'extra', 'flip')
# The serial mode's two line speeds, chosen by a jumper (the MD49 sibling's, see module doc).
SERIAL_BAUDRATES = (9600, 38400)


def _int8(byte):
    return byte - 256 if byte >= 128 else byte


def _clamp_speed(value):
    return min(max(int(value), SPEED_MIN), SPEED_MAX)


class Md25Emulator:
    """The MD25 register file, output stages and faults; front ends talk to it."""

    def __init__(self, revision=4, address=0x58, battery_v=12.0, ramp=True):
        """Create a powered-up board with firmware `revision` at 7-bit I2C `address`."""
        revision = int(revision)
        if not 0 <= revision <= 255:
            raise ValueError(f'MD25 revision must be a byte 0..255, got {revision}')
        address = int(address)
        if not 0x58 <= address <= 0x5F:
            raise ValueError(f'MD25 7-bit address must be 0x58..0x5F, got {address:#x}')
        self._lock = threading.RLock()
        self.revision = revision
        self.address = address
        self.battery_v = float(battery_v)
        self._ramp = bool(ramp)
        self.t_s = 0.0
        self._shaft = [0, 0]
        self._currents_a = [0.0, 0.0]
        self.nack_remaining = 0
        self.nack_after = 0
        self.stuck = False
        self._garble_remaining = 0
        self._garble_kind = 'drop'
        self.transactions = 0
        self.ignored_writes = 0
        self.address_change_aborts = 0
        self.timeouts = 0
        self.power_cycles = 0
        self._power_on_reset()

    # -- power and physical side -------------------------------------------------------

    def _power_on_reset(self):
        self._speed_regs = [POWER_UP_SPEED, POWER_UP_SPEED]
        self.accel = DEFAULT_ACCEL
        self.mode = 0
        self.command = 0
        self.regulation_enabled = True
        self._timeout_flag = True
        self._offset = list(self._shaft)
        self._latched = [bytes(4), bytes(4)]
        self._pointer = 0
        self._address_step = 0
        self._address_last_s = None
        self._last_traffic_s = self.t_s
        self.timed_out = False
        self._stages = [Md25OutputStage(accel=DEFAULT_ACCEL, ramp=self._ramp),
                        Md25OutputStage(accel=DEFAULT_ACCEL, ramp=self._ramp)]
        self._update_targets()

    def power_cycle(self):
        """Reset the board to its power-up state (registers, counters, outputs)."""
        with self._lock:
            self.power_cycles += 1
            self._power_on_reset()

    @property
    def timeout_enabled(self):
        """Return True if the 2 s no-traffic timeout is armed."""
        return self._timeout_flag or self.revision < 2

    def advance(self, dt_s):
        """Advance emulator time by dt_s: the 25 ms output ramp and the 2 s timeout."""
        dt_s = float(dt_s)
        if not dt_s >= 0.0:
            raise ValueError(f'advance needs dt_s >= 0, got {dt_s}')
        with self._lock:
            if self.timeout_enabled and not self.timed_out:
                fire_at_s = self._last_traffic_s + TIMEOUT_S
                if self.t_s + dt_s >= fire_at_s:
                    before_s = max(0.0, fire_at_s - self.t_s)
                    for stage in self._stages:
                        stage.advance(before_s)
                    self.t_s += before_s
                    dt_s -= before_s
                    self.timed_out = True
                    self.timeouts += 1
                    for stage in self._stages:
                        stage.stop()
            for stage in self._stages:
                stage.advance(dt_s)
            self.t_s += dt_s

    def motor_volts(self):
        """Return (v1, v2), the motor voltages from the output stages and the battery."""
        with self._lock:
            return (self._stages[0].volts(self.battery_v),
                    self._stages[1].volts(self.battery_v))

    def motor_outputs(self):
        """Return the present signed output of both stages (-128..127 units)."""
        with self._lock:
            return (self._stages[0].output, self._stages[1].output)

    def motor_targets(self):
        """Return the signed targets the stages ramp toward (after mode and turn mix)."""
        with self._lock:
            return (self._stages[0].target, self._stages[1].target)

    def set_encoders(self, c1, c2):
        """Set the shaft positions in counts (ints); the counters follow modulo 2**32."""
        for name, value in (('c1', c1), ('c2', c2)):
            if isinstance(value, bool) or int(value) != value:
                raise ValueError(f'encoder count {name} must be an integer, got {value!r}')
        with self._lock:
            self._shaft = [int(c1), int(c2)]

    def counters(self):
        """Return the live signed 32-bit count of both channels (what a latch captures)."""
        with self._lock:
            return tuple(self._counter(i) for i in (0, 1))

    def _counter(self, index):
        raw = (self._shaft[index] - self._offset[index]) & 0xFFFFFFFF
        return raw - (1 << 32) if raw & 0x80000000 else raw

    def set_currents(self, i1_a, i2_a):
        """Set the motor currents in amps that registers 11 and 12 report."""
        with self._lock:
            self._currents_a = [float(i1_a), float(i2_a)]

    @property
    def speed_registers(self):
        """Return the raw bytes of registers 0 and 1."""
        with self._lock:
            return tuple(self._speed_regs)

    # -- faults --------------------------------------------------------------------------

    def inject_nack(self, count, after=0):
        """Let `after` I2C transactions pass, then NACK (EREMOTEIO) the next `count`."""
        with self._lock:
            self.nack_remaining = int(count)
            self.nack_after = int(after)

    def set_stuck(self, stuck=True):
        """Hold the bus stuck (every I2C transaction times out) until cleared."""
        with self._lock:
            self.stuck = bool(stuck)

    def inject_brownout(self, volts=4.0):
        """Drop the battery to `volts`; below LOGIC_RESET_V the board also resets."""
        with self._lock:
            self.battery_v = float(volts)
            if self.battery_v < LOGIC_RESET_V:
                self.power_cycle()

    @property
    def serial_garble_remaining(self):
        """Return how many serial replies are still to be corrupted."""
        return self._garble_remaining

    def inject_serial_garble(self, count, kind='drop'):
        """
        Corrupt the next `count` serial replies.

        kind 'drop' loses the last reply byte, 'extra' appends a stray byte, 'flip'
        inverts the top bit of the first reply byte.
        """
        if kind not in GARBLE_KINDS:
            raise ValueError(f'garble kind must be one of {GARBLE_KINDS}, got {kind!r}')
        with self._lock:
            self._garble_remaining = int(count)
            self._garble_kind = kind

    # -- register semantics --------------------------------------------------------------

    def _touch(self):
        self.transactions += 1
        self._last_traffic_s = self.t_s

    def _update_targets(self):
        r1, r2 = self._speed_regs
        if self.mode == 0:
            t1, t2 = r1 - 128, r2 - 128
        elif self.mode == 1:
            t1, t2 = _int8(r1), _int8(r2)
        else:
            if self.mode == 2:
                speed, turn = r1 - 128, r2 - 128
            else:
                speed, turn = _int8(r1), _int8(r2)
            if speed >= 0:
                t1, t2 = speed - turn, speed + turn
            else:
                t1, t2 = speed + turn, speed - turn
            # Keep the requested difference when one side saturates.
            high = max(t1, t2) - SPEED_MAX
            if high > 0:
                t1, t2 = t1 - high, t2 - high
            low = SPEED_MIN - min(t1, t2)
            if low > 0:
                t1, t2 = t1 + low, t2 + low
        if self.timed_out:
            t1, t2 = 0, 0
        self._stages[0].set_target(_clamp_speed(t1))
        self._stages[1].set_target(_clamp_speed(t2))

    def _abort_address_change(self):
        if self._address_step:
            self._address_step = 0
            self.address_change_aborts += 1

    def _read_register(self, reg):
        if REG_ENC1 <= reg < REG_ENC2 + 4:
            index, byte = (0, reg - REG_ENC1) if reg < REG_ENC2 else (1, reg - REG_ENC2)
            if not byte:
                # Reading an encoder's first byte latches all four of it.
                self._latched[index] = (self._counter(index) & 0xFFFFFFFF).to_bytes(4, 'big')
            return self._latched[index][byte]
        if reg in (REG_SPEED1, REG_SPEED2):
            return self._speed_regs[reg]
        if reg == REG_BATTERY:
            return min(255, max(0, int(round(self.battery_v * 10.0))))
        if reg in (REG_CURRENT1, REG_CURRENT2):
            amps = self._currents_a[reg - REG_CURRENT1]
            return min(255, max(0, int(round(abs(amps) * 10.0))))
        if reg == REG_REVISION:
            return self.revision
        if reg == REG_ACCEL:
            return self.accel
        if reg == REG_MODE:
            return self.mode
        if reg == REG_COMMAND:
            return self.command
        return 0

    def _write_register(self, reg, value):
        value = int(value) & 0xFF
        if reg != REG_COMMAND:
            self._abort_address_change()
        if reg in (REG_SPEED1, REG_SPEED2):
            self._speed_regs[reg] = value
            self.timed_out = False
            self._update_targets()
        elif reg == REG_ACCEL:
            if 1 <= value <= 10:
                self.accel = value
                for stage in self._stages:
                    stage.set_accel(value)
            else:
                self.ignored_writes += 1
        elif reg == REG_MODE:
            if value <= 3:
                self.mode = value
                self._update_targets()
            else:
                self.ignored_writes += 1
        elif reg == REG_COMMAND:
            self.command = value
            self._command(value)
        else:
            self.ignored_writes += 1

    def _command(self, value):
        step = self._address_step
        if step:
            gap_ok = self.t_s - self._address_last_s >= ADDRESS_GAP_S - 1e-12
            if step < 3:
                expected = ADDRESS_SEQUENCE[step]
                if gap_ok and value == expected:
                    self._address_step += 1
                    self._address_last_s = self.t_s
                    return
            elif gap_ok and 0xB0 <= value <= 0xBE and value % 2 == 0:
                self.address = value >> 1
                self._address_step = 0
                return
            self._abort_address_change()
        if value == ADDRESS_SEQUENCE[0]:
            self._address_step = 1
            self._address_last_s = self.t_s
        elif value == CMD_RESET_ENCODERS:
            self._offset = list(self._shaft)
        elif value == CMD_REGULATION_OFF:
            self.regulation_enabled = False
        elif value == CMD_REGULATION_ON:
            self.regulation_enabled = True
        elif value in (CMD_TIMEOUT_OFF, CMD_TIMEOUT_ON):
            if self.revision >= 2:
                self._timeout_flag = value == CMD_TIMEOUT_ON
            else:
                self.ignored_writes += 1
        else:
            self.ignored_writes += 1

    # -- I2C transactions ----------------------------------------------------------------

    def _i2c_check(self, address):
        """Raise the OSError the kernel gives for this transaction, if any."""
        if self.stuck:
            raise OSError(errno.ETIMEDOUT, 'I2C bus stuck (emulated): timed out')
        if address != self.address:
            raise OSError(errno.ENXIO, f'no device at I2C address {address:#04x} (emulated)')
        if self.nack_remaining > 0:
            if self.nack_after > 0:
                self.nack_after -= 1
                return
            self.nack_remaining -= 1
            raise OSError(errno.EREMOTEIO, 'I2C NACK (emulated fault)')

    def i2c_read(self, address, reg, length):
        """Perform write-register, repeated start, read `length` bytes; return bytes."""
        with self._lock:
            self._i2c_check(address)
            self._touch()
            data = bytearray()
            for offset in range(length):
                data.append(self._read_register(reg + offset))
            self._pointer = reg + length
            return bytes(data)

    def i2c_write(self, address, reg, data):
        """Perform one write transaction: register byte then data bytes (auto-increment)."""
        with self._lock:
            self._i2c_check(address)
            self._touch()
            if not data:
                self._pointer = reg
                self._abort_address_change()
                return
            for offset, value in enumerate(data):
                self._write_register(reg + offset, value)
            self._pointer = reg + len(data)

    def i2c_read_current(self, address):
        """Read one byte at the register pointer (an I2C read with no register byte)."""
        with self._lock:
            self._i2c_check(address)
            self._touch()
            value = self._read_register(self._pointer)
            self._pointer += 1
            return value

    def i2c_bus(self, clock_hz=I2C_MAX_CLOCK_HZ, strict=True):
        """Return an smbus2.SMBus-like front end on this board (bus clock `clock_hz`)."""
        return Md25I2cFrontend(self, clock_hz, strict)

    # -- serial --------------------------------------------------------------------------

    def serial_frontend(self, baudrate=38400, strict=True):
        """Return a serial protocol parser on this board (see Md25SerialFrontend)."""
        return Md25SerialFrontend(self, baudrate, strict)

    def serial_command(self, command, data=None):
        """Execute one serial command (after the sync byte); return the reply bytes."""
        with self._lock:
            self._touch()
            self._abort_address_change()
            name, _ = SERIAL_COMMANDS[command]
            reply = self._serial_execute(name, data)
            return self._garble(reply)

    def _serial_execute(self, name, data):
        if name in ('get_speed1', 'get_speed2'):
            return bytes([self._speed_regs[0 if name == 'get_speed1' else 1]])
        if name == 'get_encoder1':
            return bytes(self._read_register(REG_ENC1 + k) for k in range(4))
        if name == 'get_encoder2':
            return bytes(self._read_register(REG_ENC2 + k) for k in range(4))
        if name == 'get_encoders':
            return bytes(self._read_register(REG_ENC1 + k) for k in range(8))
        single = {'get_volts': REG_BATTERY, 'get_current1': REG_CURRENT1,
                  'get_current2': REG_CURRENT2, 'get_version': REG_REVISION,
                  'get_accel': REG_ACCEL, 'get_mode': REG_MODE}
        if name in single:
            return bytes([self._read_register(single[name])])
        if name == 'get_vi':
            return bytes(self._read_register(r) for r in (REG_BATTERY, REG_CURRENT1,
                                                          REG_CURRENT2))
        writes = {'set_speed1': REG_SPEED1, 'set_speed2': REG_SPEED2,
                  'set_accel': REG_ACCEL, 'set_mode': REG_MODE}
        if name in writes:
            self._write_register(writes[name], data)
            return b''
        commands = {'reset_encoders': CMD_RESET_ENCODERS,
                    'regulation_off': CMD_REGULATION_OFF,
                    'regulation_on': CMD_REGULATION_ON,
                    'timeout_off': CMD_TIMEOUT_OFF, 'timeout_on': CMD_TIMEOUT_ON}
        self._command(commands[name])
        return b''

    def _garble(self, reply):
        if not reply or self._garble_remaining <= 0:
            return reply
        self._garble_remaining -= 1
        if self._garble_kind == 'drop':
            return reply[:-1]
        if self._garble_kind == 'extra':
            return reply + b'\x5a'
        return bytes([reply[0] ^ 0x80]) + reply[1:]


class Md25I2cFrontend:
    """
    An smbus2.SMBus-like bus with one emulated MD25 on it (i2c-dev error semantics).

    Method signatures match smbus2 (`force` is accepted and has no effect).
    """

    def __init__(self, emulator, clock_hz=I2C_MAX_CLOCK_HZ, strict=True):
        """
        Attach to an Md25Emulator on a bus clocked at `clock_hz`.

        With `strict` (the default) a clock above I2C_MAX_CLOCK_HZ gives garbage: the
        board misreads every write (ignored) and every byte read comes back garbled.
        """
        self._emulator = emulator
        self.clock_hz = clock_hz
        self.strict = bool(strict)
        self.closed = False
        self._garble_state = 0xA5

    def _check(self, length=None):
        if self.closed:
            raise OSError(errno.EBADF, 'emulated I2C bus is closed')
        if length is not None and not 0 <= length <= I2C_BLOCK_MAX:
            raise ValueError(f'I2C block length must be 0..{I2C_BLOCK_MAX}, got {length}')

    @property
    def _overclocked(self):
        return self.strict and self.clock_hz > I2C_MAX_CLOCK_HZ

    def _read(self, i2c_addr, register, length):
        data = self._emulator.i2c_read(i2c_addr, register, length)
        if not self._overclocked:
            return list(data)
        out = []
        for byte in data:
            # An 8-bit Galois LFSR: garbage that changes from byte to byte.
            state = self._garble_state
            state = ((state >> 1) ^ 0xB8) if state & 1 else state >> 1
            self._garble_state = state
            out.append(byte ^ state)
        return out

    def _write(self, i2c_addr, register, data):
        if self._overclocked:
            return
        self._emulator.i2c_write(i2c_addr, register, data)

    def read_byte_data(self, i2c_addr, register, force=None):
        """Read one byte from `register`."""
        self._check()
        return self._read(i2c_addr, register, 1)[0]

    def read_i2c_block_data(self, i2c_addr, register, length, force=None):
        """Read `length` bytes from `register` upward (auto-increment); return a list."""
        self._check(length)
        return self._read(i2c_addr, register, length)

    def write_byte_data(self, i2c_addr, register, value, force=None):
        """Write one byte to `register`."""
        self._check()
        self._write(i2c_addr, register, [value])

    def write_i2c_block_data(self, i2c_addr, register, data, force=None):
        """Write bytes to `register` upward (auto-increment)."""
        self._check(len(data))
        self._write(i2c_addr, register, list(data))

    def write_byte(self, i2c_addr, value, force=None):
        """Write a bare byte: the MD25 takes it as the register pointer."""
        self._check()
        self._emulator.i2c_write(i2c_addr, value, [])

    def read_byte(self, i2c_addr, force=None):
        """Read one byte at the register pointer."""
        self._check()
        return self._emulator.i2c_read_current(i2c_addr)

    def close(self):
        """Close the bus; later transactions raise OSError(EBADF)."""
        self.closed = True

    def __enter__(self):
        """Return the bus itself."""
        return self

    def __exit__(self, *exc_info):
        """Close the bus."""
        self.close()


class Md25SerialFrontend:
    """
    The MD25 serial protocol as a byte-stream parser: sync 0x00, command, data.

    `feed(data) -> reply bytes` takes any chunking of the host's byte stream; bytes
    before a sync and unknown commands are dropped (counted in `dropped_bytes`). Serve
    it over a pty with `open_pty()` or on an in-memory serial end with `attach(end)`.
    """

    def __init__(self, emulator, baudrate=38400, strict=True):
        """Attach a parser in its idle state to an Md25Emulator, jumpered to `baudrate`."""
        if baudrate not in SERIAL_BAUDRATES:
            raise ValueError(f'the MD25 serial mode runs at {SERIAL_BAUDRATES} baud (a '
                             f'jumper), got {baudrate}')
        self._emulator = emulator
        self.baudrate = baudrate
        self.strict = bool(strict)
        self._state = 'sync'
        self._command = None
        self.dropped_bytes = 0
        self.framing_errors = 0
        self.commands = 0

    def feed(self, data):
        """Consume host bytes; return the bytes the board sends back."""
        reply = bytearray()
        for byte in bytes(data):
            if self._state == 'sync':
                if byte == SERIAL_SYNC:
                    self._state = 'command'
                else:
                    self.dropped_bytes += 1
            elif self._state == 'command':
                if byte not in SERIAL_COMMANDS:
                    self.dropped_bytes += 1
                    self._state = 'command' if byte == SERIAL_SYNC else 'sync'
                    continue
                if SERIAL_COMMANDS[byte][1]:
                    self._command = byte
                    self._state = 'data'
                else:
                    reply += self._run(byte, None)
            else:
                reply += self._run(self._command, byte)
        return bytes(reply)

    def _run(self, command, data):
        self._state = 'sync'
        self.commands += 1
        return self._emulator.serial_command(command, data)

    def open_pty(self):
        """Serve this parser over a raw pty; return the PtyLink (its `.device` path)."""
        return PtyLink(self.feed, name='md25-serial')

    def attach(self, end):
        """Answer synchronously on a serial_pipe end (the driver uses the other end)."""
        end.baudrate = self.baudrate

        def on_receive(port):
            data = port.read_all()
            host_baud = getattr(port.peer, 'baudrate', self.baudrate)
            if self.strict and host_baud != self.baudrate:
                # A UART at another rate samples mid-bit: framing errors, nothing executed.
                self.framing_errors += len(data)
                return
            reply = self.feed(data)
            if reply:
                port.write(reply)
        end.set_receive_callback(on_receive)
        return end
