"""The MD25 driver against board resets, brown-outs, deadlines and line budgets."""

import pytest

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.md25.driver import Md25BusError
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.driver import Md25Serial
from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.devices.md25.registers import NUM_REGISTERS

ADDR = 0x58


def make(revision=4, **kwargs):
    """Return (emulator, driver) on the emulator's I2C front end, initialised."""
    emu = Md25Emulator(revision=revision, address=ADDR)
    kwargs.setdefault('clock', lambda: emu.t_s)
    kwargs.setdefault('sleep', emu.advance)
    drv = Md25Driver(Md25I2c(emu.i2c_bus(), address=ADDR), **kwargs)
    drv.initialise(accel=10)
    return emu, drv


class RecordingBus:
    """Pass-through smbus2-like bus that records every call."""

    def __init__(self, bus):
        self.bus = bus
        self.calls = []

    def __getattr__(self, name):
        method = getattr(self.bus, name)

        def call(*args):
            self.calls.append((name,) + args[1:])
            return method(*args)
        return call


def test_power_cycle_restores_every_power_on_value():
    emu, drv = make()
    drv.set_timeout(False)
    drv.set_voltages(3.0, -3.0)
    emu.set_encoders(500, -500)
    emu.power_cycle()
    assert (emu.mode, emu.accel, emu.regulation_enabled, emu.timeout_enabled) == (
        0, 5, True, True)
    assert emu.speed_registers == (128, 128)
    assert emu.counters() == (0, 0)
    assert emu.motor_targets() == (0.0, 0.0)


def test_one_burst_reads_encoders_mode_and_acceleration():
    emu = Md25Emulator(address=ADDR)
    bus = RecordingBus(emu.i2c_bus())
    drv = Md25Driver(Md25I2c(bus, address=ADDR), clock=lambda: emu.t_s)
    drv.initialise(accel=10)
    emu.set_encoders(1234, -77)
    bus.calls.clear()
    assert drv.read_encoders() == (1234, -77)
    assert bus.calls == [('read_i2c_block_data', 0, NUM_REGISTERS)]
    assert drv.board_state['mode'] == 1 and drv.board_state['accel'] == 10


def test_reset_at_full_battery_is_detected_and_the_next_write_reinitialises():
    emu, drv = make()
    emu.power_cycle()
    drv.read_encoders()
    assert drv.stats.resets_detected == 1
    assert drv.set_voltages(0.0, 0.0) == (0, 0)
    # The board is back in signed mode with regulation off: 0 is a stop, not full reverse.
    assert (emu.mode, emu.accel, emu.regulation_enabled) == (1, 10, False)
    assert emu.motor_targets() == (0.0, 0.0)
    assert drv.stats.reinitialisations == 1
    assert drv.set_voltages(1.0, -1.0) == (11, -11)
    assert emu.motor_targets() == (11.0, -11.0)
    assert 'mode 0' in drv.last_reset_reason


def test_changed_acceleration_alone_is_a_reset_too():
    emu, drv = make()
    emu.i2c_write(ADDR, 14, [3])
    drv.read_encoders()
    drv.set_voltages(0.5, 0.5)
    assert emu.accel == 10 and drv.stats.reinitialisations == 1


@pytest.mark.parametrize('mode', [0, 1, 2, 3])
def test_a_stop_is_a_stop_in_every_mode(mode):
    emu, drv = make()
    drv.set_voltages(6.0, -6.0)
    # The board changed mode behind the driver's back (a reset, another master).
    emu.i2c_write(ADDR, 15, [mode])
    drv.stop()
    assert emu.motor_targets() == (0.0, 0.0)


def test_brownout_reruns_the_whole_initialisation():
    emu, drv = make()
    drv.set_voltages(2.0, 2.0)
    emu.inject_brownout(4.0)
    emu.battery_v = 12.0
    drv.read_power()
    drv.read_encoders()
    drv.set_voltages(0.0, 0.0)
    assert (emu.mode, emu.accel, emu.regulation_enabled) == (1, 10, False)
    assert emu.motor_targets() == (0.0, 0.0)
    assert drv.stats.reinitialisations == 1


class SlowClockBus(RecordingBus):
    """Every bus call costs `cost_s` of the fake clock."""

    def __init__(self, bus, clock, cost_s):
        super().__init__(bus)
        self.clock = clock
        self.cost_s = cost_s

    def __getattr__(self, name):
        inner = super().__getattr__(name)

        def call(*args):
            self.clock[0] += self.cost_s
            return inner(*args)
        return call


def test_retries_stop_at_the_cycle_deadline():
    emu = Md25Emulator(address=ADDR)
    now = [0.0]
    bus = SlowClockBus(emu.i2c_bus(), now, 0.0015)
    drv = Md25Driver(Md25I2c(bus, address=ADDR), retries=10, clock=lambda: now[0],
                     cycle_deadline_s=0.004)
    drv.initialise(accel=10)
    emu.inject_nack(100)
    drv.begin_cycle()
    bus.calls.clear()
    with pytest.raises(Md25BusError, match='deadline'):
        drv.read_encoders()
    # 1.5 ms per attempt inside a 4 ms deadline: two attempts, never eleven.
    assert len(bus.calls) == 2
    assert drv.stats.deadline_misses == 1
    drv.end_cycle()
    emu.inject_nack(0)
    drv.read_encoders()


def test_serial_line_budget_refuses_an_impossible_rate_with_the_numbers():
    host, _ = serial_pipe_pair('md25')
    host.baudrate = 38400
    host.stopbits = 2
    with pytest.raises(ValueError, match=r'200 Hz.*38400 baud.*at most 15\d Hz'):
        Md25Driver(Md25Serial(host), cycle_rate_hz=200.0)
    Md25Driver(Md25Serial(host), cycle_rate_hz=100.0)
    host.baudrate = 9600
    with pytest.raises(ValueError, match='9600 baud'):
        Md25Driver(Md25Serial(host), cycle_rate_hz=100.0)


def test_i2c_budget_at_200_hz_fits_and_is_reported():
    emu = Md25Emulator(address=ADDR)
    drv = Md25Driver(Md25I2c(emu.i2c_bus(), address=ADDR), cycle_rate_hz=200.0)
    budget = drv.line_budget(200.0)
    assert 0.3 < budget['utilisation'] < 0.7
    assert budget['bits_per_cycle'] > 17 * 9


def test_old_revision_timeout_is_reported_as_unverifiable():
    emu, drv = make(revision=1)
    assert drv.timeout_enabled is None
    assert 'revision 1' in drv.hardware_timeout_report()
    emu, drv = make(revision=4)
    assert drv.hardware_timeout_report() == 'on (2 s)'


def test_serial_at_the_wrong_baud_rate_reads_garbage_and_fails():
    emu = Md25Emulator()
    device_end, host_end = serial_pipe_pair('md25')
    device_end.baudrate = 38400
    host_end.baudrate = 9600
    host_end.timeout = 0.05
    emu.serial_frontend().attach(device_end)
    drv = Md25Driver(Md25Serial(host_end), retries=1)
    with pytest.raises(Md25BusError):
        drv.read_revision()
    host_end.baudrate = 38400
    assert drv.read_revision() == 4


def test_i2c_clock_above_100_khz_gives_garbage_and_start_up_fails():
    emu = Md25Emulator(address=ADDR)
    drv = Md25Driver(Md25I2c(emu.i2c_bus(clock_hz=400_000), address=ADDR),
                     clock=lambda: emu.t_s)
    with pytest.raises(Md25Error):
        drv.initialise(accel=10)
    assert emu.mode == 0
    with pytest.raises(ValueError, match='100000 Hz'):
        Md25I2c(emu.i2c_bus(), address=ADDR, clock_hz=400_000)
