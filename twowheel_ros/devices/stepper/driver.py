"""
Host side of the stepper protocol: `StepperLink` over any pyserial-like port.

The port is a `serial.Serial` on the robot (or over a pty in tests) or a
`serial_pipe` end; it needs `write`, `read(n)` honouring a `timeout` attribute and
`reset_input_buffer`. Every command gets a fresh sequence number and waits for
the ACK or NAK that carries it; replies with another SEQ (late answers to an
earlier try) and frames with a bad CRC are discarded. No valid reply within
`timeout_s` means the frame (same SEQ) is sent again, at most `retries` times,
then `StepperTimeoutError`. A NAK BAD_CRC (the device saw a damaged frame) is
retried the same way; any other NAK raises `StepperNakError` with its code.
The device does not execute a repeated frame twice, so a retry after a lost ACK
is safe.
"""

import struct
import threading
import time

from twowheel_ros.devices.stepper import protocol as proto


class StepperError(Exception):
    """Base class of every stepper link error."""


class StepperTimeoutError(StepperError):
    """No valid reply to a command after the bounded retries."""


class StepperNakError(StepperError):
    """The device refused a command; `.command` and `.code` say which and why."""

    def __init__(self, command, code):
        """Record the refused command and the device's error code."""
        self.command = command
        self.code = code
        super().__init__(f'stepper refused {proto.command_name(command)}: '
                         f'{proto.error_name(code)} (0x{code:02X})')


class StepperProtocolError(StepperError):
    """A reply that passed the CRC but cannot be right (wrong type, length, command)."""


class StepperVersionError(StepperError):
    """The device speaks a protocol major version this link does not."""


def _round_u16(value, name):
    value = float(value)
    if not value == value or not 1.0 <= round(value) <= 0xFFFF:
        raise ValueError(f'{name} must round to 1..65535, got {value}')
    return int(round(value))


class StepperLink:
    """Commands to the step-generating microcontroller with checked, acknowledged frames."""

    def __init__(self, serial_port, timeout_s=0.05, retries=3, first_seq=0):
        """Wrap an open serial port; `timeout_s` is the wait for each reply."""
        if not (hasattr(serial_port, 'write') and hasattr(serial_port, 'read')):
            raise ValueError(f'serial_port must have read and write, got '
                             f'{type(serial_port).__name__}')
        if not timeout_s > 0.0:
            raise ValueError(f'timeout_s must be positive, got {timeout_s!r}')
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f'retries must be an int >= 0, got {retries!r}')
        self.port = serial_port
        self.timeout_s = float(timeout_s)
        self.retries = retries
        self._seq = int(first_seq) & 0xFF
        self.protocol_version = None
        # One command at a time: a timer and a service callback may share the link.
        self._lock = threading.Lock()
        self.stats = {'commands': 0, 'frames_sent': 0, 'retries': 0, 'timeouts': 0,
                      'crc_errors': 0, 'stale_replies': 0, 'naks': 0}

    @classmethod
    def open_serial(cls, device, baudrate=38400, **kwargs):
        """Open a serial device with pyserial and wrap it; the error names the device."""
        import serial
        try:
            port = serial.Serial(device, baudrate=baudrate, timeout=0)
        except (serial.SerialException, OSError) as err:
            raise StepperError(f'{device}: cannot open stepper serial port: {err}') from err
        return cls(port, **kwargs)

    # Transport --------------------------------------------------------------------

    def _next_seq(self):
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFF
        return seq

    def _await_reply(self, seq, parser):
        deadline = time.monotonic() + self.timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return None
            self.port.timeout = remaining
            waiting = getattr(self.port, 'in_waiting', 0) or 1
            chunk = self.port.read(waiting)
            if not chunk:
                continue
            for frame in parser.feed(chunk):
                if not frame.crc_ok:
                    self.stats['crc_errors'] += 1
                    continue
                if frame.seq != seq or frame.frame_type not in (proto.REPLY_ACK,
                                                                proto.REPLY_NAK):
                    self.stats['stale_replies'] += 1
                    continue
                return frame

    def transact(self, command, data=b'', retries=None):
        """Send one command and return the ACK's reply fields (after the command byte)."""
        with self._lock:
            return self._transact(command, data, self.retries if retries is None else retries)

    def close(self):
        """Close the serial port (if it has a close method)."""
        close = getattr(self.port, 'close', None)
        if close is not None:
            close()

    def _transact(self, command, data, retries):
        seq = self._next_seq()
        frame_bytes = proto.encode_frame(seq, command, data)
        self.stats['commands'] += 1
        if hasattr(self.port, 'reset_input_buffer'):
            self.port.reset_input_buffer()
        for attempt in range(retries + 1):
            if attempt:
                self.stats['retries'] += 1
            self.port.write(frame_bytes)
            self.stats['frames_sent'] += 1
            reply = self._await_reply(seq, proto.FrameParser())
            if reply is None:
                self.stats['timeouts'] += 1
                continue
            if not reply.data or reply.data[0] != command:
                raise StepperProtocolError(
                    f'reply to {proto.command_name(command)} (SEQ {seq}) names command '
                    f'{reply.data[:1].hex() or "none"}')
            if reply.frame_type == proto.REPLY_NAK:
                if len(reply.data) != 2:
                    raise StepperProtocolError(f'NAK with {len(reply.data)} DATA bytes, '
                                               f'expected 2')
                self.stats['naks'] += 1
                if reply.data[1] == proto.ERR_BAD_CRC:
                    continue
                raise StepperNakError(command, reply.data[1])
            return reply.data[1:]
        raise StepperTimeoutError(
            f'no valid reply to {proto.command_name(command)} (SEQ {seq}) after '
            f'{retries} retries of {self.timeout_s * 1e3:.0f} ms on {self._port_name()}')

    def _port_name(self):
        return getattr(self.port, 'port', None) or getattr(self.port, 'name', '?')

    # Commands ---------------------------------------------------------------------

    def version(self):
        """Return (protocol major, minor, max DATA length) of the device."""
        fields = self.transact(proto.CMD_GET_VERSION)
        if len(fields) != struct.calcsize(proto.VERSION_FORMAT):
            raise StepperProtocolError(f'GET_VERSION reply has {len(fields)} bytes, '
                                       f'expected {struct.calcsize(proto.VERSION_FORMAT)}')
        return struct.unpack(proto.VERSION_FORMAT, fields)

    def handshake(self):
        """Query the version and refuse another protocol major; return (major, minor)."""
        major, minor, _ = self.version()
        if major != proto.PROTOCOL_MAJOR:
            raise StepperVersionError(f'device speaks stepper protocol {major}.{minor}, this '
                                      f'link speaks {proto.PROTOCOL_MAJOR}.x')
        self.protocol_version = (major, minor)
        return major, minor

    def status(self):
        """Return the device's `StepperStatus` (position, target, velocity, state, faults)."""
        fields = self.transact(proto.CMD_GET_STATUS)
        try:
            return proto.StepperStatus.unpack(fields)
        except ValueError as err:
            raise StepperProtocolError(f'GET_STATUS reply: {err}') from err

    def move_to(self, target_steps, rate_steps_s, accel_steps_s2):
        """Move to a step position at a rate (steps/s) and acceleration (steps/s^2)."""
        if isinstance(target_steps, bool) or int(target_steps) != target_steps:
            raise ValueError(f'target must be a whole number of steps, got {target_steps!r}')
        data = proto.pack_move_to(int(target_steps),
                                  _round_u16(rate_steps_s, 'step rate (steps/s)'),
                                  _round_u16(accel_steps_s2, 'step acceleration (steps/s^2)'))
        self._expect_empty(proto.CMD_MOVE_TO, self.transact(proto.CMD_MOVE_TO, data))

    def stop(self, immediate=False, retries=None):
        """Stop: brake on the ramp, or at once with `immediate` (`retries`: link default)."""
        self._expect_empty(proto.CMD_STOP, self.transact(proto.CMD_STOP,
                                                         proto.pack_stop(immediate), retries))

    def home(self, rate_steps_s):
        """Start homing toward the switch at `rate_steps_s`."""
        data = proto.pack_home(_round_u16(rate_steps_s, 'homing rate (steps/s)'))
        self._expect_empty(proto.CMD_HOME, self.transact(proto.CMD_HOME, data))

    def clear_faults(self):
        """Clear the latched faults (the device must be homed again after a stall)."""
        self._expect_empty(proto.CMD_CLEAR_FAULTS, self.transact(proto.CMD_CLEAR_FAULTS))

    def configure(self, max_steps, max_rate_steps_s, max_accel_steps_s2,
                  watchdog_s=proto.DEFAULT_WATCHDOG_MS / 1000.0):
        """
        Set the soft limit 0..max_steps, the rate and acceleration ceilings and the watchdog.

        The board brakes a move when no valid frame arrives for `watchdog_s` (whole
        milliseconds, 0 = off): the host must send a frame (a status poll) more often.
        """
        watchdog_s = float(watchdog_s)
        if not 0.0 <= watchdog_s <= 0xFFFF / 1000.0:
            raise ValueError(f'watchdog must be 0..65.535 s (0 = off), got {watchdog_s}')
        data = proto.pack_configure(max_steps,
                                    _round_u16(max_rate_steps_s, 'max step rate (steps/s)'),
                                    _round_u16(max_accel_steps_s2,
                                               'max step acceleration (steps/s^2)'),
                                    int(round(watchdog_s * 1000.0)))
        self._expect_empty(proto.CMD_CONFIGURE, self.transact(proto.CMD_CONFIGURE, data))

    @staticmethod
    def _expect_empty(command, fields):
        if fields:
            raise StepperProtocolError(f'ACK of {proto.command_name(command)} carries '
                                       f'{len(fields)} unexpected bytes')
