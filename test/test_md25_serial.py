"""Tests of the MD25 driver's serial transport against the emulator, over a pty and a pipe."""

import pytest
import serial

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.md25.driver import Md25BusError
from twowheel_ros.devices.md25.driver import Md25DataError
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25Serial
from twowheel_ros.devices.md25.driver import Md25UnsupportedError
from twowheel_ros.devices.md25.emulator import Md25Emulator

# Reply timeout: only the short-reply fault tests wait for it; long enough for a loaded machine.
TIMEOUT_S = 0.2


def sync(drv):
    """Round-trip one query: the line is ordered, so earlier writes have been handled."""
    drv.read_revision()


@pytest.fixture(params=['pty', 'pipe'])
def rig(request):
    """Yield (emulator, driver) over a real pty with pyserial, or over a serial_pipe."""
    emu = Md25Emulator(revision=4)
    frontend = emu.serial_frontend()
    if request.param == 'pty':
        link = frontend.open_pty()
        drv = Md25Driver.open_serial(link.device, baudrate=38400, timeout_s=TIMEOUT_S,
                                     clock=lambda: emu.t_s)
        assert isinstance(drv.transport.port, serial.Serial)
        yield emu, drv
        drv.close()
        link.close()
        assert link.error is None
    else:
        device_end, host_end = serial_pipe_pair('md25')
        host_end.timeout = TIMEOUT_S
        host_end.baudrate = 38400
        frontend.attach(device_end)
        yield emu, Md25Driver(Md25Serial(host_end), clock=lambda: emu.t_s)


def test_serial_initialise_and_state(rig):
    emu, drv = rig
    info = drv.initialise(accel=8)
    assert info == {'revision': 4, 'mode': 1, 'accel': 8, 'battery_v': 12.0,
                    'timeout_enabled': True}
    assert (emu.mode, emu.accel, emu.regulation_enabled, emu.timeout_enabled) == (1, 8,
                                                                                  False, True)
    assert emu.speed_registers == (0, 0)


@pytest.mark.parametrize('c1, c2', [(-1, 1070642), (2**31 - 1, -2**31)])
def test_serial_encoders_signed(rig, c1, c2):
    emu, drv = rig
    drv.max_wheel_rate_counts_s = 1e12
    emu.set_encoders(c1, c2)
    assert drv.read_encoders() == (c1, c2)
    drv.reset_encoders()
    assert drv.read_encoders() == (0, 0)


def test_serial_reads_and_writes(rig):
    emu, drv = rig
    drv.initialise()
    emu.battery_v = 11.1
    emu.set_currents(0.5, 1.7)
    assert drv.read_power() == pytest.approx((11.1, 0.5, 1.7))
    assert drv.read_currents_a() == pytest.approx((0.5, 1.7))
    assert drv.read_battery_v() == pytest.approx(11.1)
    assert drv.set_voltages(-11.1, 5.55) == (-127, 64)
    sync(drv)
    assert emu.speed_registers == (256 - 127, 64)
    assert drv.read_speed_registers() == (256 - 127, 64)
    drv.set_regulation(True)
    sync(drv)
    assert emu.regulation_enabled
    drv.set_timeout(False)
    sync(drv)
    assert not emu.timeout_enabled
    drv.set_mode(2)
    assert drv.read_mode() == 2
    drv.set_accel(3)
    assert drv.read_accel() == 3


def test_serial_short_reply_is_retried(rig):
    emu, drv = rig
    emu.inject_serial_garble(2, 'drop')
    assert drv.read_revision() == 4
    assert drv.stats.retries == 2 and drv.stats.bus_errors == 0


def test_serial_stray_bytes_are_retried(rig):
    emu, drv = rig
    emu.set_encoders(7, -7)
    emu.inject_serial_garble(1, 'extra')
    assert drv.read_encoders() == (7, -7)
    assert drv.stats.retries == 1


def test_serial_persistent_garbling_raises_bus_error(rig):
    emu, drv = rig
    drv.retries = 1
    emu.inject_serial_garble(2, 'drop')
    with pytest.raises(Md25BusError, match='short reply.*0x26'):
        drv.read_battery_v()
    assert drv.stats.bus_errors == 1
    assert drv.read_battery_v() == 12.0


def test_serial_flipped_bit_is_caught_by_plausibility(rig):
    emu, drv = rig
    emu.inject_serial_garble(1, 'flip')  # 120 -> 248: 24.8 V
    with pytest.raises(Md25DataError, match='24.8 V'):
        drv.read_battery_v()
    emu.set_encoders(100, 100)
    assert drv.read_encoders() == (100, 100)
    emu.advance(0.005)
    emu.inject_serial_garble(1, 'flip')
    with pytest.raises(Md25DataError, match='encoder 1'):
        drv.read_encoders()
    emu.inject_serial_garble(1, 'flip')  # mode 0 -> 128
    with pytest.raises(Md25DataError, match='mode'):
        drv.read_mode()


def test_serial_cannot_change_the_i2c_address(rig):
    _, drv = rig
    with pytest.raises(Md25UnsupportedError, match='only be changed over I2C'):
        drv.change_address(0x5A)


def test_serial_frontend_parser_handles_chunks_junk_and_zero_data():
    emu = Md25Emulator()
    frontend = emu.serial_frontend()
    assert frontend.feed(b'\x55\x00') == b''
    assert frontend.feed(b'\x29') == b'\x04'
    assert frontend.dropped_bytes == 1
    for byte in b'\x00\x34\x01\x00\x31\x00\x00\x32\xff':
        assert frontend.feed(bytes([byte])) == b''
    assert emu.mode == 1 and emu.speed_registers == (0, 255)
    # Unknown command 0x7E is dropped; a repeated sync is allowed.
    assert frontend.feed(b'\x00\x7e\x00\x00\x2b') == b'\x01'
    assert frontend.feed(b'\x00\x2c\x00\x2a') == b'\x78\x00\x00\x05'
    emu.set_encoders(-2, 0x00105632)
    assert frontend.feed(b'\x00\x25') == bytes.fromhex('fffffffe00105632')
    assert frontend.feed(b'\x00\x23\x00\x24') == bytes.fromhex('fffffffe00105632')


def test_pty_link_survives_reopen_and_reports_no_error():
    emu = Md25Emulator()
    with emu.serial_frontend().open_pty() as link:
        for _ in range(2):
            port = serial.Serial(link.device, timeout=TIMEOUT_S)
            port.write(b'\x00\x29')
            assert port.read(1) == b'\x04'
            port.close()
        assert link.running and link.error is None
        assert link.bytes_in == 4 and link.bytes_out == 2
    assert not link.running
