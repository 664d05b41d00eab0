"""The wheel plausibility checks: stuck encoder and motor lead off, alone and in Md25Io."""

from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.devices.md25.wheel_checks import LeadOffCheck
from twowheel_ros.devices.md25.wheel_checks import StuckEncoderCheck
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros.device_io.md25_io import check_counts_per_rev
from twowheel_ros.ros.device_io.md25_io import make_connect
from twowheel_ros.ros.device_io.md25_io import MD25_IO_PARAMS
from twowheel_ros.ros.device_io.md25_io import Md25Io
from twowheel_ros.ros.infra import conversions

PERIOD_S = 0.005


def _run(check, steps, counts_of, volts):
    found = []
    for k in range(steps):
        found += [(k, i) for i in check.update(k * PERIOD_S, counts_of(k), volts)]
    return found


def test_a_driven_wheel_whose_count_holds_while_the_other_turns_is_stuck():
    check = StuckEncoderCheck(min_volts=3.0, window_s=0.2)
    found = _run(check, 100, lambda k: (500, 3 * k), (6.0, 6.0))
    # Stuck once 0.2 s (40 periods) of driving passed with the count held: reported once.
    assert found == [(40, 0)]
    assert check.stuck == [True, False] and check.events == 1


def test_no_stuck_encoder_below_breakaway_or_when_both_wheels_rest():
    check = StuckEncoderCheck(min_volts=3.0, window_s=0.2)
    assert _run(check, 200, lambda k: (500, 3 * k), (2.0, 2.0)) == []
    check = StuckEncoderCheck(min_volts=3.0, window_s=0.2)
    assert _run(check, 200, lambda k: (500, 700), (6.0, 6.0)) == []
    check = StuckEncoderCheck(min_volts=0.0, window_s=0.2)
    assert _run(check, 200, lambda k: (500, 3 * k), (12.0, 12.0)) == []


def test_a_motor_at_zero_amps_while_driven_has_a_lead_off():
    check = LeadOffCheck(min_volts=2.0, window_s=0.1)
    found = [(k, i) for k in range(60)
             for i in check.update(k * PERIOD_S, (0.0, 0.4), (6.0, 6.0))]
    assert found == [(20, 0)] and check.events == 1
    check = LeadOffCheck(min_volts=2.0, window_s=0.1)
    for k in range(100):
        # Below the threshold a motor may read 0 A; a driven one that draws is fine.
        assert check.update(2 * k * PERIOD_S, (0.0, 0.0), (1.0, -1.0)) == []
        assert check.update((2 * k + 1) * PERIOD_S, (0.0, 0.2), (1.0, 6.0)) == []


def _io(node, **overrides):
    emulator = Md25Emulator()
    values = {spec.name: spec.default for spec in MD25_IO_PARAMS}
    values['counts_per_rev'] = check_counts_per_rev(0, default_vehicle_params())
    values.update(transport='emulator', rate=200.0, command_timeout=10.0, **overrides)
    io = Md25Io(node, make_connect(values, emulator), values, 'test', lambda: emulator.t_s)
    io.start(0.0)
    return emulator, io


def test_md25_io_safe_stops_on_a_stuck_left_encoder(fake_node):
    emulator, io = _io(fake_node)
    io.on_wheel_cmd(conversions.wheel_cmd_msg(6.0, 6.0))
    for k in range(120):
        emulator.set_currents(0.5, 0.5)
        emulator.set_encoders(250, 2 * k)
        emulator.advance(PERIOD_S)
        io.cycle(None, emulator.t_s)
        if io.faulted:
            break
    assert io.faulted and 'left encoder stuck' in io.fault_reason
    # Held 0.2 s while driven: found within that plus one period of the first drive.
    assert emulator.t_s <= 0.2 + 3 * PERIOD_S
    assert emulator.motor_targets() == (0.0, 0.0)
    status = io.diagnostic(emulator.t_s)
    assert status.level == conversions.DIAG_ERROR
    assert {v.key: v.value for v in status.values}['stuck_encoder_events'] == '1'


def _drive_with_the_left_lead_off(fake_node):
    """Drive both wheels at 6 V with no current on the left; stop at the fault."""
    emulator, io = _io(fake_node)
    io.on_wheel_cmd(conversions.wheel_cmd_msg(6.0, 6.0))
    for k in range(200):
        emulator.set_currents(0.0, 0.5)
        emulator.set_encoders(2 * k, 2 * k)
        emulator.advance(PERIOD_S)
        io.cycle(None, emulator.t_s)
        if io.faulted:
            break
    return emulator, io


def test_md25_io_safe_stops_on_a_motor_lead_off(fake_node):
    emulator, io = _drive_with_the_left_lead_off(fake_node)
    assert io.faulted and 'left motor lead off' in io.fault_reason
    # The I2C burst reads the currents every cycle: found 0.1 s after the first drive.
    assert emulator.t_s <= 0.1 + 3 * PERIOD_S
    assert io.lead_check.events == 1 and io.stuck_check.events == 0
    assert emulator.motor_targets() == (0.0, 0.0)


def test_a_lead_off_stop_latches_past_the_reconnect_period(fake_node):
    emulator, io = _drive_with_the_left_lead_off(fake_node)
    assert io.faulted and 'latched' in io.fault_reason
    # A bus fault would reconnect after reconnect_period and drive the command again.
    for _ in range(round(3.0 * io.settings['reconnect_period'] / PERIOD_S)):
        io.on_wheel_cmd(conversions.wheel_cmd_msg(6.0, 6.0))
        emulator.advance(PERIOD_S)
        io.cycle(None, emulator.t_s)
        assert io.faulted and emulator.motor_targets() == (0.0, 0.0)
    assert io.reconnects == 0
    assert any('no reconnect' in line for line in fake_node.logger.lines)
