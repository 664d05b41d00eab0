"""
Register-level emulator of the SCA3000 accelerometer with a spidev-like front end.

The emulator keeps the register file, the lock state and the indirect registers
of the part and answers SPI frames the way the kernel's driver uses them: read
address `reg << 2`, write address `(reg << 2) | 0x02`, `[addr, value]` writes,
auto-decrementing multi-byte reads, STATUS bit 0 set when the previous frame was
corrupt, bit 1 for an EEPROM checksum error, bit 5 set once the three-frame
unlock (0x00, 0x50, 0xA0 to UNLOCK) was received. It powers up in an odd state
(motion detection on, interrupts enabled and pending) because the real part keeps
its settings in non-volatile memory; a driver must initialise it explicitly.

Modelling choices where no source says what the part does (each is a documented
assumption, not a datasheet fact): a frame is corrupt when its address byte has
bit 0 set or a write frame is not exactly two bytes; a corrupt frame's write is
dropped and its read bytes are garbled (XOR with an LFSR sequence); the byte
clocked out during the address byte is 0x00; writing 0xCC to UNLOCK locks again
(openmag); the indirect registers read 0x00 and ignore writes while locked; the
data registers read zero in motion-detection mode and while OUT_CTRL bits 7:5
are not all set; reads below address 0x00 return 0x00. The ring buffer is not
modelled (BUF_COUNT reads 0).

Strict mode (the default): any frame other than the next UNLOCK write aborts an
unlock in progress, and a clock above the part's limit (`SPI_MAX_HZ`) corrupts every
frame as a wrong SPI mode does. The part powers up at rest, 1 g on +z.

The physical side is `set_sample(cx, cy, cz)` (13-bit counts, saturated) and
`set_temperature_c`. Faults: `inject_frame_errors(n)`, `set_stuck(on)`,
`set_miso(level)` (None, 0x00 or 0xFF), `set_checksum_error(on)`.
"""

import collections
import threading

from twowheel_ros.devices.sca3000 import driver as regs
from twowheel_ros.devices.sca3000 import variants

# The production REVID value was not found in any source; this one is arbitrary.
DEFAULT_REVID = 0x12
# Odd power-up state: motion detection on with reserved bits set, interrupts on.
POWER_UP_MODE = regs.MODE_RESERVED_MASK | 0x03
POWER_UP_INT_MASK = 0x14 | 0x03
POWER_UP_INT_STATUS = 0x03
POWER_UP_MD_CTRL = 0xC0 | 0x07
POWER_UP_OUT_CTRL = 0xE0 | 0x1C | 0x01
RELOCK_VALUE = 0xCC
# What the D01's temperature registers report until set_temperature_c is called.
ROOM_TEMPERATURE_C = 25.0
_GARBLE = 0xA5
_WRITABLE = (regs.REG_MODE, regs.REG_CTRL_SEL, regs.REG_UNLOCK, regs.REG_INT_MASK,
             regs.REG_CTRL_DATA)


class Sca3000SpiFrontend:
    """The spidev.SpiDev-like side of the emulator: `xfer2`, `mode`, `max_speed_hz`."""

    def __init__(self, emulator):
        """Attach to an emulator."""
        self._emulator = emulator
        self.mode = 0
        self.max_speed_hz = 1_000_000
        self.bits_per_word = 8
        self.is_open = True

    def close(self):
        """Close the front end; transfers then fail like a closed spidev."""
        self.is_open = False

    def xfer2(self, data):
        """Run one chip-select frame and return the bytes clocked out on MISO."""
        if not self.is_open:
            raise OSError(9, 'SCA3000 emulator SPI front end is closed')
        return self._emulator.transfer(data, self.mode, self.max_speed_hz)

    def xfer(self, data):
        """Run one frame (spidev's xfer; the same as xfer2 for one frame)."""
        return self.xfer2(data)


# The data registers and the axis (0 x, 1 y, 2 z) whose count each holds a byte of.
_DATA_AXIS = {regs.REG_X_LSB: 0, regs.REG_X_MSB: 0, regs.REG_Y_LSB: 1, regs.REG_Y_MSB: 1,
              regs.REG_Z_LSB: 2, regs.REG_Z_MSB: 2}


class Sca3000Emulator:
    """An SCA3000 register file with the part's SPI semantics and fault injection."""

    def __init__(self, variant='d01', revid=DEFAULT_REVID, spi_mode=0, history=256,
                 strict=True):
        """
        Create a powered-up part of `variant` (d01, e02, e04, e05), at rest (+1 g on z).

        `strict` (the default) is the part as demanding as its documentation allows:
        an unlock sequence is aborted by any other frame between its three writes,
        and a clock above `regs.SPI_MAX_HZ` corrupts every frame.
        """
        part = variants.variant(str(variant))
        if not isinstance(revid, int) or not 0 <= revid <= 0xFF:
            raise ValueError(f'revid must be a byte, got {revid!r}')
        self.variant = part.name
        self.part = part
        self.counts_per_g = part.counts_per_g
        self.revid = revid
        self.spi_mode = spi_mode
        self.strict = bool(strict)
        self._lock = threading.RLock()
        self.frames = collections.deque(maxlen=history)
        self.frame_count = 0
        self._miso = None
        self._stuck = False
        self._checksum_error = False
        self._pending_frame_errors = 0
        self._garble_state = _GARBLE
        self.reset()

    # Power and state ------------------------------------------------------------

    def reset(self):
        """Return to the power-up state (sample and faults are kept)."""
        with self._lock:
            self.mode = POWER_UP_MODE
            self.int_mask = POWER_UP_INT_MASK
            self.int_status = POWER_UP_INT_STATUS
            self.ctrl_sel = 0
            self.ctrl = bytearray(32)
            self.ctrl[regs.CTRL_MD_CTRL] = POWER_UP_MD_CTRL
            self.ctrl[regs.CTRL_OUT_CTRL] = POWER_UP_OUT_CTRL
            self.unlocked = False
            self._unlock_progress = 0
            self._previous_frame_corrupt = False
            if not hasattr(self, '_sample'):
                self._sample = (0, 0, int(round(self.counts_per_g)))
                self.set_temperature_c(ROOM_TEMPERATURE_C)
            self._frozen = self._sample

    def spi_device(self):
        """Return a new spidev-like front end on this emulator."""
        return Sca3000SpiFrontend(self)

    @property
    def measurement_mode(self):
        """Return MODE bits 1:0 (0 normal, 1/2 option modes, 3 motion detection)."""
        return self.mode & regs.MODE_MEAS_MASK

    @property
    def functional(self):
        """Return True when OUT_CTRL bits 7:5 are set (else the part does not work)."""
        protected = regs.OUT_CTRL_PROTECTED_MASK
        return self.ctrl[regs.CTRL_OUT_CTRL] & protected == protected

    @property
    def sample_rate_hz(self):
        """Return the direct-read output rate of the current variant and mode, Hz."""
        mode = self.measurement_mode
        return self.part.mode_rates_hz[mode if mode < 3 else 0]

    # Physical side --------------------------------------------------------------

    def set_sample(self, cx, cy, cz):
        """Load a new X, Y, Z sample in counts (saturated to the 13-bit range)."""
        sample = tuple(_saturate(c) for c in (cx, cy, cz))
        with self._lock:
            self._sample = sample
            if not self._stuck:
                self._frozen = sample

    @property
    def sample(self):
        """Return the X, Y, Z counts the data registers hold now."""
        return self._frozen

    def set_temperature_c(self, temp_c):
        """Set the temperature the D01's TEMP registers report, degC."""
        raw = int(round(temp_c / regs.TEMP_SCALE_C + regs.TEMP_OFFSET_RAW))
        with self._lock:
            self._temperature_raw = min(max(raw, 0), 0x1FF)

    # Faults -----------------------------------------------------------------------

    def inject_frame_errors(self, count):
        """Corrupt the next `count` frames (write dropped, read garbled, STATUS bit 0)."""
        if not isinstance(count, int) or count < 0:
            raise ValueError(f'frame error count must be an int >= 0, got {count!r}')
        with self._lock:
            self._pending_frame_errors = count

    def set_stuck(self, stuck):
        """Freeze (True) or release (False) the data registers at the current sample."""
        with self._lock:
            self._stuck = bool(stuck)
            if not self._stuck:
                self._frozen = self._sample

    def set_miso(self, level):
        """Disconnect MISO: every byte reads `level` (0x00 or 0xFF); None reconnects."""
        if level not in (None, 0x00, 0xFF):
            raise ValueError(f'MISO level must be None, 0x00 or 0xFF, got {level!r}')
        with self._lock:
            self._miso = level

    def set_checksum_error(self, on):
        """Set or clear the EEPROM checksum error (STATUS bit 1)."""
        with self._lock:
            self._checksum_error = bool(on)

    # SPI side ---------------------------------------------------------------------

    def transfer(self, data, spi_mode=0, speed_hz=None):
        """Process one chip-select frame `data` (at clock `speed_hz`); return MISO bytes."""
        frame = [int(b) & 0xFF for b in data]
        with self._lock:
            self.frame_count += 1
            self.frames.append(tuple(frame))
            if not frame:
                return []
            corrupt = False
            if self._pending_frame_errors:
                self._pending_frame_errors -= 1
                corrupt = True
            if spi_mode != self.spi_mode:
                corrupt = True
            if self.strict and speed_hz is not None and speed_hz > regs.SPI_MAX_HZ:
                corrupt = True
            addr_byte = frame[0]
            reg = addr_byte >> 2
            is_write = bool(addr_byte & regs.WRITE_FLAG)
            if self.strict and not (is_write and reg == regs.REG_UNLOCK):
                # The three unlock writes must follow each other with no other frame.
                self._unlock_progress = 0
            if addr_byte & 0x01 or (is_write and len(frame) != 2):
                corrupt = True
            status = self._status_byte()
            if is_write:
                reply = [0x00] * len(frame)
                if not corrupt:
                    self._write(reg, frame[1])
            else:
                reply = [0x00] + self._read_sequence(reg, len(frame) - 1, status)
            if corrupt:
                reply = [b ^ self._next_garble() for b in reply]
            self._previous_frame_corrupt = corrupt
            if self._miso is not None:
                reply = [self._miso] * len(frame)
            return reply

    def _next_garble(self):
        # An 8-bit Galois LFSR: garbled bytes differ from frame to frame, as line
        # noise would, instead of a constant pattern a driver could mistake for data.
        state = self._garble_state
        state = ((state >> 1) ^ 0xB8) if state & 1 else state >> 1
        self._garble_state = state
        return state

    def _status_byte(self):
        status = 0x00
        if self.unlocked:
            status |= regs.STATUS_LOCK_BIT
        if self._checksum_error:
            status |= regs.STATUS_CHECKSUM_ERROR
        if self._previous_frame_corrupt:
            status |= regs.STATUS_FRAME_ERROR
        return status

    def _data_counts(self):
        if self.measurement_mode == 3 or not self.functional:
            return (0, 0, 0)
        return self._frozen

    def _read_sequence(self, start, count, status):
        counts = None
        acknowledged = False
        out = []
        for i in range(count):
            reg = start - i
            if reg < 0:
                out.append(0x00)
                continue
            axis = _DATA_AXIS.get(reg)
            if axis is not None:
                if counts is None:
                    # Read once per frame: the frame's bytes come from one sample.
                    counts = self._data_counts()
                msb, lsb = regs.encode_count(counts[axis])
                out.append(msb if reg & 0x01 else lsb)
            elif reg == regs.REG_REVID:
                out.append(self.revid)
            elif reg == regs.REG_STATUS:
                out.append(status)
            elif reg in (regs.REG_TEMP_LSB, regs.REG_TEMP_MSB):
                out.append(self._temperature_byte(reg))
            elif reg == regs.REG_MODE:
                out.append(self.mode)
            elif reg == regs.REG_INT_STATUS:
                out.append(self.int_status)
                acknowledged = True
            elif reg == regs.REG_CTRL_SEL:
                out.append(self.ctrl_sel)
            elif reg == regs.REG_INT_MASK:
                out.append(self.int_mask)
            elif reg == regs.REG_CTRL_DATA:
                out.append(self.ctrl[self.ctrl_sel] if self.unlocked else 0x00)
            else:
                out.append(0x00)
        if acknowledged:
            self.int_status = 0x00
        return out

    def _temperature_byte(self, reg):
        if not self.part.has_temperature:
            return 0x00
        raw = self._temperature_raw
        if reg == regs.REG_TEMP_MSB:
            return (raw >> 3) & 0x3F
        return (raw & 0x07) << 5

    def _write(self, reg, value):
        if reg not in _WRITABLE:
            return
        if reg == regs.REG_UNLOCK:
            self._unlock_step(value)
        elif reg == regs.REG_MODE:
            self.mode = value
        elif reg == regs.REG_INT_MASK:
            self.int_mask = value
        elif reg == regs.REG_CTRL_SEL:
            self.ctrl_sel = value & 0x1F
        elif reg == regs.REG_CTRL_DATA and self.unlocked:
            self.ctrl[self.ctrl_sel] = value

    def _unlock_step(self, value):
        if value == RELOCK_VALUE:
            self.unlocked = False
            self._unlock_progress = 0
            return
        expected = regs.UNLOCK_SEQUENCE[self._unlock_progress]
        if value == expected:
            self._unlock_progress += 1
            if self._unlock_progress == len(regs.UNLOCK_SEQUENCE):
                self.unlocked = True
                self._unlock_progress = 0
        else:
            # A wrong byte restarts the sequence (0x00 may begin a new one).
            self._unlock_progress = 1 if value == regs.UNLOCK_SEQUENCE[0] else 0


def _saturate(count):
    value = float(count)
    if value != value:
        raise ValueError('SCA3000 sample count must be a number, got NaN')
    value = int(round(value))
    return min(max(value, variants.COUNT_MIN), variants.COUNT_MAX)
