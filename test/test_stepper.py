"""Tests of the stepper protocol, motion profile, firmware emulator and host link."""

import os
import random
import re
import struct

import pytest
import serial

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.stepper import motion_profile
from twowheel_ros.devices.stepper import protocol as proto
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.driver import StepperNakError
from twowheel_ros.devices.stepper.driver import StepperProtocolError
from twowheel_ros.devices.stepper.driver import StepperTimeoutError
from twowheel_ros.devices.stepper.driver import StepperVersionError
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.devices.stepper.motion_profile import StepScale
from twowheel_ros.devices.stepper.motion_profile import TrapezoidalProfile
from twowheel_ros.model.vehicle import default_vehicle_params

LIMITS = MotionLimits(1889, 500.0, 2000.0)
DOC = os.path.join(os.path.dirname(__file__), '..', 'doc', 'stepper_protocol.md')


def _pair(homed=True, position=0, **link_kwargs):
    host, device = serial_pipe_pair('stepper')
    # These tests step the firmware with no host polling it: the watchdog (tested in
    # test_stepper_watchdog.py) would brake their moves.
    emulator = StepperEmulator(LIMITS, position_steps=position, homed=homed, watchdog_s=0.0)
    emulator.attach(device)
    link = StepperLink(host, **link_kwargs)
    return emulator, link


def _run(emulator, seconds, dt=0.005):
    for _ in range(int(round(seconds / dt))):
        emulator.advance(dt)


# Motion profile -----------------------------------------------------------------

def test_profile_long_move_is_a_trapezoid():
    profile = TrapezoidalProfile(0, 1000, 500, 2000)
    assert [s.accel_steps_s2 for s in profile.segments] == [2000.0, 0.0, -2000.0]
    assert profile.duration_s == pytest.approx(0.25 + 1.75 + 0.25)
    assert profile.position(0.25) == pytest.approx(62.5)
    assert profile.velocity(1.0) == pytest.approx(500.0)
    assert profile.step_position(10.0) == 1000
    assert profile.velocity(10.0) == 0.0


def test_profile_short_move_is_a_triangle():
    profile = TrapezoidalProfile(100, 90, 500, 2000)
    assert len(profile.segments) == 2
    peak = max(abs(profile.velocity(i * 1e-3)) for i in range(200))
    assert peak == pytest.approx((2000 * 10) ** 0.5, rel=0.02)
    assert profile.position(profile.duration_s) == 90


def test_profile_replans_from_motion_away_from_the_target():
    profile = TrapezoidalProfile(100, 50, 500, 2000, start_velocity_steps_s=400)
    # Brake (moving away), then come back.
    assert profile.segments[0].accel_steps_s2 == -2000.0
    assert max(profile.position(i * 1e-3) for i in range(700)) == pytest.approx(140.0)
    assert profile.step_position(profile.duration_s) == 50


def test_profile_slows_down_to_a_lower_rate():
    profile = TrapezoidalProfile(0, 1000, 100, 2000, start_velocity_steps_s=500)
    assert profile.velocity(0.5) == pytest.approx(100.0)
    assert profile.step_position(profile.duration_s) == 1000


def test_stop_profile_brakes_forward_to_a_whole_step():
    stop = motion_profile.stop_profile(100.3, 300.0, 2000.0)
    assert stop.target == 123  # 100.3 + 300^2 / 4000 = 122.8, rounded onward
    assert all(stop.velocity(i * 1e-3) >= 0.0 for i in range(200))


def test_profile_rejects_bad_input():
    with pytest.raises(ValueError, match='rate'):
        TrapezoidalProfile(0, 10, 0, 2000)
    with pytest.raises(ValueError, match='acceleration'):
        TrapezoidalProfile(0, 10, 100, -1)
    with pytest.raises(ValueError, match='whole number'):
        TrapezoidalProfile(0, 10.5, 100, 100)


def test_limits_and_scale_from_params():
    params = default_vehicle_params()
    limits = MotionLimits.from_params(params)
    assert limits.max_steps == params.stroke_steps == 1889
    assert limits.max_rate_steps_s == 500.0
    scale = StepScale.from_params(params)
    assert scale.step_length_m == pytest.approx(1.2192e-3 / 48)
    assert scale.to_m(1000) == pytest.approx(0.0254)
    assert scale.to_steps(0.0254) == 1000
    assert scale.to_steps(0.1, clamp=True) == 1889
    # Finite positions whose step count overflows a float still clamp, or raise cleanly.
    assert scale.to_steps(1e308, clamp=True) == 1889
    assert scale.to_steps(-1e308, clamp=True) == 0
    with pytest.raises(ValueError, match='outside the stroke'):
        scale.to_steps(1e308)
    with pytest.raises(ValueError, match='outside the stroke'):
        scale.to_steps(0.05)
    with pytest.raises(ValueError, match='soft limits'):
        limits.check_move(1890, 100, 100)
    with pytest.raises(ValueError, match='exceeds the limit'):
        limits.check_move(10, 501, 100)
    with pytest.raises(ValueError, match='exceeds the limit'):
        limits.check_move(10, 100, 2001)
    assert limits.clamp_target(-5) == 0


# Protocol -----------------------------------------------------------------------

def test_crc8_check_value_and_frame_layout():
    assert proto.crc8(b'123456789') == 0xF4
    frame = proto.encode_frame(0x12, proto.CMD_MOVE_TO, proto.pack_move_to(-2, 500, 2000))
    assert frame[:4] == bytes([0xA5, 8, 0x12, 0x10])
    assert struct.unpack('<iHH', frame[4:12]) == (-2, 500, 2000)
    assert frame[-1] == proto.crc8(frame[1:-1])
    with pytest.raises(ValueError, match='limit'):
        proto.encode_frame(0, 1, bytes(33))
    with pytest.raises(ValueError, match='step rate'):
        proto.pack_move_to(0, 70000, 1)


def test_crc8_table_matches_the_bit_loop():
    rng = random.Random(3)
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
        start = rng.randrange(256)
        assert proto.crc8(data, start) == proto._crc8_bitwise(data, start)
    assert proto._crc8_bitwise(b'123456789') == 0xF4


def test_parser_resyncs_after_noise_and_flags_bad_crc():
    parser = proto.FrameParser()
    good = proto.encode_frame(3, proto.CMD_GET_STATUS)
    bad = bytearray(proto.encode_frame(4, proto.CMD_GET_STATUS))
    bad[-1] ^= 1
    # Noise, a fake START with an impossible LEN, a bad frame, then a good one split.
    frames = parser.feed(b'\x00\x17\xA5\xFF' + bytes(bad) + good[:3])
    assert [(f.seq, f.crc_ok) for f in frames] == [(4, False)]
    frames = parser.feed(good[3:])
    assert [(f.seq, f.frame_type, f.crc_ok) for f in frames] == [(3, 2, True)]
    assert parser.crc_errors == 1


def test_status_pack_round_trip():
    status = proto.StepperStatus(-3, 1889, -500, proto.STATE_FAULT,
                                 proto.FAULT_STALL | proto.FAULT_LOST_STEPS,
                                 proto.FLAG_HOME_SWITCH, 70000)
    back = proto.StepperStatus.unpack(status.pack())
    assert back.lost_steps == 0xFFFF
    assert back.fault_names == ('STALL', 'LOST_STEPS')
    assert back.state_name == 'FAULT'
    assert back.home_switch and not back.homed


# Link against the emulator ---------------------------------------------------------

def test_move_status_and_stop_over_the_pipe():
    emulator, link = _pair()
    assert link.handshake() == (proto.PROTOCOL_MAJOR, proto.PROTOCOL_MINOR)
    link.move_to(600, 400, 2000)
    _run(emulator, 0.3)
    status = link.status()
    assert status.state_name == 'MOVING'
    assert 0 < status.position_steps < 600
    assert status.velocity_steps_s == 400
    link.stop()
    assert link.status().state_name == 'STOPPING'
    _run(emulator, 0.5)
    status = link.status()
    assert status.state_name == 'IDLE'
    assert status.position_steps < 600
    assert emulator.step_position == status.position_steps


def test_immediate_stop_holds_position():
    emulator, link = _pair()
    link.move_to(1000, 500, 2000)
    _run(emulator, 0.5)
    link.stop(immediate=True)
    held = emulator.step_position
    _run(emulator, 0.5)
    assert emulator.step_position == held
    assert link.status().velocity_steps_s == 0


def test_new_target_while_moving_replans_without_a_jump():
    emulator, link = _pair()
    link.move_to(1500, 500, 2000)
    _run(emulator, 0.5)
    link.move_to(100, 500, 2000)
    previous = emulator.step_position
    biggest = 0
    for _ in range(1000):
        emulator.advance(0.002)
        biggest = max(biggest, abs(emulator.step_position - previous))
        previous = emulator.step_position
    assert emulator.step_position == 100
    assert biggest <= 2  # 500 steps/s * 2 ms, plus rounding


def test_refused_moves_name_the_reason():
    emulator, link = _pair(homed=False, position=50)
    with pytest.raises(StepperNakError, match='NOT_HOMED') as info:
        link.move_to(10, 100, 100)
    assert info.value.code == proto.ERR_NOT_HOMED
    emulator.homed = True
    with pytest.raises(StepperNakError, match='OUT_OF_RANGE'):
        link.move_to(1890, 100, 100)
    with pytest.raises(StepperNakError, match='OUT_OF_RANGE'):
        link.move_to(100, 501, 100)
    with pytest.raises(StepperNakError, match='OUT_OF_RANGE'):
        link.home(600)
    with pytest.raises(ValueError, match='step rate'):
        link.move_to(100, 0, 100)
    with pytest.raises(ValueError, match='whole number'):
        link.move_to(10.5, 100, 100)
    assert link.stats['naks'] == 4


def test_homing_finds_the_switch_and_zeroes_the_position():
    emulator, link = _pair(homed=False, position=300)
    link.home(250)
    assert link.status().state_name == 'HOMING'
    _run(emulator, 2.0)
    status = link.status()
    assert status.homed and status.home_switch
    assert status.state_name == 'IDLE'
    assert status.position_steps == 0
    link.move_to(20, 100, 1000)
    _run(emulator, 1.0)
    assert link.status().position_steps == 20


def test_homing_without_a_switch_faults():
    host, device = serial_pipe_pair()
    emulator = StepperEmulator(MotionLimits(100, 500.0, 2000.0), position_steps=50,
                               home_switch=lambda: False, watchdog_s=0.0)
    emulator.attach(device)
    link = StepperLink(host)
    link.home(500)
    _run(emulator, 2.0)
    status = link.status()
    assert status.fault_names == ('HOME_FAILED',)
    assert status.state_name == 'FAULT'


def test_lost_steps_fault_latches_until_cleared_and_rehomed():
    emulator, link = _pair()
    link.move_to(800, 500, 2000)
    _run(emulator, 0.5)
    emulator.report_lost_steps(7)
    held = emulator.step_position
    _run(emulator, 0.5)
    assert emulator.step_position == held
    status = link.status()
    assert status.state_name == 'FAULT'
    assert set(status.fault_names) == {'STALL', 'LOST_STEPS'}
    assert status.lost_steps == 7
    assert not status.homed
    with pytest.raises(StepperNakError, match='FAULT_ACTIVE'):
        link.move_to(10, 100, 100)
    with pytest.raises(StepperNakError, match='FAULT_ACTIVE'):
        link.home(100)
    link.clear_faults()
    with pytest.raises(StepperNakError, match='NOT_HOMED'):
        link.move_to(10, 100, 100)
    link.home(500)
    _run(emulator, 3.0)
    status = link.status()
    assert status.homed and status.position_steps == 0
    # The load was 7 steps behind, so the switch closed 7 pulses early (the switch
    # is checked before every pulse, also at 2.5 pulses per 5 ms advance).
    assert emulator.step_position == 7


def test_injected_stall():
    emulator, link = _pair()
    link.move_to(800, 500, 2000)
    _run(emulator, 0.2)
    emulator.inject_stall()
    status = link.status()
    assert status.fault_names == ('STALL',)
    assert status.velocity_steps_s == 0


def test_configure_changes_the_soft_limit():
    emulator, link = _pair(position=10)
    link.configure(100, 200, 1000)
    with pytest.raises(StepperNakError, match='OUT_OF_RANGE'):
        link.move_to(101, 100, 100)
    link.move_to(100, 200, 1000)
    with pytest.raises(StepperNakError, match='BUSY'):
        link.configure(1889, 500, 2000)
    with pytest.raises(StepperNakError, match='BAD_ARGUMENT'):
        emulator.state = proto.STATE_IDLE
        link.configure(0, 500, 2000)


def test_dropped_reply_is_retried_and_not_executed_twice():
    emulator, link = _pair(timeout_s=0.01)
    emulator.inject_reply_faults(1, 'drop')
    link.move_to(300, 500, 2000)
    assert link.stats['retries'] == 1
    assert link.stats['timeouts'] == 1
    assert [cmd for cmd, _ in emulator.log] == [proto.CMD_MOVE_TO]


def test_corrupt_reply_is_retried():
    emulator, link = _pair(timeout_s=0.01)
    emulator.inject_reply_faults(2, 'corrupt')
    assert link.status().position_steps == 0
    assert link.stats['crc_errors'] == 2
    assert link.stats['retries'] == 2


def test_silent_device_times_out_after_bounded_retries():
    host, _ = serial_pipe_pair()
    link = StepperLink(host, timeout_s=0.005, retries=2)
    with pytest.raises(StepperTimeoutError, match='2 retries'):
        link.status()
    assert link.stats['frames_sent'] == 3


def test_persistent_reply_damage_times_out():
    emulator, link = _pair(timeout_s=0.005, retries=1)
    emulator.inject_reply_faults(10, 'corrupt')
    with pytest.raises(StepperTimeoutError):
        link.stop()


def test_stale_replies_with_another_seq_are_ignored():
    host, device = serial_pipe_pair()
    emulator = StepperEmulator(LIMITS, homed=True)

    def answer_late(port):
        reply = emulator.feed(port.read_all())
        # An old answer (SEQ - 1) arrives before the right one.
        stale = proto.encode_frame((reply[2] - 1) & 0xFF, proto.REPLY_ACK, b'\x02')
        port.write(stale + reply)

    device.set_receive_callback(answer_late)
    link = StepperLink(host, first_seq=5)
    assert link.status().state_name == 'IDLE'
    assert link.stats['stale_replies'] == 1


def test_version_mismatch_is_refused():
    host, device = serial_pipe_pair()

    def old_firmware(port):
        frame = proto.FrameParser().feed(port.read_all())[0]
        port.write(proto.encode_frame(frame.seq, proto.REPLY_ACK, bytes([1, 1, 0, 32])))

    device.set_receive_callback(old_firmware)
    with pytest.raises(StepperVersionError, match='1.0'):
        StepperLink(host).handshake()


def test_reply_naming_another_command_is_a_protocol_error():
    host, device = serial_pipe_pair()

    def confused(port):
        frame = proto.FrameParser().feed(port.read_all())[0]
        port.write(proto.encode_frame(frame.seq, proto.REPLY_ACK, bytes([0x13])))

    device.set_receive_callback(confused)
    with pytest.raises(StepperProtocolError, match='names command'):
        StepperLink(host).stop()


def test_partial_frame_is_dropped_after_the_inter_byte_gap():
    emulator = StepperEmulator(LIMITS, homed=True)
    frame = proto.encode_frame(1, proto.CMD_GET_STATUS)
    assert emulator.feed(frame[:3]) == b''
    emulator.advance(0.05)
    assert emulator.feed(frame[3:]) == b''
    assert emulator.feed(frame)[:4] == bytes([0xA5, 16, 1, proto.REPLY_ACK])


def test_emulator_rejects_bad_construction():
    with pytest.raises(ValueError, match='MotionLimits'):
        StepperEmulator(None)
    with pytest.raises(ValueError, match='position_steps'):
        StepperEmulator(LIMITS, position_steps=5000)
    with pytest.raises(ValueError, match='kind'):
        StepperEmulator(LIMITS).inject_reply_faults(1, 'flip')


def test_link_over_a_real_pty():
    emulator = StepperEmulator(LIMITS, homed=True)
    with emulator.open_pty() as pty:
        port = serial.Serial(pty.device, baudrate=38400, timeout=0)
        try:
            link = StepperLink(port, timeout_s=0.5)
            assert link.handshake() == (proto.PROTOCOL_MAJOR, proto.PROTOCOL_MINOR)
            link.move_to(50, 500, 2000)
            _run(emulator, 0.5)
            assert link.status().position_steps == 50
        finally:
            port.close()
        assert pty.error is None


def _doc_session():
    text = open(DOC, encoding='utf-8').read()
    block = re.search(r'```session\n(.*?)```', text, re.S).group(1)
    steps = []
    for line in block.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        kind, _, rest = line.partition(' ')
        if kind == 'advance':
            steps.append(('advance', float(rest)))
        else:
            steps.append((kind, bytes.fromhex(rest)))
    return steps


def test_doc_example_session_matches_the_emulator_byte_for_byte():
    steps = _doc_session()
    assert len(steps) > 10
    emulator = StepperEmulator(LIMITS)
    reply = None
    for kind, value in steps:
        if kind == 'advance':
            emulator.advance(value)
        elif kind == '>':
            reply = emulator.feed(value)
        else:
            assert kind == '<'
            assert reply == value
            frames = proto.FrameParser().feed(value)
            assert frames and all(frame.crc_ok for frame in frames)


def test_commands_from_several_threads_do_not_interleave():
    # Over a real pty replies arrive asynchronously: without the link's lock one
    # thread's reset_input_buffer or read steals another's reply.
    import threading
    emulator = StepperEmulator(LIMITS, homed=True)
    with emulator.open_pty() as pty:
        port = serial.Serial(pty.device, timeout=0)
        link = StepperLink(port, timeout_s=0.5)
        errors = []

        def poll():
            try:
                for _ in range(30):
                    link.status()
            except Exception as err:  # noqa: B902 - reported below
                errors.append(err)

        threads = [threading.Thread(target=poll) for _ in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        link.close()
        assert not port.is_open
    assert errors == []
    assert link.stats['commands'] == 90
    assert link.stats['retries'] == 0


def test_doc_tables_match_the_protocol_constants():
    text = open(DOC, encoding='utf-8').read()
    # Every `| `0xNN` | NAME |` row of the command, reply and error-code tables.
    rows = set(re.findall(r'^\| `0x([0-9A-F]{2})` \| ([A-Z_]+) \|', text, re.M))
    commands = {(f'{code:02X}', name) for code, name in proto.COMMAND_NAMES.items()}
    replies = {('80', 'ACK'), ('81', 'NAK')}
    errors = {(f'{code:02X}', name) for code, name in proto.ERROR_NAMES.items()}
    assert rows == commands | replies | errors
    assert f'version {proto.PROTOCOL_MAJOR}.{proto.PROTOCOL_MINOR}' in text
