"""The stepper protocol's host-loss watchdog, parser resynchronisation, BUSY, node faults."""

import pytest

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.stepper import protocol as proto
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.driver import StepperNakError
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.devices.stepper.motion_profile import StepScale

LIMITS = MotionLimits(1889, 500.0, 2000.0)


def _pair(homed=True, position=0, **emulator_kwargs):
    host, device = serial_pipe_pair('stepper')
    emulator = StepperEmulator(LIMITS, position_steps=position, homed=homed,
                               **emulator_kwargs)
    emulator.attach(device)
    return emulator, StepperLink(host)


def _run(emulator, seconds, dt=0.005, poll=None):
    for index in range(int(round(seconds / dt))):
        emulator.advance(dt)
        if poll is not None and index % 10 == 0:
            poll()


def test_watchdog_brakes_a_move_when_the_host_goes_quiet_and_reports_it():
    emulator, link = _pair()
    link.configure(LIMITS.max_steps, 500, 2000, watchdog_s=0.2)
    link.move_to(1800, 500, 2000)
    _run(emulator, 0.5)
    status = link.status()
    assert status.state == proto.STATE_FAULT
    assert 'HOST_LOST' in status.fault_names
    assert status.velocity_steps_s == 0
    # Braked on the ramp soon after 0.2 s, far short of the target; the home is kept.
    assert 50 < status.position_steps < 400
    assert status.homed
    with pytest.raises(StepperNakError, match='FAULT_ACTIVE'):
        link.move_to(1000, 500, 2000)
    link.clear_faults()
    link.move_to(1000, 500, 2000)


def test_watchdog_is_rearmed_by_every_valid_frame():
    emulator, link = _pair()
    link.configure(LIMITS.max_steps, 500, 2000, watchdog_s=0.2)
    link.move_to(1000, 500, 2000)
    _run(emulator, 3.0, poll=link.status)
    status = link.status()
    assert (status.position_steps, status.faults) == (1000, 0)


def test_watchdog_off_and_power_up_default():
    emulator, link = _pair()
    assert emulator.watchdog_s == proto.DEFAULT_WATCHDOG_MS / 1000.0
    link.configure(LIMITS.max_steps, 500, 2000, watchdog_s=0.0)
    link.move_to(1000, 500, 2000)
    _run(emulator, 3.0)
    assert link.status().position_steps == 1000


def test_parser_resyncs_byte_by_byte_after_a_corrupted_length():
    parser = proto.FrameParser()
    damaged = bytearray(proto.encode_frame(1, proto.CMD_MOVE_TO, proto.pack_move_to(5, 5, 5)))
    damaged[1] = 0x1F  # LEN 8 became 31: the old parser swallowed the next frames too
    second = proto.encode_frame(2, proto.CMD_GET_STATUS)
    third = proto.encode_frame(3, proto.CMD_STOP, proto.pack_stop())
    frames = parser.feed(bytes(damaged) + second + third + bytes(20))
    good = [(f.seq, f.frame_type) for f in frames if f.crc_ok]
    assert good == [(2, proto.CMD_GET_STATUS), (3, proto.CMD_STOP)]


def test_parser_finds_a_frame_left_behind_a_dead_partial_after_the_gap():
    emulator = StepperEmulator(LIMITS, homed=True)
    damaged = bytearray(proto.encode_frame(1, proto.CMD_GET_STATUS))
    damaged[1] = 0x10
    frame = proto.encode_frame(2, proto.CMD_GET_VERSION)
    assert emulator.feed(bytes(damaged) + frame) == b''
    emulator.advance(0.05)
    reply = emulator.take_output()
    assert reply[:4] == bytes([0xA5, 4, 2, proto.REPLY_ACK])


def test_move_while_homing_is_answered_busy():
    emulator, link = _pair(homed=False, position=500, home_switch=lambda: False)
    link.home(200)
    with pytest.raises(StepperNakError, match='BUSY'):
        link.move_to(100, 500, 2000)


def _actuator_io(node, port, **settings):
    from twowheel_ros.ros.device_io.actuator_io import ACTUATOR_IO_PARAMS
    from twowheel_ros.ros.device_io.actuator_io import ActuatorIo
    from twowheel_ros.ros.device_io.actuator_io import make_connect
    values = {spec.name: spec.default for spec in ACTUATOR_IO_PARAMS}
    values.update({'link_timeout': 0.005, 'link_retries': 1}, **settings)
    connect = make_connect(values, LIMITS, port=port)
    scale = StepScale(0.0254e-3, LIMITS.max_steps)
    return ActuatorIo(node, connect, LIMITS, scale, values, 'test')


def test_actuator_io_sends_stop_when_it_enters_a_fault(fake_node):
    host, device = serial_pipe_pair('stepper')
    emulator = StepperEmulator(LIMITS, homed=True)
    emulator.attach(device)
    io = _actuator_io(fake_node, host, error_limit=2, home_on_start=False)
    io.start(0.0)
    io.cycle(None, 0.0)
    io._target_steps = 1500
    io.cycle(None, 0.02)
    assert emulator.state == proto.STATE_MOVING
    _run(emulator, 0.1)
    emulator.inject_reply_faults(1000)
    for k in range(3):
        io.cycle(None, 0.04 + 0.02 * k)
    assert io.faulted
    assert emulator.log[-1][0] == proto.CMD_STOP
    assert emulator.state == proto.STATE_STOPPING


def test_actuator_io_recovers_from_a_host_lost_fault_and_resumes(fake_node):
    host, device = serial_pipe_pair('stepper')
    emulator = StepperEmulator(LIMITS, homed=True)
    emulator.attach(device)
    io = _actuator_io(fake_node, host, home_on_start=False, watchdog_timeout=0.1)
    io.start(0.0)
    io.cycle(None, 0.0)
    io._target_steps = 1000
    io.cycle(None, 0.02)
    _run(emulator, 0.5)  # the node froze: the board braked and latched HOST_LOST
    assert emulator.faults & proto.FAULT_HOST_LOST
    io.cycle(None, 0.6)
    io.cycle(None, 0.62)
    assert emulator.faults == 0 and emulator.state == proto.STATE_MOVING
    assert io.host_lost_recoveries == 1


def test_watchdog_trips_in_fine_steps_too():
    emulator, link = _pair()
    link.move_to(1800, 500, 2000)
    _run(emulator, 1.0, dt=0.001)
    assert emulator.faults == proto.FAULT_HOST_LOST
