"""Tests of the MD25 driver over I2C against the register emulator, and of the emulator."""

import errno

import pytest

from twowheel_ros.devices.md25.driver import Md25BusError
from twowheel_ros.devices.md25.driver import Md25DataError
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.driver import Md25OpenError
from twowheel_ros.devices.md25.driver import Md25UnsupportedError
from twowheel_ros.devices.md25.emulator import Md25Emulator

ADDR = 0x58


def make(revision=4, address=ADDR, **kwargs):
    """Return (emulator, driver) on the emulator's I2C front end, clocked by the emulator."""
    emu = Md25Emulator(revision=revision, address=address)
    transport = Md25I2c(emu.i2c_bus(), address=address,
                        block_speed_write=kwargs.pop('block_speed_write', False))
    kwargs.setdefault('clock', lambda: emu.t_s)
    kwargs.setdefault('sleep', emu.advance)
    return emu, Md25Driver(transport, **kwargs)


class TickingBus:
    """Pass-through bus that advances the emulator 25 ms after every transaction."""

    def __init__(self, emu):
        self.emu = emu
        self.bus = emu.i2c_bus()
        self.max_abs_output = 0.0

    def _after(self, result):
        self.emu.advance(0.025)
        self.max_abs_output = max(self.max_abs_output,
                                  *(abs(o) for o in self.emu.motor_outputs()))
        return result

    def read_byte_data(self, *args):
        return self._after(self.bus.read_byte_data(*args))

    def read_i2c_block_data(self, *args):
        return self._after(self.bus.read_i2c_block_data(*args))

    def write_byte_data(self, *args):
        return self._after(self.bus.write_byte_data(*args))

    def write_i2c_block_data(self, *args):
        return self._after(self.bus.write_i2c_block_data(*args))


# -- start-up -------------------------------------------------------------------------------

def test_initialise_sets_mode_regulation_accel_timeout():
    emu, drv = make()
    assert emu.mode == 0 and emu.accel == 5 and emu.regulation_enabled
    info = drv.initialise(accel=10)
    assert info == {'revision': 4, 'mode': 1, 'accel': 10, 'battery_v': 12.0,
                    'timeout_enabled': True}
    assert emu.mode == 1 and emu.accel == 10
    assert not emu.regulation_enabled
    assert emu.timeout_enabled
    assert emu.speed_registers == (0, 0)
    assert emu.motor_targets() == (0.0, 0.0)
    assert (drv.mode, drv.accel, drv.regulation_enabled, drv.timeout_enabled) == (1, 10,
                                                                                  False, True)


def test_initialise_never_lets_power_up_speed_run_the_motors():
    # At power-up the speed registers hold 128: in mode 1 that is full reverse.
    emu = Md25Emulator()
    bus = TickingBus(emu)
    drv = Md25Driver(Md25I2c(bus), clock=lambda: emu.t_s)
    drv.initialise(accel=10)
    # Two transactions (speed 1, speed 2) separate the mode switch from the stop; at one
    # 25 ms tick per transaction and acceleration 1 that is at most 2 units (not 10).
    assert bus.max_abs_output <= 2.0
    emu.advance(0.2)
    assert emu.motor_outputs() == (0.0, 0.0)


def test_initialise_on_revision_1_sends_no_timeout_command():
    emu, drv = make(revision=1)
    info = drv.initialise()
    # No command can switch or confirm the timeout on this revision: it is not claimed.
    assert info['revision'] == 1 and info['timeout_enabled'] is None
    assert emu.ignored_writes == 0
    with pytest.raises(Md25UnsupportedError, match='revision 1'):
        drv.set_timeout(False)


def test_initialise_reports_a_board_that_ignores_the_mode():
    emu, drv = make()

    class StubbornBus(TickingBus):

        def write_byte_data(self, addr, reg, value):
            if reg == 15:
                value = 9  # out of range: the emulator ignores it
            return self.bus.write_byte_data(addr, reg, value)

    drv = Md25Driver(Md25I2c(StubbornBus(emu)), clock=lambda: emu.t_s)
    with pytest.raises(Md25Error, match='mode 0'):
        drv.initialise()


# -- encoders -------------------------------------------------------------------------------

@pytest.mark.parametrize('c1, c2', [(0, 0), (1, -1), (-5, 123456), (-1070642, 1070642),
                                    (2**31 - 1, -2**31)])
def test_encoder_counts_signed_big_endian(c1, c2):
    emu, drv = make(max_wheel_rate_counts_s=1e12)
    emu.set_encoders(c1, c2)
    assert drv.read_encoders() == (c1, c2)


def test_encoder_byte_order_matches_the_documented_example():
    emu, drv = make()
    emu.set_encoders(0x00105632, -2)
    raw = emu.i2c_bus().read_i2c_block_data(ADDR, 2, 8)
    assert raw == [0x00, 0x10, 0x56, 0x32, 0xFF, 0xFF, 0xFF, 0xFE]
    drv.resync_encoders()
    assert drv.read_counters() == (1070642, -2)


def test_encoder_counter_wraps_at_32_bits_and_driver_follows():
    emu, drv = make()
    emu.set_encoders(2**31 - 3, -2**31 + 2)
    assert drv.read_encoders() == (2**31 - 3, -2**31 + 2)
    emu.advance(0.005)
    emu.set_encoders(2**31 + 4, -2**31 - 5)  # 7 counts each way across the wrap
    assert drv.read_encoders() == (-2**31 + 4, 2**31 - 5)
    assert drv.stats.data_errors == 0


def test_encoder_latch_is_on_the_high_byte():
    emu, _ = make()
    bus = emu.i2c_bus()
    emu.set_encoders(0x01020304, 0x0A0B0C0D)
    assert bus.read_byte_data(ADDR, 2) == 0x01  # latches encoder 1
    emu.set_encoders(0x11121314, 0x1A1B1C1D)
    # The lower bytes still hold the latched count until reg 2 is read again.
    assert bus.read_i2c_block_data(ADDR, 3, 3) == [0x02, 0x03, 0x04]
    # Encoder 2 was never latched: its low bytes are the power-up zeros.
    assert bus.read_i2c_block_data(ADDR, 7, 3) == [0, 0, 0]
    assert bus.read_i2c_block_data(ADDR, 6, 4) == [0x1A, 0x1B, 0x1C, 0x1D]
    assert bus.read_i2c_block_data(ADDR, 2, 4) == [0x11, 0x12, 0x13, 0x14]


def test_invert_options_flip_encoders_and_volts():
    emu, drv = make(invert_left=True)
    drv.initialise()
    emu.set_encoders(10, 10)
    assert drv.read_encoders() == (-10, 10)
    assert drv.set_voltages(6.0, 6.0) == (-64, 64)
    assert emu.speed_registers == (256 - 64, 64)
    emu2, drv2 = make(invert_right=True)
    drv2.initialise()
    emu2.set_encoders(-2**31, 3)
    assert drv2.read_encoders() == (-2**31, -3)


def test_reset_encoders_zeroes_the_counters_not_the_shaft():
    emu, drv = make()
    emu.set_encoders(100, -100)
    assert drv.read_encoders() == (100, -100)
    drv.reset_encoders()
    assert drv.read_encoders() == (0, 0)
    emu.set_encoders(110, -90)
    assert drv.read_encoders() == (10, 10)


def test_impossible_encoder_jump_is_flagged_and_not_used():
    emu, drv = make(max_wheel_rate_counts_s=2000.0, encoder_jump_margin_counts=10)
    emu.set_encoders(0, 0)
    assert drv.read_encoders() == (0, 0)
    emu.advance(0.005)  # at most 2000 * 0.005 + 10 = 20 counts possible
    emu.set_encoders(15, -19)
    assert drv.read_encoders() == (15, -19)
    emu.advance(0.005)
    emu.set_encoders(15 + 0x01000000, -19)  # a corrupted high byte
    with pytest.raises(Md25DataError, match='encoder 1 jumped 16777216'):
        drv.read_encoders()
    assert drv.stats.data_errors == 1
    emu.set_encoders(30, -19)
    # Compared with the last good reading, not with the rejected one.
    assert drv.read_encoders() == (30, -19)
    emu.set_encoders(30, 100)
    with pytest.raises(Md25DataError, match='encoder 2'):
        drv.read_encoders()


def test_encoder_jump_that_stays_becomes_the_new_baseline_without_an_angle_jump():
    emu, drv = make(max_wheel_rate_counts_s=2000.0, encoder_jump_margin_counts=10,
                    encoder_rebase_after=3)
    emu.set_encoders(100, 50)
    assert drv.read_encoders() == (100, 50)
    # The left counter glitches by 2000 and keeps the offset while both wheels turn on.
    for n in range(1, 4):
        emu.advance(0.005)
        emu.set_encoders(2100 + 5 * n, 50 + 5 * n)
        with pytest.raises(Md25DataError, match='encoder 1 jumped'):
            drv.read_encoders()
    assert drv.stats.encoder_rebases == 0
    emu.advance(0.005)
    emu.set_encoders(2120, 70)
    # The fourth consistent reading is taken, offset onto the last accepted count.
    assert drv.read_encoders() == (100, 70)
    assert drv.stats.encoder_rebases == 1
    assert 'new baseline' in drv.last_rebase_reason
    emu.advance(0.005)
    emu.set_encoders(2130, 80)
    assert drv.read_encoders() == (110, 80)
    assert drv.stats.data_errors == 3


def test_encoder_readings_that_keep_jumping_are_never_rebased():
    emu, drv = make(max_wheel_rate_counts_s=2000.0, encoder_jump_margin_counts=10)
    emu.set_encoders(0, 0)
    assert drv.read_encoders() == (0, 0)
    for n in range(1, 10):
        emu.advance(0.005)
        emu.set_encoders(1000 * n * (-1) ** n, 0)  # garbage, not one consistent jump
        with pytest.raises(Md25DataError):
            drv.read_encoders()
    assert drv.stats.encoder_rebases == 0
    with pytest.raises(ValueError, match='encoder_rebase_after'):
        make(encoder_rebase_after=0)


# -- battery, currents, identity registers -------------------------------------------------

def test_battery_currents_revision_mode_accel_reads():
    emu, drv = make(revision=7)
    emu.battery_v = 12.34
    emu.set_currents(1.26, 2.5)
    assert drv.read_battery_v() == pytest.approx(12.3)
    assert drv.battery_v == pytest.approx(12.3)
    assert drv.read_currents_a() == pytest.approx((1.3, 2.5))
    assert drv.read_power() == pytest.approx((12.3, 1.3, 2.5))
    assert drv.read_revision() == 7
    assert drv.read_mode() == 0
    assert drv.read_accel() == 5


@pytest.mark.parametrize('volts', [0.0, 4.9, 16.1])
def test_implausible_battery_reading_is_flagged_and_not_cached(volts):
    emu, drv = make()
    drv.initialise()
    emu.battery_v = volts
    with pytest.raises(Md25DataError, match='battery'):
        drv.read_battery_v()
    assert drv.battery_v == 12.0
    with pytest.raises(Md25DataError):
        drv.read_power()
    assert drv.stats.data_errors == 2


def test_brownout_resets_the_board_and_the_driver_forgets_its_state():
    emu, drv = make()
    drv.initialise()
    emu.inject_brownout(4.0)
    assert emu.mode == 0 and emu.regulation_enabled and emu.power_cycles == 1
    with pytest.raises(Md25DataError, match='4.0 V'):
        drv.read_battery_v()
    assert drv.mode is None and drv.accel is None and drv.speed_registers is None
    emu.battery_v = 12.0
    assert drv.initialise()['mode'] == 1


# -- speeds and voltages --------------------------------------------------------------------

def test_set_voltages_rounds_clamps_and_uses_cached_battery():
    emu, drv = make()
    drv.initialise()  # caches 12.0 V
    # 6 V / 12 V * 127 = 63.5: Python's round goes to the even 64.
    assert drv.set_voltages(6.0, -6.0) == (64, -64)
    assert emu.speed_registers == (64, 256 - 64)
    assert drv.set_voltages(100.0, -100.0) == (127, -128)
    assert emu.motor_targets() == (127.0, -128.0)
    assert drv.set_voltages(0.02, -0.02) == (0, 0)
    assert drv.set_voltages(3.0, 3.0, battery_v=6.0) == (64, 64)


def test_set_voltages_reads_battery_when_none_is_cached():
    emu, drv = make()
    drv.set_mode(1)
    emu.battery_v = 10.0
    assert drv.set_voltages(5.0, 10.0) == (64, 127)
    assert drv.battery_v == 10.0


def test_set_voltages_rejects_bad_input_and_turn_modes():
    emu, drv = make()
    drv.initialise()
    with pytest.raises(ValueError, match='left_v'):
        drv.set_voltages(float('nan'), 0.0)
    with pytest.raises(ValueError, match='battery_v'):
        drv.set_voltages(1.0, 0.0, battery_v=0.0)
    drv.set_mode(3)
    with pytest.raises(Md25Error, match='mode 3'):
        drv.set_voltages(1.0, 1.0)


def test_mode_0_speed_encoding_uses_128_as_stop():
    emu, drv = make()
    assert drv.read_mode() == 0
    assert drv.write_speeds(0, -128) == (128, 0)
    assert emu.motor_targets() == (0.0, -128.0)
    drv.write_speeds(127, 1)
    assert emu.speed_registers == (255, 129)
    assert drv.read_speed_registers() == (255, 129)
    drv.stop()
    assert emu.speed_registers == (128, 128)


def test_write_speeds_validates_range():
    _, drv = make()
    drv.set_mode(1)
    with pytest.raises(ValueError, match='-128..127'):
        drv.write_speeds(128, 0)
    with pytest.raises(ValueError):
        drv.write_speeds(1.5, 0)


def test_block_speed_write_sets_both_registers_in_one_transaction():
    emu, drv = make(block_speed_write=True)
    drv.set_mode(1)
    before = emu.transactions
    drv.write_speeds(-3, 7)
    assert emu.transactions == before + 1
    assert emu.speed_registers == (253, 7)


@pytest.mark.parametrize('mode, r1, r2, expected', [
    (0, 128, 128, (0, 0)), (0, 255, 0, (127, -128)), (1, 0x7F, 0x80, (127, -128)),
    (2, 128 + 50, 128 + 20, (30, 70)), (2, 128 - 50, 128 + 20, (-30, -70)),
    (3, 50, 256 - 20, (70, 30)), (3, 120, 20, (87, 127)), (3, 256 - 120, 20, (-88, -128)),
])
def test_emulator_modes_and_turn_mix(mode, r1, r2, expected):
    emu, _ = make()
    bus = emu.i2c_bus()
    bus.write_byte_data(ADDR, 15, mode)
    bus.write_i2c_block_data(ADDR, 0, [r1, r2])
    assert emu.motor_targets() == expected


def test_ramp_moves_accel_units_every_25_ms():
    emu, drv = make()
    drv.initialise(accel=10)
    drv.write_speeds(127, -40)
    emu.advance(0.024)
    assert emu.motor_outputs() == (0.0, 0.0)
    emu.advance(0.001)
    assert emu.motor_outputs() == (10.0, -10.0)
    emu.advance(0.100)
    assert emu.motor_outputs() == (50.0, -40.0)
    emu.advance(0.200)  # 13 ticks in total reach 127
    assert emu.motor_outputs() == (127.0, -40.0)
    v1, v2 = emu.motor_volts()
    assert v1 == pytest.approx(12.0) and v2 == pytest.approx(-40 / 127 * 12.0)


# -- commands ---------------------------------------------------------------------------------

def test_regulation_commands():
    emu, drv = make()
    drv.set_regulation(False)
    assert not emu.regulation_enabled and drv.regulation_enabled is False
    drv.set_regulation(True)
    assert emu.regulation_enabled and drv.regulation_enabled


def test_timeout_stops_motors_after_2_s_without_traffic():
    emu, drv = make()
    drv.initialise()
    drv.write_speeds(50, 50)
    emu.advance(1.9)
    drv.read_battery_v()  # any traffic re-arms it
    emu.advance(1.9)
    assert emu.motor_outputs() == (50.0, 50.0)
    emu.advance(0.2)
    assert emu.timed_out and emu.motor_targets() == (0.0, 0.0)
    emu.advance(0.3)
    assert emu.motor_outputs() == (0.0, 0.0)
    assert emu.speed_registers == (50, 50)
    drv.write_speeds(20, 20)
    assert emu.motor_targets() == (20.0, 20.0)


def test_timeout_off_keeps_motors_running():
    emu, drv = make()
    drv.initialise()
    drv.set_timeout(False)
    drv.write_speeds(50, 50)
    emu.advance(5.0)
    assert not emu.timed_out and emu.motor_outputs() == (50.0, 50.0)
    drv.set_timeout(True)
    emu.advance(2.5)
    assert emu.timed_out


def test_revision_1_firmware_ignores_timeout_commands():
    emu, _ = make(revision=1)
    emu.i2c_bus().write_byte_data(ADDR, 16, 0x32)
    assert emu.timeout_enabled and emu.ignored_writes == 1


def test_change_address_spaced_sequence():
    emu, _ = make()
    sleeps = []

    def sleep(dt_s):
        sleeps.append(dt_s)
        emu.advance(dt_s)

    drv = Md25Driver(Md25I2c(emu.i2c_bus()), clock=lambda: emu.t_s, sleep=sleep)
    drv.change_address(0x5A)
    assert emu.address == 0x5A and drv.transport.address == 0x5A
    assert min(sleeps) >= 0.005 and len(sleeps) == 4
    assert drv.read_mode() == 0
    with pytest.raises(Md25BusError) as info:
        Md25Driver(Md25I2c(emu.i2c_bus(), ADDR), retries=0).read_mode()
    assert info.value.__cause__.errno == errno.ENXIO


def test_change_address_without_spacing_is_not_confirmed():
    emu, drv = make(sleep=lambda dt_s: None)
    with pytest.raises(Md25Error, match='not confirmed'):
        drv.change_address(0x5C)
    assert emu.address == ADDR and drv.transport.address == ADDR
    assert emu.address_change_aborts == 1
    assert drv.read_revision() == 4


def test_change_address_rejects_8_bit_form():
    _, drv = make()
    with pytest.raises(ValueError, match='7-bit address 0x5a'):
        drv.change_address(0xB4)


def test_address_sequence_interrupted_by_another_write_aborts():
    emu, _ = make()
    bus = emu.i2c_bus()
    bus.write_byte_data(ADDR, 16, 0xA0)
    emu.advance(0.01)
    bus.write_byte_data(ADDR, 16, 0xAA)
    emu.advance(0.01)
    bus.write_byte_data(ADDR, 0, 0x80)
    emu.advance(0.01)
    bus.write_byte_data(ADDR, 16, 0xA5)
    emu.advance(0.01)
    bus.write_byte_data(ADDR, 16, 0xB2)
    assert emu.address == ADDR and emu.address_change_aborts == 1


# -- faults -----------------------------------------------------------------------------------

def test_nack_burst_within_retries_is_absorbed_and_counted():
    emu, drv = make(retries=3)
    emu.inject_nack(3)
    assert drv.read_revision() == 4
    assert drv.stats.retries == 3 and drv.stats.io_errors == 3 and drv.stats.bus_errors == 0


def test_nack_burst_beyond_retries_raises_bus_error():
    emu, drv = make(retries=2)
    emu.set_encoders(5, 5)
    emu.inject_nack(3)
    with pytest.raises(Md25BusError, match='read encoders.*3 attempt') as info:
        drv.read_encoders()
    assert info.value.attempts == 3 and info.value.operation == 'read encoders'
    assert info.value.__cause__.errno == errno.EREMOTEIO
    assert drv.stats.bus_errors == 1
    assert drv.read_encoders() == (5, 5)


def test_failed_write_leaves_state_unknown():
    emu, drv = make(retries=1)
    drv.initialise()
    emu.inject_nack(2)
    with pytest.raises(Md25BusError):
        drv.set_accel(3)
    assert drv.accel is None and emu.accel == 10
    # Speeds go as two writes: the first lands, the second is NACKed on every attempt.
    bus = emu.i2c_bus()
    real_write = bus.write_byte_data

    def write(addr, reg, value):
        if reg == 1:
            raise OSError(errno.EREMOTEIO, 'NACK')
        real_write(addr, reg, value)

    bus.write_byte_data = write
    drv.transport.bus = bus
    with pytest.raises(Md25BusError):
        drv.write_speeds(9, 9)
    assert drv.speed_registers is None and emu.speed_registers == (9, 0)


def test_stuck_bus_times_out_then_recovers():
    emu, drv = make(retries=1)
    emu.set_stuck(True)
    with pytest.raises(Md25BusError) as info:
        drv.read_battery_v()
    assert info.value.__cause__.errno == errno.ETIMEDOUT
    emu.set_stuck(False)
    assert drv.read_battery_v() == 12.0


def test_wrong_address_is_a_bus_error_naming_the_address():
    emu = Md25Emulator(address=0x59)
    drv = Md25Driver(Md25I2c(emu.i2c_bus(), 0x58), retries=0)
    with pytest.raises(Md25BusError, match='0x58'):
        drv.read_revision()


def test_opening_a_missing_bus_names_it():
    with pytest.raises(Md25OpenError, match='/dev/i2c-97'):
        Md25Driver.open_i2c(97)
    with pytest.raises(Md25OpenError, match='/dev/i2c-98'):
        Md25Driver.open_i2c('/dev/i2c-98')
    with pytest.raises(Md25OpenError, match='/dev/ttyMD25missing'):
        Md25Driver.open_serial('/dev/ttyMD25missing')
    with pytest.raises(ValueError, match='bus number'):
        Md25Driver.open_i2c(1.5)


def test_argument_validation():
    emu, drv = make()
    with pytest.raises(ValueError, match='1..10'):
        drv.set_accel(11)
    with pytest.raises(ValueError, match='0..3'):
        drv.set_mode(4)
    with pytest.raises(ValueError, match='8-bit form'):
        Md25I2c(emu.i2c_bus(), address=0xB0)
    with pytest.raises(ValueError, match='retries'):
        Md25Driver(Md25I2c(emu.i2c_bus()), retries=-1)
    with pytest.raises(ValueError, match='1..10'):
        drv.initialise(accel=0)


def test_emulator_ignores_invalid_and_read_only_writes():
    emu, _ = make()
    bus = emu.i2c_bus()
    bus.write_byte_data(ADDR, 15, 4)
    bus.write_byte_data(ADDR, 14, 0)
    bus.write_byte_data(ADDR, 10, 99)
    assert (emu.mode, emu.accel, bus.read_byte_data(ADDR, 10)) == (0, 5, 120)
    assert emu.ignored_writes == 3
    assert bus.read_i2c_block_data(ADDR, 13, 6) == [4, 5, 0, 0, 0, 0]
    with pytest.raises(ValueError, match='0..32'):
        bus.read_i2c_block_data(ADDR, 0, 33)


def test_emulator_pointer_reads_and_validation():
    emu, _ = make()
    bus = emu.i2c_bus()
    bus.write_byte(ADDR, 13)
    assert bus.read_byte(ADDR) == 4
    assert bus.read_byte(ADDR) == 5
    with pytest.raises(ValueError, match='0x58..0x5F'):
        Md25Emulator(address=0xB0)
    with pytest.raises(ValueError, match='integer'):
        emu.set_encoders(1.5, 0)
    bus.close()
    with pytest.raises(OSError):
        bus.read_byte(ADDR)
