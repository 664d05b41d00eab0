"""Md25Io (the MD25 side of the graph) through a board reset, on the strict emulator."""

import pytest

from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros.device_io.md25_io import check_counts_per_rev
from twowheel_ros.ros.device_io.md25_io import make_connect
from twowheel_ros.ros.device_io.md25_io import MD25_IO_PARAMS
from twowheel_ros.ros.device_io.md25_io import Md25Io
from twowheel_ros.ros.infra import conversions


def _io(node, revision=4):
    emulator = Md25Emulator(revision=revision)
    values = {spec.name: spec.default for spec in MD25_IO_PARAMS}
    # As the node does: 0 means the vehicle file's resolution.
    values['counts_per_rev'] = check_counts_per_rev(0, default_vehicle_params())
    values.update(transport='emulator', rate=200.0)
    io = Md25Io(node, make_connect(values, emulator), values, 'test', lambda: emulator.t_s)
    io.start(0.0)
    assert io.connected
    return emulator, io, node


def _values(status):
    return {item.key: item.value for item in status.values}


def test_a_reset_at_full_battery_is_reported_and_zero_volts_stays_a_stop(fake_node):
    emulator, io, node = _io(fake_node)
    io.cycle(None, 0.0)
    emulator.power_cycle()
    for k in range(1, 4):
        emulator.advance(0.005)
        io.cycle(None, 0.005 * k)
        # 0 V (no command yet) after the reset: no byte the board reads as reverse.
        assert emulator.motor_targets() == (0.0, 0.0)
    assert (emulator.mode, emulator.regulation_enabled) == (1, False)
    status = io.diagnostic(0.02)
    assert status.level == conversions.DIAG_WARN
    assert 'reset detected' in status.message and 'mode 0' in status.message
    assert _values(status)['bus_reinitialisations'] == '1'
    assert any('reset detected' in line for line in node.logger.lines)


def test_safe_stop_after_an_unnoticed_reset_is_still_a_stop(fake_node):
    emulator, io, node = _io(fake_node)
    io.cycle(None, 0.0)
    emulator.i2c_write(0x58, 0, [100, 100])
    emulator.power_cycle()
    emulator.i2c_write(0x58, 0, [100, 100])  # mode 0: both motors at -28 until stopped
    io.shutdown()
    assert emulator.motor_targets() == (0.0, 0.0)


def test_old_revision_diagnostics_do_not_claim_the_hardware_timeout(fake_node):
    emulator, io, node = _io(fake_node, revision=1)
    status = io.diagnostic(0.0)
    assert _values(status)['hardware_timeout'].startswith('unverifiable')


def test_a_rate_the_line_cannot_carry_is_refused_at_configuration():
    values = {spec.name: spec.default for spec in MD25_IO_PARAMS}
    # As the node does: 0 means the vehicle file's resolution.
    values['counts_per_rev'] = check_counts_per_rev(0, default_vehicle_params())
    values.update(transport='serial', rate=200.0, serial_port='/dev/ttyUSB0',
                  serial_baud=38400)
    with pytest.raises(ValueError, match=r'200 Hz.*at most 158 Hz'):
        make_connect(values)
    values.update(transport='i2c', i2c_bus='/dev/i2c-1', i2c_address=0x58, rate=500.0)
    with pytest.raises(ValueError, match=r'/dev/i2c-1.*at most 414 Hz'):
        make_connect(values)
    values.update(rate=200.0)
    make_connect(values)


def test_a_nack_burst_counts_failed_cycles_not_operations_and_the_board_holds(fake_node):
    emulator, io, _ = _io(fake_node)
    io.on_wheel_cmd(conversions.wheel_cmd_msg(3.0, 3.0))
    io.cycle(None, 0.0)
    held = io.applied_volts
    assert held[0] > 2.0
    # Four cycles whose read and write both fail (4 attempts each): 4 failed cycles,
    # below error_limit 5, where counting the operations made 8 and a safe stop.
    emulator.inject_nack(32)
    for k in range(1, 5):
        emulator.advance(0.005)
        io.cycle(None, 0.005 * k)
        assert io.consecutive_errors == k and not io.faulted
        # The NACKed writes never reached the board: it still drives the last speeds.
        assert io.applied_volts == held and emulator.motor_targets()[0] > 2.0
    emulator.advance(0.005)
    io.on_wheel_cmd(conversions.wheel_cmd_msg(3.0, 3.0))
    io.cycle(None, 0.025)
    assert io.consecutive_errors == 0 and not io.faulted


def test_a_command_that_answers_an_old_sample_is_refused_however_late_it_arrives(fake_node):
    emulator, io, node = _io(fake_node)
    emulator.advance(1.0)
    timeout_s = io.settings['command_timeout']
    fresh = conversions.stamp_from_ns(round((1.0 - 0.5 * timeout_s) * 1e9))
    io.on_wheel_cmd(conversions.wheel_cmd_msg(2.0, 2.0, fresh))
    assert io.command_volts(1.0) == (2.0, 2.0)
    # A controller frozen after computing this one sends it when it wakes.
    stale = conversions.stamp_from_ns(round((1.0 - 1.5 * timeout_s) * 1e9))
    io.on_wheel_cmd(conversions.wheel_cmd_msg(3.0, -3.0, stale))
    assert io.stale_commands == 1
    assert io.command_volts(1.0) == (2.0, 2.0)
    emulator.advance(timeout_s)
    assert io.command_volts(1.0 + timeout_s + 0.01) == (0.0, 0.0)
    assert any('answers the sample of t=0.625 s' in line for line in node.logger.lines)
    assert _values(io.diagnostic(1.3))['stale_commands'] == '1'
