"""
`check`: every device on its bus, the one expected, and in a sane state.

MD25: scan the I2C bus and name what answers, the board at its address, its
software revision, the battery in range. SCA3000: found, REVID, STATUS clean, an
at-rest reading of 1 g for the configured variant. Stepper board: protocol version,
home switch and faults. Each failure raises `CheckFailed` whose message says what to
look at; a passing check returns its findings as report lines.
"""

import math
import statistics

from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.devices.sca3000.driver import Sca3000Error
from twowheel_ros.devices.sca3000.driver import Sca3000NotFoundError
from twowheel_ros.devices.stepper import protocol as stepper_protocol
from twowheel_ros.devices.stepper.driver import StepperError
from twowheel_ros.devices.stepper.driver import StepperTimeoutError
from twowheel_ros.devices.stepper.driver import StepperVersionError

# Software revisions the MD25 documentation describes (pages give 1 and 4).
KNOWN_MD25_REVISIONS = (1, 2, 3, 4)
MD25_ADDRESSES = range(0x58, 0x60)
# A 12 V battery (the paper's supply) from flat to freshly charged.
BATTERY_MIN_V = 10.5
BATTERY_MAX_V = 14.5
# At rest the magnitude must be 1 g within this: a wrong variant is off by 25 % or more.
ONE_G_TOLERANCE = 0.08
REST_SAMPLES = 50
REST_SAMPLE_S = 0.01


class CheckFailed(Exception):
    """A device is missing or wrong; the message says what to check."""


def scan_i2c(bus, addresses=range(0x03, 0x78)):
    """Return the 7-bit addresses that answer a one-byte read."""
    found = []
    for address in addresses:
        try:
            bus.read_byte(address)
        except OSError:
            continue
        found.append(address)
    return found


def check_md25(robot, address):
    """Find and bring up the MD25; return report lines."""
    found = scan_i2c(robot.md25_bus)
    listed = ', '.join(f'{a:#04x}' for a in found) or 'nothing'
    if address not in found:
        others = [a for a in found if a in MD25_ADDRESSES]
        if others:
            raise CheckFailed(
                f'MD25 not found at {address:#04x}; an MD25-range address answers: '
                f'{", ".join(f"{a:#04x}" for a in others)}. The board address was changed '
                f'(pass --md25-address {others[0]:#04x}, or set i2c_address of md25_driver)')
        raise CheckFailed(
            f'MD25 not found at {address:#04x} (answering on the bus: {listed}). Check the '
            f'SDA/SCL wiring and ground, the pull-ups on SDA and SCL, the MD25 logic supply '
            f'(its green LED), and that the I2C bus is the one the board is on')
    lines = [f'I2C scan: answering {listed}']
    md25 = robot.md25
    try:
        revision = md25.read_revision()
    except Md25Error as err:
        raise CheckFailed(f'MD25 at {address:#04x} answers the scan but not a register '
                          f'read ({err}): check the wiring for noise, the pull-ups') from err
    if revision not in KNOWN_MD25_REVISIONS:
        raise CheckFailed(
            f'the device at {address:#04x} reports software revision {revision}, not one of '
            f'the MD25 revisions {KNOWN_MD25_REVISIONS}: it may be another board (MD23, '
            f'MD49) at the MD25 address')
    lines.append(f'MD25 at {address:#04x}, software revision {revision}'
                 + ('' if revision >= 2 else ' (its 2 s timeout cannot be switched off)'))
    try:
        battery_v = md25.read_battery_v()
    except Md25Error as err:
        raise CheckFailed(f'MD25 battery reading refused ({err}): check the 12 V supply to '
                          f'the MD25 power terminals and its fuse') from err
    if battery_v < BATTERY_MIN_V:
        raise CheckFailed(f'battery {battery_v:.1f} V is low (below {BATTERY_MIN_V} V): '
                          f'charge it before commissioning; the motor figures depend on it')
    if battery_v > BATTERY_MAX_V:
        raise CheckFailed(f'battery {battery_v:.1f} V is above {BATTERY_MAX_V} V: not a 12 V '
                          f'battery? the MD25 and the EMG30s are rated for 12 V')
    try:
        md25.initialise(accel=ACCEL_MAX)
    except Md25Error as err:
        raise CheckFailed(f'MD25 did not take its settings ({err})') from err
    lines.append(f'battery {battery_v:.1f} V (range {BATTERY_MIN_V}..{BATTERY_MAX_V} V); '
                 f'mode 1, acceleration 10, speed regulation off')
    return lines


def check_sca3000(robot, variant):
    """Bring up the SCA3000 and check an at-rest reading; return report lines."""
    imu = robot.imu
    try:
        revid = imu.initialise()
    except Sca3000NotFoundError as err:
        raise CheckFailed(f'{err}. Check the SPI wiring (MISO, MOSI, SCLK, CS), the 3.3 V '
                          f'supply, and that this is the chip select the part is on') from err
    except Sca3000Error as err:
        raise CheckFailed(f'SCA3000 start-up failed: {err}') from err
    status = imu.read_status()
    if status & 0x03:
        raise CheckFailed(f'SCA3000 STATUS 0x{status:02X} is not clean (bit 1: EEPROM '
                          f'checksum error, bit 0: corrupt SPI frame): check the SPI clock '
                          f'and wiring length; a checksum error means a damaged part')
    robot.operator.place('stand')
    samples = []
    for _ in range(REST_SAMPLES):
        robot.advance(REST_SAMPLE_S)
        samples.append(imu.read_accel_mps2())
    mean = [statistics.fmean(s[i] for s in samples) for i in range(3)]
    g_read = math.sqrt(sum(v * v for v in mean)) / imu.gravity_mps2
    lines = [f'SCA3000 REVID 0x{revid:02X} (major {revid >> 4}, minor {revid & 15}), '
             f'STATUS 0x{status:02X}',
             f'at rest: {g_read:.3f} g read as an SCA3000-{variant.upper()}']
    if abs(g_read - 1.0) > ONE_G_TOLERANCE:
        counts_per_g = imu.counts_per_g
        hint = _variant_hint(g_read * counts_per_g)
        raise CheckFailed(
            f'SCA3000 at rest reads {g_read:.3f} g as a {variant.upper()} ({counts_per_g:g} '
            f'counts/g), not 1 g: the part fitted is not the configured variant{hint}; '
            f'set imu.variant in the vehicle file')
    return lines


def _variant_hint(counts_per_g_seen):
    per_g = {name: part.counts_per_g for name, part in variants.VARIANTS.items()}
    best = min(per_g, key=lambda v: abs(per_g[v] - counts_per_g_seen))
    if abs(per_g[best] - counts_per_g_seen) < ONE_G_TOLERANCE * per_g[best]:
        return f' (it reads like an {best.upper()}, {per_g[best]:g} counts/g)'
    return ''


def check_stepper(robot):
    """Handshake the stepper board and read its home switch; return report lines."""
    link = robot.stepper
    try:
        major, minor = link.handshake()
    except StepperVersionError as err:
        raise CheckFailed(f'{err}: update the stepper board firmware or this package') from err
    except StepperTimeoutError as err:
        raise CheckFailed(f'stepper board does not answer ({err}): check the serial port '
                          f"name, the baud rate (38400), TX/RX crossed, the board's power, "
                          f'and that this user may open the port (dialout group)') from err
    except StepperError as err:
        raise CheckFailed(f'stepper link failed: {err}') from err
    status = link.status()
    switch = bool(status.flags & stepper_protocol.FLAG_HOME_SWITCH)
    lines = [f'stepper protocol {major}.{minor}; state {status.state_name}; homed '
             f'{"yes" if status.homed else "no"}; home switch '
             f'{"closed" if switch else "open"} at step {status.position_steps}']
    if status.faults:
        raise CheckFailed(f'stepper board reports faults {", ".join(status.fault_names)}: '
                          f'check the actuator for a jam, then clear the faults')
    if status.position_steps == 0 and status.homed and not switch:
        raise CheckFailed('stepper at step 0 (home) but its home switch reads open: check '
                          'the switch wiring and its pull-up')
    return lines


def run_check(robot, vehicle, md25_address):
    """Run every device check; return report lines (raises CheckFailed on the first)."""
    lines = check_md25(robot, md25_address)
    lines += check_sca3000(robot, vehicle.imu_variant)
    lines += check_stepper(robot)
    return lines
