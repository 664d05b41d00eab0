"""Property tests of the motion profile and of the stepper link against its emulator."""

import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.stepper import protocol as proto
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.driver import StepperNakError
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.devices.stepper.motion_profile import stop_profile
from twowheel_ros.devices.stepper.motion_profile import TrapezoidalProfile

MAX_STEPS = 1889
LIMITS = MotionLimits(MAX_STEPS, 500.0, 2000.0)


def _samples(profile, count=400):
    end = profile.duration_s * 1.05 + 1e-3
    return [end * i / count for i in range(count + 1)]


@settings(max_examples=300, deadline=None)
@given(start=st.floats(-500, 2500), v0=st.floats(-800, 800), target=st.integers(-500, 2500),
       rate=st.floats(1.0, 800.0), accel=st.floats(10.0, 5000.0))
def test_profile_reaches_the_target_within_limits(start, v0, target, rate, accel):
    profile = TrapezoidalProfile(start, target, rate, accel, start_velocity_steps_s=v0)
    assert profile.position(profile.duration_s + 1.0) == target
    assert profile.velocity(profile.duration_s + 1.0) == 0.0
    assert abs(profile.position(profile.duration_s) - target) < 1e-6 * max(1.0, abs(target))
    speed_cap = max(rate, abs(v0)) * (1 + 1e-9) + 1e-9
    for segment in profile.segments:
        assert abs(segment.accel_steps_s2) <= accel * (1 + 1e-12)
        assert abs(segment.v0_steps_s) <= speed_cap
    times = _samples(profile)
    positions = [profile.position(t) for t in times]
    for t in times:
        assert abs(profile.velocity(t)) <= speed_cap
    # Continuous: no jump bigger than the top speed allows between samples.
    dt = times[1] - times[0]
    for a, b in zip(positions, positions[1:]):
        assert abs(b - a) <= speed_cap * dt + 1e-6
    # Segments join without a velocity step.
    for first, second in zip(profile.segments, profile.segments[1:]):
        end_v = first.v0_steps_s + first.accel_steps_s2 * first.duration_s
        assert math.isclose(end_v, second.v0_steps_s, abs_tol=1e-6 * max(1.0, rate))


@settings(max_examples=200, deadline=None)
@given(start=st.integers(0, MAX_STEPS), target=st.integers(0, MAX_STEPS),
       rate=st.floats(1.0, 500.0), accel=st.floats(10.0, 2000.0))
def test_move_from_rest_never_overshoots(start, target, rate, accel):
    profile = TrapezoidalProfile(start, target, rate, accel)
    low, high = min(start, target), max(start, target)
    steps = [profile.step_position(t) for t in _samples(profile)]
    assert all(low <= s <= high for s in steps)
    direction = 1 if target >= start else -1
    assert all(direction * (b - a) >= 0 for a, b in zip(steps, steps[1:]))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(0, 1000), v=st.floats(-600, 600), accel=st.floats(10.0, 5000.0))
def test_stop_profile_never_reverses(x, v, accel):
    profile = stop_profile(x, v, accel)
    for t in _samples(profile):
        assert profile.velocity(t) * v >= -1e-9


COMMANDS = st.one_of(
    st.tuples(st.just('move'), st.integers(-50, MAX_STEPS + 50), st.integers(0, 600),
              st.integers(0, 2500)),
    st.tuples(st.just('stop'), st.booleans()),
    st.tuples(st.just('advance'), st.floats(0.0, 1.5)),
    st.tuples(st.just('status')),
    st.tuples(st.just('lost'), st.integers(-5, 5)),
    st.tuples(st.just('clear')),
    st.tuples(st.just('home'), st.integers(0, 600)),
    st.tuples(st.just('drop_reply')),
)


@settings(max_examples=60, deadline=None)
@given(commands=st.lists(COMMANDS, max_size=25))
def test_link_and_emulator_never_disagree(commands):
    host, device = serial_pipe_pair()
    emulator = StepperEmulator(LIMITS, position_steps=0, homed=True)
    emulator.attach(device)
    link = StepperLink(host, timeout_s=0.002, retries=2)
    for command in commands:
        kind = command[0]
        before = emulator.status()
        if kind == 'move':
            _, target, rate, accel = command
            rate, accel = max(rate, 1), max(accel, 1)
            expect_ok = (before.faults == 0 and before.homed
                         and before.state != proto.STATE_HOMING
                         and 0 <= target <= MAX_STEPS and rate <= 500 and accel <= 2000)
            try:
                link.move_to(target, rate, accel)
                accepted = True
            except StepperNakError:
                accepted = False
            assert accepted == expect_ok
            if accepted:
                assert emulator.target_steps == target
        elif kind == 'stop':
            link.stop(immediate=command[1])
            if command[1]:
                assert emulator.velocity_steps_s == 0.0
        elif kind == 'advance':
            emulator.advance(command[1])
        elif kind == 'status':
            assert link.status() == emulator.status()
        elif kind == 'lost':
            emulator.report_lost_steps(command[1])
        elif kind == 'clear':
            link.clear_faults()
            assert emulator.faults == 0
        elif kind == 'home':
            rate = command[1]
            try:
                link.home(max(rate, 1))
                assert before.faults == 0 and max(rate, 1) <= 500
            except StepperNakError as err:
                assert err.code in (proto.ERR_FAULT_ACTIVE, proto.ERR_OUT_OF_RANGE)
        elif kind == 'drop_reply':
            emulator.inject_reply_faults(1, 'drop')
            assert link.status() == emulator.status()
        status = emulator.status()
        # While homed the logical position never leaves the soft limits.
        if status.homed and status.state != proto.STATE_HOMING:
            assert 0 <= status.position_steps <= MAX_STEPS
        assert abs(status.velocity_steps_s) <= 500
        assert link.status() == emulator.status()
