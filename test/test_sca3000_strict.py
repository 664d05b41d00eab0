"""The SCA3000 driver against the strict emulator: unlock, clock, start-up and at-rest checks."""

import pytest

from twowheel_ros.devices.sca3000 import driver as sca3000
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator

UNLOCK_ADDR = sca3000.write_address(sca3000.REG_UNLOCK)


def _driver(emulator, **kwargs):
    kwargs.setdefault('sleep', lambda s: None)
    return Sca3000Driver(emulator.spi_device(), variant=kwargs.pop('variant', 'd01'), **kwargs)


def test_strict_emulator_aborts_an_unlock_interleaved_with_another_frame():
    emulator = Sca3000Emulator()
    spi = emulator.spi_device()
    spi.xfer2([UNLOCK_ADDR, 0x00])
    spi.xfer2([UNLOCK_ADDR, 0x50])
    spi.xfer2([sca3000.read_address(sca3000.REG_STATUS), 0])
    spi.xfer2([UNLOCK_ADDR, 0xA0])
    assert not emulator.unlocked
    lenient = Sca3000Emulator(strict=False)
    spi = lenient.spi_device()
    for value in (0x00, 0x50):
        spi.xfer2([UNLOCK_ADDR, value])
    spi.xfer2([sca3000.read_address(sca3000.REG_STATUS), 0])
    spi.xfer2([UNLOCK_ADDR, 0xA0])
    assert lenient.unlocked


def test_unlock_is_three_frames_back_to_back_as_the_kernel_sends_it():
    emulator = Sca3000Emulator()
    driver = _driver(emulator)
    driver.initialise()
    emulator.reset()
    driver.revid = emulator.revid
    first = emulator.frame_count
    driver.unlock()
    frames = list(emulator.frames)[-(emulator.frame_count - first):]
    assert frames[:3] == [(UNLOCK_ADDR, 0x00), (UNLOCK_ADDR, 0x50), (UNLOCK_ADDR, 0xA0)]
    assert emulator.unlocked


def test_unlock_check_reads_can_be_turned_off():
    emulator = Sca3000Emulator()
    driver = _driver(emulator, unlock_check=False, check_revid=False)
    driver.initialise()
    emulator.reset()
    first = emulator.frame_count
    driver.unlock()
    assert emulator.frame_count - first == 3


def test_startup_delay_comes_before_the_first_frame():
    emulator = Sca3000Emulator()
    waits = []

    def sleep(seconds):
        waits.append((seconds, emulator.frame_count))
    _driver(emulator, sleep=sleep).initialise()
    assert waits == [(sca3000.DEFAULT_STARTUP_DELAY_S, 0)]
    assert sca3000.DEFAULT_STARTUP_DELAY_S >= 0.02


def test_safe_defaults_per_axis_reads_and_revision_check():
    emulator = Sca3000Emulator()
    driver = _driver(emulator)
    assert not driver.burst_read and driver.check_revid and driver.unlock_check


def test_at_rest_check_names_the_variant_that_fits():
    emulator = Sca3000Emulator('d01')
    emulator.set_sample(0, 0, 1333)
    with pytest.raises(sca3000.Sca3000AtRestError, match=r'8\.3\d g.*D01'):
        _driver(emulator, variant='e05').initialise()
    emulator.set_sample(0, 30, 1330)
    _driver(emulator, variant='d01').initialise()


def test_at_rest_check_without_a_fitting_variant_says_so():
    emulator = Sca3000Emulator('d01')
    emulator.set_sample(0, 0, 2666)
    with pytest.raises(sca3000.Sca3000AtRestError, match='2.00 g.*no variant'):
        _driver(emulator).initialise()
    _driver(emulator, at_rest_tolerance_g=0.0).initialise()


def test_spi_clock_above_the_part_limit_is_refused():
    emulator = Sca3000Emulator()
    with pytest.raises(ValueError, match='MHz'):
        _driver(emulator, max_speed_hz=sca3000.SPI_MAX_HZ + 1)
    _driver(emulator, max_speed_hz=sca3000.SPI_MAX_HZ).initialise()


def test_strict_emulator_gives_garbage_above_the_clock_limit():
    emulator = Sca3000Emulator()
    spi = emulator.spi_device()
    spi.max_speed_hz = sca3000.SPI_MAX_HZ * 2
    replies = {tuple(spi.xfer2([sca3000.read_address(sca3000.REG_REVID), 0]))
               for _ in range(4)}
    assert (0, emulator.revid) not in replies
