"""
Driver for the VTI/Murata SCA3000 3-axis accelerometer over an injected SPI device.

The SPI device is anything with `xfer2(list) -> list` and `mode`, `max_speed_hz`
attributes: a `spidev.SpiDev` on the robot, the front end of
`sca3000_emulator.Sca3000Emulator` in tests and in the simulator.

Frames (the kernel's IIO driver): the first byte is `reg << 2` for a read and
`(reg << 2) | 0x02` for a write; a write is `[addr, value]` in one chip-select
frame, a read clocks out N bytes after the address byte, and multi-byte reads
auto-decrement the register address.

X/Y/Z in one frame: reading 2 bytes at an axis MSB register is documented to
return MSB then LSB (the kernel reads every axis that way). Carrying the
decrement on, a 6-byte read that starts at Z_MSB (0x09) returns Z_MSB, Z_LSB,
Y_MSB, Y_LSB, X_MSB, X_LSB: one frame, one consistent sample. That multi-axis
continuation is derived from the decrement rule, not verified against the
datasheet, so it is off by default (`burst_read=False`): one 2-byte frame per axis
MSB, the kernel's proven access.

Every transaction is followed by a verification frame, a 3-byte read from
STATUS (STATUS, register 0x01, REVID by the same auto-decrement): STATUS bit 0
says the previous frame was corrupt (the transaction is retried, then
`Sca3000FrameError`), bit 1 is the EEPROM checksum error
(`Sca3000ChecksumError`), and the REVID byte, which must equal the start-up
value, shows that the verification frame itself is intact and catches a device
that went away: a disconnected MISO reads all 0x00 or all 0xFF, which a STATUS
byte alone cannot tell from a quiet device (`Sca3000BusError`).
"""

import time

from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.devices.sca3000.variants import COUNT_MAX
from twowheel_ros.devices.sca3000.variants import COUNT_MIN

# Direct registers (addresses as the kernel's driver has them).
REG_REVID = 0x00
REG_STATUS = 0x02
REG_X_LSB = 0x04
REG_X_MSB = 0x05
REG_Y_LSB = 0x06
REG_Y_MSB = 0x07
REG_Z_LSB = 0x08
REG_Z_MSB = 0x09
REG_BUF_DATA = 0x0F
REG_TEMP_LSB = 0x12
REG_TEMP_MSB = 0x13
REG_MODE = 0x14
REG_BUF_COUNT = 0x15
REG_INT_STATUS = 0x16
REG_CTRL_SEL = 0x18
REG_UNLOCK = 0x1E
REG_INT_MASK = 0x21
REG_CTRL_DATA = 0x22

# Indirect registers, reached through CTRL_SEL / CTRL_DATA after the unlock.
CTRL_I2C_DISABLE = 0x01
CTRL_MD_CTRL = 0x02
CTRL_MD_Y_TH = 0x03
CTRL_MD_X_TH = 0x04
CTRL_MD_Z_TH = 0x05
CTRL_OUT_CTRL = 0x0B

STATUS_LOCK_BIT = 0x20  # set = unlocked (the kernel's reading of the bit)
STATUS_CHECKSUM_ERROR = 0x02
STATUS_FRAME_ERROR = 0x01

MODE_RESERVED_MASK = 0x28
MODE_MEAS_MASK = 0x03
MODE_MEAS_NORMAL = 0x00
INT_MASK_RESERVED_MASK = 0x1C
MD_CTRL_PROTECTED_MASK = 0xC0
OUT_CTRL_PROTECTED_MASK = 0xE0
# X, Y and Z into the ring buffer, decimation /4 (the kernel's clean set-up).
OUT_CTRL_XYZ_DIV4 = 0x1C | 0x02

UNLOCK_SEQUENCE = (0x00, 0x50, 0xA0)

READ_FLAG = 0x00
WRITE_FLAG = 0x02

# The kernel's scales are per standard gravity.
STANDARD_GRAVITY_MPS2 = 9.80665
# D01 temperature: T ~ (raw - 214.6) * 0.5556 degC (kernel; the unit is unconfirmed).
TEMP_OFFSET_RAW = 214.6
TEMP_SCALE_C = 0.555556

_AXIS_INDEX = {'x': 0, 'y': 1, 'z': 2}

# Fastest SPI clock the part is known to run at (an ATmega128 example for the D01 runs
# it at 4 MHz); the datasheet's own figure could not be retrieved. Faster is refused.
SPI_MAX_HZ = 4_000_000
# Identical X, Y, Z samples in a row that mean a stuck data path: with the part's noise
# ten in a row do not happen, and the tilt filter fuses a frozen reading as a body that
# does not move (doc/decisions/device-faults.md).
DEFAULT_STUCK_LIMIT = 10
# Wait after RST is released before the first frame (openmag waits about 20 ms).
DEFAULT_STARTUP_DELAY_S = 0.02
# At rest |f| must be within this of 1 g. The closest two sensitivities (D01 1333 and
# E02 1000 counts/g) differ by a third, so a wrong variant cannot pass.
DEFAULT_AT_REST_TOLERANCE_G = 0.15
AT_REST_SAMPLES = 8


class Sca3000Error(Exception):
    """Base class of every SCA3000 driver error."""


class Sca3000BusError(Sca3000Error):
    """The SPI transfer failed or returned what no connected device returns."""


class Sca3000NotFoundError(Sca3000Error):
    """No device answers: REVID reads all 0x00 or all 0xFF (MISO floating or stuck)."""


class Sca3000WrongPartError(Sca3000Error):
    """A device answers but does not behave like the expected SCA3000."""


class Sca3000LockError(Sca3000Error):
    """The unlock sequence for the indirect registers was not accepted."""


class Sca3000FrameError(Sca3000Error):
    """STATUS kept reporting a corrupt SPI frame after the retries."""


class Sca3000ChecksumError(Sca3000Error):
    """STATUS reports an EEPROM checksum error: the calibration cannot be trusted."""


class Sca3000StuckError(Sca3000Error):
    """The same sample came back too many reads in a row (stuck data path)."""


class Sca3000AtRestError(Sca3000Error):
    """At start the part does not read 1 g: the wrong variant, or not at rest."""


class Sca3000UnsupportedError(Sca3000Error):
    """The variant has no such feature (temperature is D01 only)."""


def read_address(reg):
    """Return the address byte that starts a read of register `reg`."""
    _check_reg(reg)
    return (reg << 2) | READ_FLAG


# The read frames of the registers read every sample, built once (_xfer sends a copy).
_READ_FRAMES = {}
_READ_FRAME_BYTES_KEPT = 8


def write_address(reg):
    """Return the address byte that starts a write of register `reg`."""
    _check_reg(reg)
    return (reg << 2) | WRITE_FLAG


def _check_reg(reg):
    if not isinstance(reg, int) or not 0 <= reg <= 0x3F:
        raise ValueError(f'SCA3000 register must be an int 0..0x3F, got {reg!r}')


def decode_count(msb, lsb):
    """Decode an axis register pair: signed 16-bit MSB:LSB shifted right by 3."""
    raw = ((msb & 0xFF) << 8) | (lsb & 0xFF)
    if raw & 0x8000:
        raw -= 0x10000
    return raw >> 3


def encode_count(count):
    """Encode a 13-bit count as its (MSB, LSB) register pair (the inverse of decode)."""
    count = int(count)
    if not COUNT_MIN <= count <= COUNT_MAX:
        raise ValueError(f'SCA3000 count must be {COUNT_MIN}..{COUNT_MAX}, got {count}')
    raw = (count << 3) & 0xFFFF
    return raw >> 8, raw & 0xFF


def decode_temperature_raw(msb, lsb):
    """Return the 9-bit D01 temperature code from TEMP_MSB and TEMP_LSB."""
    return ((msb & 0x3F) << 3) | ((lsb & 0xE0) >> 5)


def temperature_raw_to_c(raw):
    """Convert the 9-bit temperature code to degrees Celsius (kernel scale/offset)."""
    return (raw - TEMP_OFFSET_RAW) * TEMP_SCALE_C


def check_spi_speed(max_speed_hz):
    """Raise ValueError unless `max_speed_hz` is a clock the part allows (<= SPI_MAX_HZ)."""
    if isinstance(max_speed_hz, bool) or not isinstance(max_speed_hz, int) \
            or max_speed_hz <= 0:
        raise ValueError(f'max_speed_hz must be a positive int, got {max_speed_hz!r}')
    if max_speed_hz > SPI_MAX_HZ:
        raise ValueError(f'SPI clock {max_speed_hz / 1e6:g} MHz is above the '
                         f'{SPI_MAX_HZ / 1e6:g} MHz the SCA3000 is known to run at')
    return max_speed_hz


def parse_axis_map(axis_map):
    """
    Validate an axis map and return it as ((index, sign), ...) for body x, y, z.

    `axis_map` names, for each body axis x, y, z in turn, the sensor axis that
    points along it with an optional sign, e.g. ('y', '-x', 'z') for a sensor
    turned 90 degrees about z. It must be a proper rotation (a right-handed
    permutation with signs), so a mirrored mounting is rejected.
    """
    if axis_map is None:
        return ((0, 1.0), (1, 1.0), (2, 1.0))
    if isinstance(axis_map, str) or len(axis_map) != 3:
        raise ValueError(f'axis_map must be three axis names like ("x", "-y", "-z"), '
                         f'got {axis_map!r}')
    parsed = []
    for name in axis_map:
        if not isinstance(name, str):
            raise ValueError(f'axis_map entries must be strings, got {name!r}')
        text = name.strip().lower()
        sign = 1.0
        if text and text[0] in '+-':
            sign = -1.0 if text[0] == '-' else 1.0
            text = text[1:]
        if text not in _AXIS_INDEX:
            raise ValueError(f'axis_map entry {name!r} is not one of x, y, z with a sign')
        parsed.append((_AXIS_INDEX[text], sign))
    if sorted(index for index, _ in parsed) != [0, 1, 2]:
        raise ValueError(f'axis_map {axis_map!r} must use each sensor axis once')
    matrix = [[0.0] * 3 for _ in range(3)]
    for row, (index, sign) in enumerate(parsed):
        matrix[row][index] = sign
    det = (matrix[0][0] * (matrix[1][1] * matrix[2][2] - matrix[1][2] * matrix[2][1])
           - matrix[0][1] * (matrix[1][0] * matrix[2][2] - matrix[1][2] * matrix[2][0])
           + matrix[0][2] * (matrix[1][0] * matrix[2][1] - matrix[1][1] * matrix[2][0]))
    if det < 0.0:
        raise ValueError(f'axis_map {axis_map!r} is a reflection, not a rotation')
    return tuple(parsed)


class Sca3000Driver:
    """
    The SCA3000 over an injected spidev-like device.

    `variant` (d01, e02, e04, e05) sets the sensitivity; `axis_map` maps sensor
    axes to body axes for `read_accel_body_mps2` (identity by default); `retries`
    bounds the re-reads after a corrupt frame. `expected_revid_major`, when given,
    is the set of REVID major numbers accepted as the right part (no primary
    source gives the production value, so by default any answering device passes
    the REVID check and the MODE read-back decides). `stuck_limit` (None = off)
    raises `Sca3000StuckError` after that many identical samples in a row.
    """

    def __init__(self, spi, variant='d01', spi_mode=0, max_speed_hz=1_000_000,
                 retries=3, burst_read=False, check_revid=True, axis_map=None,
                 expected_revid_major=None, stuck_limit=DEFAULT_STUCK_LIMIT,
                 gravity_mps2=STANDARD_GRAVITY_MPS2, unlock_check=True,
                 startup_delay_s=DEFAULT_STARTUP_DELAY_S,
                 at_rest_tolerance_g=DEFAULT_AT_REST_TOLERANCE_G, sleep=time.sleep):
        """
        Configure the SPI device (mode, clock) and validate the options.

        Safe defaults: one proven 2-byte frame per axis (`burst_read` off), every
        transaction checked against REVID (`check_revid`), STATUS read after the
        unlock (`unlock_check`), `startup_delay_s` before the first frame, and the
        at-rest check of `initialise` (`at_rest_tolerance_g`, 0 = off).
        """
        if not hasattr(spi, 'xfer2'):
            raise ValueError(f'spi must have xfer2(list) -> list, got {type(spi).__name__}')
        part = variants.variant(str(variant))
        if spi_mode not in (0, 1, 2, 3):
            raise ValueError(f'SPI mode must be 0..3, got {spi_mode!r}')
        check_spi_speed(max_speed_hz)
        if not startup_delay_s >= 0.0:
            raise ValueError(f'startup_delay_s must be >= 0, got {startup_delay_s!r}')
        if not 0.0 <= at_rest_tolerance_g < 1.0:
            raise ValueError(f'at_rest_tolerance_g must be 0 (off) .. < 1, got '
                             f'{at_rest_tolerance_g!r}')
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f'retries must be an int >= 0, got {retries!r}')
        if stuck_limit is not None and (not isinstance(stuck_limit, int) or stuck_limit < 2):
            raise ValueError(f'stuck_limit must be None or an int >= 2, got {stuck_limit!r}')
        if not gravity_mps2 > 0.0:
            raise ValueError(f'gravity_mps2 must be positive, got {gravity_mps2!r}')
        self.spi = spi
        self.variant = part.name
        self.counts_per_g = part.counts_per_g
        self.has_temperature = part.has_temperature
        self.retries = retries
        self.burst_read = bool(burst_read)
        self.check_revid = bool(check_revid)
        self.axis_map = parse_axis_map(axis_map)
        self.expected_revid_major = (None if expected_revid_major is None
                                     else frozenset(int(m) for m in expected_revid_major))
        self.stuck_limit = stuck_limit
        self.gravity_mps2 = float(gravity_mps2)
        self.unlock_check = bool(unlock_check)
        self.startup_delay_s = float(startup_delay_s)
        self.at_rest_tolerance_g = float(at_rest_tolerance_g)
        self._sleep = sleep
        self.revid = None
        self.initialised = False
        self.stats = {'frames': 0, 'reads': 0, 'frame_errors': 0, 'retries': 0}
        self._last_sample = None
        self._same_count = 0
        spi.mode = spi_mode
        spi.max_speed_hz = max_speed_hz

    @classmethod
    def open_spidev(cls, bus, device, **kwargs):
        """Open /dev/spidev<bus>.<device> with the spidev package and wrap it."""
        import spidev
        spi = spidev.SpiDev()
        try:
            spi.open(bus, device)
        except OSError as err:
            raise Sca3000BusError(f'/dev/spidev{bus}.{device}: cannot open SPI device: '
                                  f'{err.strerror or err}') from err
        return cls(spi, **kwargs)

    @classmethod
    def open(cls, bus, device, **kwargs):  # noqa: A003 - spidev's own verb, kept for callers
        """Open /dev/spidev<bus>.<device> and wrap it (the same as `open_spidev`)."""
        return cls.open_spidev(bus, device, **kwargs)

    # Frames -------------------------------------------------------------------

    def _xfer(self, frame):
        self.stats['frames'] += 1
        try:
            reply = self.spi.xfer2(list(frame))
        except OSError as err:
            raise Sca3000BusError(f'SCA3000 SPI transfer failed: {err}') from err
        if reply is None or len(reply) != len(frame):
            raise Sca3000BusError(f'SCA3000 SPI transfer returned {reply!r} for a '
                                  f'{len(frame)}-byte frame')
        return list(reply)

    def _raw_read(self, reg, count):
        frame = _READ_FRAMES.get((reg, count))
        if frame is None:
            frame = (read_address(reg),) + (0,) * count
            if count <= _READ_FRAME_BYTES_KEPT:
                _READ_FRAMES[(reg, count)] = frame
        return self._xfer(frame)[1:]

    def _raw_write(self, reg, value):
        if not isinstance(value, int) or not 0 <= value <= 0xFF:
            raise ValueError(f'SCA3000 register value must be a byte, got {value!r}')
        self._xfer([write_address(reg), value])

    def _status_problem(self, status):
        """Return (error class, message) for a STATUS byte, or None if it is clean."""
        if status == 0xFF:
            return Sca3000BusError, 'STATUS reads 0xFF: MISO stuck high or device lost'
        if status & STATUS_CHECKSUM_ERROR:
            return Sca3000ChecksumError, (f'STATUS 0x{status:02X}: EEPROM checksum error '
                                          f'(calibration corrupt)')
        if status & STATUS_FRAME_ERROR:
            return Sca3000FrameError, f'STATUS 0x{status:02X}: previous SPI frame corrupt'
        return None

    def _checked(self, action):
        """
        Run `action()` (one frame), then a verification frame; retry on trouble.

        The verification frame reads 3 bytes from STATUS: by the auto-decrement
        that is STATUS, register 0x01, REVID. STATUS bit 0 says whether the
        action's frame was corrupt; the REVID byte, known since start-up, says
        whether the verification frame itself came through intact (a corrupt
        STATUS byte cannot vouch for anything). A REVID of all 0x00 / 0xFF is a
        stuck MISO (bus error); any other mismatch is retried as a frame error.
        With `check_revid` off, or before REVID is known, a 1-byte STATUS read.
        """
        problem = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats['retries'] += 1
            result = action()
            if self.check_revid and self.revid is not None:
                status, _, revid = self._raw_read(REG_STATUS, 3)
                # A wrong REVID byte means the STATUS byte beside it is not to be trusted.
                problem = self._revid_problem(revid) or self._status_problem(status)
            else:
                status = self._raw_read(REG_STATUS, 1)[0]
                problem = self._status_problem(status)
            if problem is None:
                return result, status
            if problem[0] is Sca3000FrameError:
                self.stats['frame_errors'] += 1
        error_class, message = problem
        raise error_class(f'{message} (after {self.retries} retries)')

    def _revid_problem(self, revid):
        if revid == self.revid:
            return None
        if revid in (0x00, 0xFF):
            return Sca3000BusError, (f'REVID now reads 0x{revid:02X}, was 0x{self.revid:02X} '
                                     f'at start-up: MISO disconnected or device lost')
        return Sca3000FrameError, (f'REVID read 0x{revid:02X} instead of '
                                   f'0x{self.revid:02X}: corrupt frame')

    def read_register(self, reg, count=1):
        """Read `count` bytes starting at `reg` (auto-decrement), STATUS-checked."""
        if not isinstance(count, int) or count < 1:
            raise ValueError(f'read count must be an int >= 1, got {count!r}')
        data, _ = self._checked(lambda: self._raw_read(reg, count))
        return data if count > 1 else data[0]

    def write_register(self, reg, value):
        """Write one byte to `reg`, STATUS-checked (a corrupt write is re-sent)."""
        self._checked(lambda: self._raw_write(reg, value))

    def read_status(self):
        """Read the STATUS register (no retry: the byte itself is the answer)."""
        return self._raw_read(REG_STATUS, 1)[0]

    def is_unlocked(self):
        """Return True when STATUS bit 5 says the indirect registers are unlocked."""
        return bool(self.read_register(REG_STATUS) & STATUS_LOCK_BIT)

    def unlock(self):
        """
        Send the unlock sequence as the kernel does: three frames, back to back.

        No frame goes between them (the part may restart the sequence on any other
        frame). With `unlock_check` a checked STATUS read then confirms bit 5.
        """
        for value in UNLOCK_SEQUENCE:
            self._raw_write(REG_UNLOCK, value)
        if self.unlock_check and not self.is_unlocked():
            raise Sca3000LockError('SCA3000 did not unlock: STATUS bit 5 still clear after '
                                   'writing 0x00, 0x50, 0xA0 to UNLOCK')

    def read_ctrl(self, sel):
        """Read an indirect register through CTRL_SEL / CTRL_DATA (unlocking first)."""
        if not self.is_unlocked():
            self.unlock()
        self.write_register(REG_CTRL_SEL, sel)
        return self.read_register(REG_CTRL_DATA)

    def write_ctrl(self, sel, value):
        """Write an indirect register through CTRL_SEL / CTRL_DATA (unlocking first)."""
        if not self.is_unlocked():
            self.unlock()
        self.write_register(REG_CTRL_SEL, sel)
        self.write_register(REG_CTRL_DATA, value)

    # Start-up -----------------------------------------------------------------

    def initialise(self, startup_delay_s=None, check_at_rest=True):
        """
        Identify the part and put it in normal measurement mode; return REVID.

        `startup_delay_s` (default: the driver's) waits before the first frame. With
        `check_at_rest` (and a non-zero tolerance) the part must read 1 g at the end
        (`check_at_rest`). The set-up follows the kernel's clean set-up:
        acknowledge INT_STATUS, clear the motion-detect enables (keeping MD_CTRL
        bits 7:6), OUT_CTRL X/Y/Z with /4 keeping bits 7:5, INT_MASK active-low
        with no sources keeping bits 4:2, MODE normal measurement keeping bits 5
        and 3. The MODE and OUT_CTRL read-backs reject a device that does not
        behave like an SCA3000.
        """
        delay_s = self.startup_delay_s if startup_delay_s is None else startup_delay_s
        if delay_s:
            self._sleep(delay_s)
        self.initialised = False
        self.revid = None
        # Two equal reads in a row: a corrupt first frame must not become the reference.
        revid = self._raw_read(REG_REVID, 1)[0]
        for _ in range(self.retries + 1):
            again = self._raw_read(REG_REVID, 1)[0]
            if again == revid:
                break
            self.stats['frame_errors'] += 1
            revid = again
        else:
            raise Sca3000FrameError(f'REVID reads kept changing (last 0x{revid:02X}) over '
                                    f'{self.retries + 2} frames: SPI link unreliable')
        if revid in (0x00, 0xFF):
            raise Sca3000NotFoundError(f'SCA3000 not found: REVID reads 0x{revid:02X} '
                                       f'(MISO floating or stuck, or no device on this '
                                       f'chip select)')
        major = revid >> 4
        if self.expected_revid_major is not None and major not in self.expected_revid_major:
            raise Sca3000WrongPartError(
                f'REVID 0x{revid:02X} has major revision {major}, expected one of '
                f'{sorted(self.expected_revid_major)}: not the expected SCA3000')
        # From here on every transaction is verified against this REVID.
        self.revid = revid
        # Reading INT_STATUS acknowledges whatever was pending at power-up.
        self.read_register(REG_INT_STATUS)
        md_ctrl = self.read_ctrl(CTRL_MD_CTRL)
        self.write_ctrl(CTRL_MD_CTRL, md_ctrl & MD_CTRL_PROTECTED_MASK)
        out_ctrl = self.read_ctrl(CTRL_OUT_CTRL)
        if out_ctrl & OUT_CTRL_PROTECTED_MASK != OUT_CTRL_PROTECTED_MASK:
            raise Sca3000WrongPartError(
                f'OUT_CTRL reads 0x{out_ctrl:02X}: protected bits 7:5 are not set, so the '
                f'part would not function (wrong part or corrupted configuration)')
        new_out = (out_ctrl & OUT_CTRL_PROTECTED_MASK) | OUT_CTRL_XYZ_DIV4
        self.write_ctrl(CTRL_OUT_CTRL, new_out)
        self._verify(CTRL_OUT_CTRL, new_out, self.read_ctrl(CTRL_OUT_CTRL), 'OUT_CTRL')
        int_mask = self.read_register(REG_INT_MASK)
        new_mask = int_mask & INT_MASK_RESERVED_MASK
        self.write_register(REG_INT_MASK, new_mask)
        self._verify(REG_INT_MASK, new_mask, self.read_register(REG_INT_MASK), 'INT_MASK')
        mode = self.read_register(REG_MODE)
        new_mode = (mode & MODE_RESERVED_MASK) | MODE_MEAS_NORMAL
        self.write_register(REG_MODE, new_mode)
        self._verify(REG_MODE, new_mode, self.read_register(REG_MODE), 'MODE')
        self.revid = revid
        self.initialised = True
        self._last_sample = None
        self._same_count = 0
        if check_at_rest and self.at_rest_tolerance_g:
            self.check_at_rest()
        return revid

    def check_at_rest(self):
        """
        Check that the part, at rest, reads 1 g; return |f| in g.

        The mean of AT_REST_SAMPLES samples must be within `at_rest_tolerance_g` of
        1 g, else `Sca3000AtRestError` names the variant whose sensitivity would make
        it 1 g (a D01 configured as E05 reads 8.3 g), or says that none does.
        """
        sums = [0.0, 0.0, 0.0]
        # Equal samples at rest are no stuck data path: the stuck count starts afterwards.
        stuck_limit, self.stuck_limit = self.stuck_limit, None
        try:
            for _ in range(AT_REST_SAMPLES):
                for axis, count in enumerate(self.read_accel_counts()):
                    sums[axis] += count
        finally:
            self.stuck_limit = stuck_limit
        counts = sum((total / AT_REST_SAMPLES) ** 2 for total in sums) ** 0.5
        magnitude_g = counts / self.counts_per_g
        tolerance = self.at_rest_tolerance_g
        if abs(magnitude_g - 1.0) <= tolerance:
            return magnitude_g
        per_g_of = {name: part.counts_per_g for name, part in variants.VARIANTS.items()}
        fits = sorted((abs(counts / per_g - 1.0), name) for name, per_g in per_g_of.items()
                      if abs(counts / per_g - 1.0) <= tolerance)
        if fits:
            name = fits[0][1]
            hint = (f'the counts fit an SCA3000-{name.upper()} '
                    f'({counts / per_g_of[name]:.2f} g): set the variant to {name}')
        else:
            hint = 'no variant fits: the part is not at rest, or not an SCA3000 listed here'
        raise Sca3000AtRestError(
            f'SCA3000-{self.variant.upper()} reads {magnitude_g:.2f} g at rest '
            f'({counts:.0f} counts, expected 1 g +- {tolerance:.2f} g); {hint}')

    @staticmethod
    def _verify(reg, wrote, read_back, name):
        if read_back != wrote:
            raise Sca3000WrongPartError(f'{name} (0x{reg:02X}) read back 0x{read_back:02X} '
                                        f'after writing 0x{wrote:02X}: the device does not '
                                        f'behave like an SCA3000')

    # Measurements ---------------------------------------------------------------

    def _require_initialised(self):
        if not self.initialised:
            raise Sca3000Error('SCA3000 driver not initialised: call initialise() first')

    def read_accel_counts(self):
        """Read X, Y, Z as signed 13-bit counts in the sensor frame (one sample)."""
        self._require_initialised()
        self.stats['reads'] += 1
        if self.burst_read:
            data, _ = self._checked(lambda: self._raw_read(REG_Z_MSB, 6))
            z = decode_count(data[0], data[1])
            y = decode_count(data[2], data[3])
            x = decode_count(data[4], data[5])
        else:
            values = []
            for reg in (REG_X_MSB, REG_Y_MSB, REG_Z_MSB):
                pair, _ = self._checked(lambda reg=reg: self._raw_read(reg, 2))
                values.append(decode_count(*pair))
            x, y, z = values
        sample = (x, y, z)
        if self.stuck_limit is not None:
            self._same_count = self._same_count + 1 if sample == self._last_sample else 1
            self._last_sample = sample
            if self._same_count >= self.stuck_limit:
                raise Sca3000StuckError(f'SCA3000 returned {sample} {self._same_count} '
                                        f'reads in a row: data path stuck')
        return sample

    def counts_to_mps2(self, counts):
        """Convert a count triple to specific force in m/s^2 (same frame)."""
        scale = self.gravity_mps2 / self.counts_per_g
        return tuple(c * scale for c in counts)

    def read_accel_mps2(self):
        """Read specific force (fx, fy, fz) in m/s^2 in the sensor frame (+1 g up at rest)."""
        return self.counts_to_mps2(self.read_accel_counts())

    def sensor_to_body(self, vec):
        """Map a sensor-frame vector to the body frame with the driver's axis_map."""
        return tuple(sign * vec[index] for index, sign in self.axis_map)

    def read_accel_body_mps2(self):
        """Read specific force in m/s^2 in the body frame (through `axis_map`)."""
        return self.sensor_to_body(self.read_accel_mps2())

    def read_temperature_c(self):
        """Read the D01 temperature in degrees Celsius (unit per the kernel, unconfirmed)."""
        self._require_initialised()
        if not self.has_temperature:
            raise Sca3000UnsupportedError(f'SCA3000-{self.variant.upper()} has no '
                                          f'temperature sensor (D01 only)')
        (msb, lsb), _ = self._checked(lambda: self._raw_read(REG_TEMP_MSB, 2))
        return temperature_raw_to_c(decode_temperature_raw(msb, lsb))
