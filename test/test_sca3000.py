"""Tests of the SCA3000 driver against its register emulator (and raw SPI fakes)."""

import math

import pytest

from twowheel_ros.devices.sca3000 import driver as sca3000
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator


def _rig(variant='d01', **driver_kwargs):
    emulator = Sca3000Emulator(variant)
    driver = Sca3000Driver(emulator.spi_device(), variant=variant, **driver_kwargs)
    driver.initialise()
    return emulator, driver


class _ScriptedSpi:
    """An SPI device that answers every data byte with a fixed function of the register."""

    def __init__(self, answer):
        self.answer = answer
        self.mode = None
        self.max_speed_hz = None
        self.frames = []

    def xfer2(self, data):
        self.frames.append(list(data))
        reg = data[0] >> 2
        return [0] + [self.answer(reg - i) for i in range(len(data) - 1)]


def test_address_bytes():
    assert sca3000.read_address(0x09) == 0x24
    assert sca3000.write_address(0x14) == 0x52
    assert sca3000.write_address(0x1E) == 0x7A
    with pytest.raises(ValueError, match='register'):
        sca3000.read_address(0x40)


def test_decode_is_signed_16_shifted_by_3():
    assert sca3000.decode_count(0x00, 0x08) == 1
    assert sca3000.decode_count(0xFF, 0xF8) == -1
    assert sca3000.decode_count(0x7F, 0xF8) == 4095
    assert sca3000.decode_count(0x80, 0x00) == -4096
    # The bottom three bits carry nothing.
    assert sca3000.decode_count(0x29, 0xAF) == sca3000.decode_count(0x29, 0xA8) == 1333
    for count in (-4096, -1333, -1, 0, 1, 7, 1333, 4095):
        assert sca3000.decode_count(*sca3000.encode_count(count)) == count
    with pytest.raises(ValueError):
        sca3000.encode_count(4096)


def test_spi_is_configured_on_construction():
    emulator = Sca3000Emulator()
    spi = emulator.spi_device()
    spi.mode = 3
    Sca3000Driver(spi, spi_mode=0, max_speed_hz=2_000_000)
    assert spi.mode == 0
    assert spi.max_speed_hz == 2_000_000


def test_initialise_puts_an_odd_power_up_state_right_and_keeps_reserved_bits():
    emulator = Sca3000Emulator()
    assert emulator.measurement_mode == 3
    assert emulator.int_status != 0
    driver = Sca3000Driver(emulator.spi_device())
    assert driver.initialise() == emulator.revid
    assert emulator.measurement_mode == sca3000.MODE_MEAS_NORMAL
    # Reserved/protected bits survive; everything else is what the clean set-up wants.
    assert emulator.mode == 0x28
    assert emulator.int_mask == 0x14
    assert emulator.ctrl[sca3000.CTRL_MD_CTRL] == 0xC0
    assert emulator.ctrl[sca3000.CTRL_OUT_CTRL] == 0xE0 | 0x1C | 0x02
    assert emulator.int_status == 0
    assert emulator.functional


def test_unlock_uses_three_separate_frames():
    emulator, _ = _rig()
    unlock_frames = [f for f in emulator.frames if f[0] == sca3000.write_address(0x1E)]
    assert [f[1] for f in unlock_frames[:3]] == [0x00, 0x50, 0xA0]
    assert all(len(f) == 2 for f in unlock_frames)


def test_single_frame_unlock_is_refused_by_the_emulator():
    emulator = Sca3000Emulator()
    spi = emulator.spi_device()
    spi.xfer2([sca3000.write_address(0x1E), 0x00, 0x50, 0xA0])
    assert not emulator.unlocked
    status = spi.xfer2([sca3000.read_address(0x02), 0])[1]
    assert status & sca3000.STATUS_FRAME_ERROR
    assert not status & sca3000.STATUS_LOCK_BIT


def test_indirect_registers_need_the_unlock():
    emulator = Sca3000Emulator()
    spi = emulator.spi_device()
    spi.xfer2([sca3000.write_address(0x18), 0x0B])
    assert spi.xfer2([sca3000.read_address(0x22), 0])[1] == 0x00
    for value in (0x00, 0x50, 0xA0):
        spi.xfer2([sca3000.write_address(0x1E), value])
    assert spi.xfer2([sca3000.read_address(0x22), 0])[1] == emulator.ctrl[0x0B] != 0
    # 0xCC locks it again.
    spi.xfer2([sca3000.write_address(0x1E), 0xCC])
    assert not emulator.unlocked


def test_driver_re_unlocks_when_the_part_locked_again():
    emulator, driver = _rig()
    emulator.unlocked = False
    driver.write_ctrl(sca3000.CTRL_MD_Z_TH, 0x11)
    assert emulator.ctrl[sca3000.CTRL_MD_Z_TH] == 0x11
    assert driver.read_ctrl(sca3000.CTRL_MD_Z_TH) == 0x11


def test_burst_read_is_one_frame_from_z_msb():
    emulator, driver = _rig(burst_read=True)
    emulator.set_sample(-5, 700, 1333)
    before = emulator.frame_count
    assert driver.read_accel_counts() == (-5, 700, 1333)
    frames = list(emulator.frames)[-(emulator.frame_count - before):]
    assert frames[0] == (sca3000.read_address(0x09), 0, 0, 0, 0, 0, 0)
    # Then one verification frame (STATUS, 0x01, REVID), nothing else.
    assert frames[1:] == [(sca3000.read_address(0x02), 0, 0, 0)]


def test_per_axis_read_gives_the_same_sample():
    emulator, driver = _rig(burst_read=False)
    emulator.set_sample(4095, -4096, -1)
    assert driver.read_accel_counts() == (4095, -4096, -1)


@pytest.mark.parametrize('variant,counts_per_g', [('d01', 1333), ('e02', 1000),
                                                  ('e04', 500), ('e05', 160)])
def test_variant_sensitivity(variant, counts_per_g):
    emulator, driver = _rig(variant)
    emulator.set_sample(0, -counts_per_g, counts_per_g)
    fx, fy, fz = driver.read_accel_mps2()
    assert fx == 0.0
    assert fy == pytest.approx(-9.80665)
    assert fz == pytest.approx(9.80665)


def test_samples_saturate_at_the_13_bit_limits():
    emulator, driver = _rig()
    emulator.set_sample(10000, -10000, 12.6)
    assert driver.read_accel_counts() == (4095, -4096, 13)


def test_temperature_d01_and_unsupported_elsewhere():
    emulator, driver = _rig('d01')
    emulator.set_temperature_c(30.0)
    assert driver.read_temperature_c() == pytest.approx(30.0, abs=0.3)
    emulator.set_temperature_c(-10.0)
    assert driver.read_temperature_c() == pytest.approx(-10.0, abs=0.3)
    _, e05 = _rig('e05')
    with pytest.raises(sca3000.Sca3000UnsupportedError, match='E05'):
        e05.read_temperature_c()


def test_temperature_decode_formula():
    # raw = ((MSB & 0x3F) << 3) | ((LSB & 0xE0) >> 5)
    assert sca3000.decode_temperature_raw(0xFF, 0xFF) == 0x1FF
    assert sca3000.decode_temperature_raw(0x1A, 0xA0) == (0x1A << 3) | 5
    assert sca3000.temperature_raw_to_c(214.6) == 0.0


def test_no_part_all_ff_and_all_00():
    for level in (0xFF, 0x00):
        emulator = Sca3000Emulator()
        emulator.set_miso(level)
        driver = Sca3000Driver(emulator.spi_device())
        with pytest.raises(sca3000.Sca3000NotFoundError, match=f'0x{level:02X}'):
            driver.initialise()


def test_wrong_part_by_revision():
    emulator = Sca3000Emulator(revid=0x31)
    driver = Sca3000Driver(emulator.spi_device(), expected_revid_major={1, 2})
    with pytest.raises(sca3000.Sca3000WrongPartError, match='major revision 3'):
        driver.initialise()
    Sca3000Driver(Sca3000Emulator(revid=0x21).spi_device(),
                  expected_revid_major={2}).initialise()


def test_wrong_part_that_answers_but_ignores_writes():
    # A device returning 0x5A everywhere: REVID looks alive, the set-up cannot take.
    driver = Sca3000Driver(_ScriptedSpi(lambda reg: 0x5A if reg != 0x02 else 0x20))
    with pytest.raises(sca3000.Sca3000WrongPartError):
        driver.initialise()


def test_device_that_never_unlocks():
    driver = Sca3000Driver(_ScriptedSpi(lambda reg: 0x12 if reg == 0 else 0x00))
    with pytest.raises(sca3000.Sca3000LockError, match='did not unlock'):
        driver.initialise()


def test_out_ctrl_without_protected_bits_is_refused():
    emulator = Sca3000Emulator()
    emulator.ctrl[sca3000.CTRL_OUT_CTRL] = 0x1C
    driver = Sca3000Driver(emulator.spi_device())
    with pytest.raises(sca3000.Sca3000WrongPartError, match='bits 7:5'):
        driver.initialise()


def test_frame_errors_are_retried_and_counted():
    emulator, driver = _rig(retries=3)
    emulator.set_sample(1, 2, 3)
    emulator.inject_frame_errors(1)
    assert driver.read_accel_counts() == (1, 2, 3)
    assert driver.stats['frame_errors'] == 1
    assert driver.stats['retries'] == 1


def test_persistent_frame_errors_raise_after_bounded_retries():
    emulator, driver = _rig(retries=2)
    emulator.inject_frame_errors(1000)
    with pytest.raises(sca3000.Sca3000FrameError, match='2 retries'):
        driver.read_accel_counts()
    assert driver.stats['retries'] == 2


def test_corrupt_write_during_initialise_is_re_sent():
    emulator = Sca3000Emulator()
    driver = Sca3000Driver(emulator.spi_device())
    # Corrupt a frame in the middle of the set-up (an INT_MASK or MODE write).
    frames_before_mode = 50
    count = {'n': 0}
    real = emulator.transfer

    def flaky(data, mode=0, speed_hz=None):
        count['n'] += 1
        if count['n'] == frames_before_mode:
            emulator.inject_frame_errors(1)
        return real(data, mode, speed_hz)

    emulator.transfer = flaky
    driver.initialise()
    assert driver.stats['frame_errors'] == 1
    assert emulator.mode == 0x28
    assert emulator.int_mask == 0x14


def test_checksum_error_raises():
    emulator, driver = _rig()
    emulator.set_checksum_error(True)
    with pytest.raises(sca3000.Sca3000ChecksumError, match='EEPROM'):
        driver.read_accel_counts()
    emulator.set_checksum_error(False)
    driver.read_accel_counts()


def test_miso_lost_after_start_up():
    emulator, driver = _rig()
    emulator.set_miso(0x00)
    with pytest.raises(sca3000.Sca3000BusError, match='REVID now reads 0x00'):
        driver.read_accel_counts()
    emulator.set_miso(0xFF)
    with pytest.raises(sca3000.Sca3000BusError, match='0xFF'):
        driver.read_accel_counts()
    emulator.set_miso(None)
    driver.read_accel_counts()


def test_stuck_values_detected_when_enabled():
    emulator, driver = _rig(stuck_limit=3)
    emulator.set_sample(1, 2, 3)
    emulator.set_stuck(True)
    driver.read_accel_counts()
    emulator.set_sample(4, 5, 6)
    driver.read_accel_counts()
    with pytest.raises(sca3000.Sca3000StuckError, match='3 reads in a row'):
        driver.read_accel_counts()
    emulator.set_stuck(False)
    assert driver.read_accel_counts() == (4, 5, 6)


def test_stuck_emulator_holds_its_sample():
    emulator, driver = _rig()
    emulator.set_sample(7, 8, 9)
    emulator.set_stuck(True)
    emulator.set_sample(0, 0, 0)
    assert driver.read_accel_counts() == (7, 8, 9)


def test_motion_detection_mode_blocks_data():
    emulator, driver = _rig()
    emulator.set_sample(100, 100, 100)
    driver.write_register(sca3000.REG_MODE, 0x28 | 0x03)
    assert driver.read_accel_counts() == (0, 0, 0)


def test_read_before_initialise_is_an_error():
    driver = Sca3000Driver(Sca3000Emulator().spi_device())
    with pytest.raises(sca3000.Sca3000Error, match='initialise'):
        driver.read_accel_counts()


def test_short_reply_and_oserror_become_bus_errors():
    class Short:
        mode = max_speed_hz = 0

        def xfer2(self, data):
            return [0]

    class Broken:
        mode = max_speed_hz = 0

        def xfer2(self, data):
            raise OSError(5, 'Input/output error')

    with pytest.raises(sca3000.Sca3000BusError, match='returned'):
        Sca3000Driver(Short()).initialise()
    with pytest.raises(sca3000.Sca3000BusError, match='transfer failed'):
        Sca3000Driver(Broken()).initialise()


def test_open_missing_device_names_it():
    with pytest.raises(sca3000.Sca3000BusError, match='/dev/spidev9.7'):
        Sca3000Driver.open_spidev(9, 7)
    with pytest.raises(sca3000.Sca3000BusError, match='/dev/spidev9.8'):
        Sca3000Driver.open(9, 8)


def test_bad_options_are_rejected():
    spi = Sca3000Emulator().spi_device()
    with pytest.raises(ValueError, match='variant'):
        Sca3000Driver(spi, variant='e01')
    with pytest.raises(ValueError, match='SPI mode'):
        Sca3000Driver(spi, spi_mode=4)
    with pytest.raises(ValueError, match='retries'):
        Sca3000Driver(spi, retries=-1)
    with pytest.raises(ValueError, match='xfer2'):
        Sca3000Driver(object())
    with pytest.raises(ValueError, match='variant'):
        Sca3000Emulator('x99')


def test_axis_map_to_body_frame():
    emulator, driver = _rig(axis_map=('y', '-x', 'z'))
    emulator.set_sample(1333, 0, 0)
    fx, fy, fz = driver.read_accel_body_mps2()
    assert (fx, fz) == (0.0, 0.0)
    assert fy == pytest.approx(-9.80665)
    # The plain read stays in the sensor frame.
    assert driver.read_accel_mps2()[0] == pytest.approx(9.80665)


def test_axis_map_validation():
    assert sca3000.parse_axis_map(None) == ((0, 1.0), (1, 1.0), (2, 1.0))
    assert sca3000.parse_axis_map(('-x', '-y', 'z')) == ((0, -1.0), (1, -1.0), (2, 1.0))
    with pytest.raises(ValueError, match='reflection'):
        sca3000.parse_axis_map(('x', 'y', '-z'))
    with pytest.raises(ValueError, match='once'):
        sca3000.parse_axis_map(('x', 'x', 'z'))
    with pytest.raises(ValueError, match='not one of'):
        sca3000.parse_axis_map(('x', 'y', 'w'))
    with pytest.raises(ValueError, match='three'):
        sca3000.parse_axis_map('xyz')


def test_one_g_at_rest_reads_plus_z():
    emulator, driver = _rig()
    emulator.set_sample(0, 0, 1333)
    fx, fy, fz = driver.read_accel_mps2()
    assert math.hypot(fx, fy) == 0.0
    assert fz == pytest.approx(9.80665, rel=1e-6)


def test_corrupt_first_revid_frame_is_not_taken_as_the_reference():
    emulator = Sca3000Emulator()
    emulator.inject_frame_errors(1)
    driver = Sca3000Driver(emulator.spi_device())
    assert driver.initialise() == emulator.revid
    assert driver.stats['frame_errors'] == 1


def test_link_that_corrupts_every_frame_fails_start_up():
    emulator = Sca3000Emulator()
    emulator.inject_frame_errors(1000)
    driver = Sca3000Driver(emulator.spi_device(), retries=2)
    with pytest.raises(sca3000.Sca3000FrameError, match='REVID reads kept changing'):
        driver.initialise()


def test_wrong_spi_mode_garbles_every_frame_and_start_up_says_so():
    emulator = Sca3000Emulator(spi_mode=0)
    driver = Sca3000Driver(emulator.spi_device(), spi_mode=3)
    with pytest.raises(sca3000.Sca3000FrameError, match='unreliable'):
        driver.initialise()
