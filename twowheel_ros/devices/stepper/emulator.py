"""
Emulator of the step-generating microcontroller (the firmware of doc/stepper_protocol.md).

Serial side: `feed(data) -> reply bytes` is the firmware's receive path; `attach(end)`
serves a `serial_pipe` end synchronously (the reply is ready when the host's
write returns) and `open_pty()` serves a real pseudo-terminal through
`pty_link.PtyLink`. Physical side: `advance(dt_s)` runs the step generator,
`step_position` is the commanded step position the plant follows (the count of
step pulses, never reset by homing), `position_steps` is the firmware's logical
position (0 at the home switch). `report_lost_steps(n)` is the hook by which the
plant says it fell n steps behind (a stall detector on the real board);
`inject_stall()` trips the stall detector directly; `inject_reply_faults` drops
or corrupts replies to exercise the host's retries.

Firmware behaviour: a move is a `motion_profile.TrapezoidalProfile` replanned
from the current position and velocity whenever a new MOVE_TO arrives; soft
limits 0..max_steps and the rate and acceleration ceilings are checked before a
move is accepted. HOME drives toward 0 at the homing rate until the home switch
closes (then logical position = 0), or faults HOME_FAILED after max_steps plus
a margin. A stall or lost steps stop the motor at once, latch the fault and
clear the homed flag: the host must CLEAR_FAULTS and HOME again before moving.
A frame that repeats the previous one (same SEQ, TYPE and DATA) is not executed
again: its cached reply is re-sent (the host retransmits when an ACK was lost).
The host-loss watchdog: when no valid frame arrived for `watchdog_s` (CONFIGURE;
DEFAULT_WATCHDOG_MS at power-up; 0 = off) while moving or homing, the firmware
brakes on the ramp at the maximum acceleration and latches HOST_LOST (the home is
kept: no step was lost). Frames found behind a partial frame that the inter-byte
gap expired are answered late: through the attached end, or `take_output()`.
"""

import collections
import math
import threading

from twowheel_ros.devices.links.pty_link import PtyLink
from twowheel_ros.devices.stepper import motion_profile
from twowheel_ros.devices.stepper import protocol as proto

# The firmware drops a partial frame after this gap between bytes (s).
INTER_BYTE_TIMEOUT_S = 0.02
# HOME gives up after the stroke plus this many steps without the switch closing.
HOME_MARGIN_STEPS = 100


class StepperEmulator:
    """The microcontroller's firmware: frame parser, step generator, homing, faults."""

    def __init__(self, limits, position_steps=0, homed=False, home_switch=None,
                 watchdog_s=proto.DEFAULT_WATCHDOG_MS / 1000.0):
        """
        Create the firmware with `limits` (a `motion_profile.MotionLimits`).

        `position_steps` is where the actuator starts (also the initial pulse
        count), `homed` whether the position is known at power-up (a real board
        starts unhomed), `home_switch` a callable returning True while the switch
        is closed (default: the emulator's own estimate of the load position <= 0),
        `watchdog_s` the host-loss watchdog at power-up (0 = off; CONFIGURE sets it).
        """
        if not isinstance(limits, motion_profile.MotionLimits):
            raise ValueError(f'limits must be a MotionLimits, got {type(limits).__name__}')
        if not isinstance(position_steps, int) or not 0 <= position_steps <= limits.max_steps:
            raise ValueError(f'position_steps must be an int 0..{limits.max_steps}, '
                             f'got {position_steps!r}')
        if home_switch is not None and not callable(home_switch):
            raise ValueError(f'home_switch must be callable, got {home_switch!r}')
        self.limits = limits
        self.watchdog_s = float(watchdog_s)
        self._since_frame_s = 0.0
        self.watchdog_trips = 0
        self._end = None
        self._late_output = bytearray()
        self._home_switch = home_switch
        self._lock = threading.RLock()
        self._parser = proto.FrameParser()
        self._since_byte_s = 0.0
        self.t_s = 0.0
        self.pulse_count = position_steps
        self.offset_steps = 0  # pulse_count - logical position
        self._x = float(position_steps)  # logical position, fractional
        self._v = 0.0
        self.target_steps = position_steps
        self.state = proto.STATE_IDLE
        self.faults = 0
        self.homed = bool(homed)
        self.lost_steps = 0
        self.lost_steps_total = 0
        self._profile = None
        self._profile_t = 0.0
        self._homing = False
        self._last_frame = None
        self._last_reply = b''
        self._reply_faults = []
        self.frames_received = 0
        self.crc_errors = 0
        # The most recent executed commands (type, DATA), for tests and diagnostics.
        self.log = collections.deque(maxlen=1000)

    # Physical side ----------------------------------------------------------------

    @property
    def step_position(self):
        """Return the commanded step position (pulse count) that the plant follows."""
        return self.pulse_count

    @property
    def position_steps(self):
        """Return the firmware's logical position, steps (0 at the home switch)."""
        return self.pulse_count - self.offset_steps

    @property
    def velocity_steps_s(self):
        """Return the step rate now, steps/s (signed)."""
        return self._v

    def home_switch_closed(self):
        """Return the home switch state."""
        if self._home_switch is not None:
            return bool(self._home_switch())
        return self.pulse_count - self.lost_steps_total <= 0

    def advance(self, dt_s):
        """Run the step generator for dt_s seconds."""
        dt_s = float(dt_s)
        if not math.isfinite(dt_s) or dt_s < 0.0:
            raise ValueError(f'dt_s must be a finite number >= 0, got {dt_s}')
        with self._lock:
            self.t_s += dt_s
            if self._parser.pending:
                self._since_byte_s += dt_s
                if self._since_byte_s > INTER_BYTE_TIMEOUT_S:
                    self._answer_late(self._parser.expire())
            if self.watchdog_s and self.state in (proto.STATE_MOVING, proto.STATE_HOMING):
                # Trip at the moment the watchdog runs out, also inside a long step.
                before_s = max(0.0, self.watchdog_s - self._since_frame_s)
                if before_s < dt_s:
                    self._move(before_s)
                    self._since_frame_s += before_s
                    dt_s -= before_s
                    if self.state in (proto.STATE_MOVING, proto.STATE_HOMING):
                        self._host_lost()
            self._since_frame_s += dt_s
            self._move(dt_s)

    def _move(self, dt_s):
        if self._profile is None:
            return
        self._profile_t += dt_s
        logical = self._profile.step_position(self._profile_t)
        if self._homing:
            # The firmware looks at the switch before every pulse while homing.
            while self.position_steps != logical:
                if self.home_switch_closed():
                    self._finish_homing()
                    return
                self.pulse_count += 1 if logical > self.position_steps else -1
            if self.home_switch_closed():
                self._finish_homing()
                return
        self._x = self._profile.position(self._profile_t)
        self._v = self._profile.velocity(self._profile_t)
        self.pulse_count = logical + self.offset_steps
        if self._profile.done(self._profile_t):
            self._profile = None
            self._v = 0.0
            if self._homing:
                self._homing = False
                self._fault(proto.FAULT_HOME_FAILED)
            else:
                self.state = proto.STATE_FAULT if self.faults else proto.STATE_IDLE

    def _host_lost(self):
        self.watchdog_trips += 1
        self.faults |= proto.FAULT_HOST_LOST
        self._brake()

    def _brake(self):
        # Brake on the ramp at the configured maximum acceleration, to the next whole step.
        self._homing = False
        self._profile = motion_profile.stop_profile(self._x, self._v,
                                                    self.limits.max_accel_steps_s2)
        self._profile_t = 0.0
        self.target_steps = self._profile.target
        self.state = proto.STATE_STOPPING
        if self._profile.done(0.0):
            self._halt()
            self.state = proto.STATE_FAULT if self.faults else proto.STATE_IDLE

    def _answer_late(self, frames):
        out = bytearray()
        for frame in frames:
            reply = self._handle(frame)
            if reply:
                out.extend(reply)
        if not out:
            return
        if self._end is not None:
            self._end.write(bytes(out))
        else:
            self._late_output.extend(out)

    def take_output(self):
        """Return (and forget) replies sent outside `feed`, when no end is attached."""
        with self._lock:
            out = bytes(self._late_output)
            self._late_output.clear()
            return out

    def _finish_homing(self):
        self._profile = None
        self._homing = False
        self._v = 0.0
        self.offset_steps = self.pulse_count
        self._x = 0.0
        self.target_steps = 0
        self.homed = True
        self.state = proto.STATE_IDLE

    def _halt(self):
        self._profile = None
        self._homing = False
        self._v = 0.0
        self._x = float(self.position_steps)
        self.target_steps = self.position_steps

    def _fault(self, bits):
        self._halt()
        self.faults |= bits
        self.state = proto.STATE_FAULT

    def report_lost_steps(self, count):
        """Record that the load fell `count` steps behind the pulses (the plant's hook)."""
        count = int(count)
        if count == 0:
            return
        with self._lock:
            self.lost_steps += abs(count)
            self.lost_steps_total += count
            self.homed = False
            self._fault(proto.FAULT_STALL | proto.FAULT_LOST_STEPS)

    def inject_stall(self):
        """Trip the stall detector: stop at once, latch STALL, forget the home."""
        with self._lock:
            self.homed = False
            self._fault(proto.FAULT_STALL)

    def inject_reply_faults(self, count, kind='drop'):
        """Drop ('drop') or corrupt the CRC of ('corrupt') the next `count` replies."""
        if kind not in ('drop', 'corrupt'):
            raise ValueError(f"reply fault kind must be 'drop' or 'corrupt', got {kind!r}")
        if not isinstance(count, int) or count < 0:
            raise ValueError(f'reply fault count must be an int >= 0, got {count!r}')
        with self._lock:
            self._reply_faults = [kind] * count

    # Serial side ------------------------------------------------------------------

    def attach(self, end):
        """Serve a serial_pipe end: replies are written as soon as a frame arrives."""
        def on_receive(port):
            data = port.read_all()
            reply = self.feed(data)
            if reply:
                port.write(reply)
        end.set_receive_callback(on_receive)
        self._end = end
        return end

    def open_pty(self):
        """Serve the firmware over a new pty pair; return the PtyLink (its .device)."""
        return PtyLink(self.feed, name='stepper-emulator')

    def feed(self, data):
        """Receive bytes from the host; return the reply bytes (possibly empty)."""
        out = bytearray()
        with self._lock:
            if data:
                self._since_byte_s = 0.0
            for frame in self._parser.feed(data):
                reply = self._handle(frame)
                if reply is None:
                    continue
                if self._reply_faults:
                    kind = self._reply_faults.pop(0)
                    if kind == 'drop':
                        continue
                    reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
                out.extend(reply)
        return bytes(out)

    def _handle(self, frame):
        self.frames_received += 1
        if not frame.crc_ok:
            self.crc_errors += 1
            self._last_frame = None
            return self._nak(frame, proto.ERR_BAD_CRC)
        self._since_frame_s = 0.0
        key = (frame.seq, frame.frame_type, frame.data)
        if frame.frame_type not in proto.QUERY_COMMANDS and key == self._last_frame:
            return self._last_reply
        self.log.append((frame.frame_type, frame.data))
        reply = self._execute(frame)
        self._last_frame = key
        self._last_reply = reply
        return reply

    def _ack(self, frame, fields=b''):
        return proto.encode_frame(frame.seq, proto.REPLY_ACK, bytes([frame.frame_type]) + fields)

    def _nak(self, frame, code):
        return proto.encode_frame(frame.seq, proto.REPLY_NAK, bytes([frame.frame_type, code]))

    def _execute(self, frame):
        command = frame.frame_type
        if command not in proto.COMMAND_DATA_LEN:
            return self._nak(frame, proto.ERR_UNKNOWN_COMMAND)
        if len(frame.data) != proto.COMMAND_DATA_LEN[command]:
            return self._nak(frame, proto.ERR_BAD_LENGTH)
        handler = {
            proto.CMD_GET_VERSION: self._cmd_version,
            proto.CMD_GET_STATUS: self._cmd_status,
            proto.CMD_MOVE_TO: self._cmd_move_to,
            proto.CMD_STOP: self._cmd_stop,
            proto.CMD_HOME: self._cmd_home,
            proto.CMD_CLEAR_FAULTS: self._cmd_clear_faults,
            proto.CMD_CONFIGURE: self._cmd_configure,
        }[command]
        code, fields = handler(frame.data)
        if code:
            return self._nak(frame, code)
        return self._ack(frame, fields)

    def status(self):
        """Return the current `StepperStatus` (what GET_STATUS reports)."""
        with self._lock:
            flags = (proto.FLAG_HOMED if self.homed else 0) | (
                proto.FLAG_HOME_SWITCH if self.home_switch_closed() else 0)
            return proto.StepperStatus(self.position_steps, self.target_steps,
                                       int(round(self._v)), self.state, self.faults, flags,
                                       self.lost_steps)

    def _cmd_version(self, data):
        return 0, proto.pack_version()

    def _cmd_status(self, data):
        return 0, self.status().pack()

    def _cmd_move_to(self, data):
        target, rate, accel = proto.struct.unpack(proto.MOVE_TO_FORMAT, data)
        if self.faults:
            return proto.ERR_FAULT_ACTIVE, b''
        # HOME clears the homed flag, so homing must be answered before NOT_HOMED.
        if self._homing:
            return proto.ERR_BUSY, b''
        if not self.homed:
            return proto.ERR_NOT_HOMED, b''
        if rate == 0 or accel == 0:
            return proto.ERR_BAD_ARGUMENT, b''
        try:
            self.limits.check_move(target, rate, accel)
        except ValueError:
            return proto.ERR_OUT_OF_RANGE, b''
        self._start_profile(target, rate, accel)
        self.state = proto.STATE_MOVING if self._profile is not None else proto.STATE_IDLE
        return 0, b''

    def _start_profile(self, target, rate, accel):
        self._profile = motion_profile.TrapezoidalProfile(self._x, target, rate, accel,
                                                          self._v)
        self._profile_t = 0.0
        self.target_steps = target
        if self._profile.done(0.0):
            self._profile = None
            self._v = 0.0

    def _cmd_stop(self, data):
        (mode,) = proto.struct.unpack(proto.STOP_FORMAT, data)
        if mode not in (proto.STOP_RAMP, proto.STOP_IMMEDIATE):
            return proto.ERR_BAD_ARGUMENT, b''
        if self.state == proto.STATE_FAULT:
            return 0, b''
        if mode == proto.STOP_IMMEDIATE or self._profile is None:
            self._halt()
            self.state = proto.STATE_IDLE
            return 0, b''
        self._brake()
        return 0, b''

    def _cmd_home(self, data):
        (rate,) = proto.struct.unpack(proto.HOME_FORMAT, data)
        if self.faults:
            return proto.ERR_FAULT_ACTIVE, b''
        if rate == 0:
            return proto.ERR_BAD_ARGUMENT, b''
        if rate > self.limits.max_rate_steps_s:
            return proto.ERR_OUT_OF_RANGE, b''
        self.homed = False
        if self.home_switch_closed():
            self._halt()
            self._finish_homing()
            return 0, b''
        # Search downward from wherever the load is believed to be.
        self._homing = True
        self._start_profile(int(math.floor(self._x)) - self.limits.max_steps - HOME_MARGIN_STEPS,
                            rate, self.limits.max_accel_steps_s2)
        self.state = proto.STATE_HOMING
        return 0, b''

    def _cmd_clear_faults(self, data):
        if self.state == proto.STATE_FAULT:
            self.state = proto.STATE_IDLE
        self.faults = 0
        self.lost_steps = 0
        return 0, b''

    def _cmd_configure(self, data):
        max_steps, max_rate, max_accel, watchdog_ms = proto.struct.unpack(
            proto.CONFIGURE_FORMAT, data)
        if self.state not in (proto.STATE_IDLE, proto.STATE_FAULT):
            return proto.ERR_BUSY, b''
        try:
            limits = motion_profile.MotionLimits(max_steps, float(max_rate), float(max_accel))
        except ValueError:
            return proto.ERR_BAD_ARGUMENT, b''
        if not 0 <= self.position_steps <= limits.max_steps:
            return proto.ERR_OUT_OF_RANGE, b''
        self.limits = limits
        self.watchdog_s = watchdog_ms / 1000.0
        return 0, b''
