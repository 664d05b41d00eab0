"""The loop's model of the volts the MD25 applies (control/md25_input_model.py)."""

import pytest

from twowheel_ros.control.md25_input_model import Md25InputModel
from twowheel_ros.devices.md25 import output as md25_output

BATTERY_V = 12.0
PERIOD_S = 0.005


def _byte_volts(volts):
    return md25_output.quantised_volts(volts, BATTERY_V)


def test_small_step_reaches_the_motors_over_six_periods():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    step_v = _byte_volts(0.5)
    shares = [model.period(step_v, -step_v) for _ in range(7)]
    # A uniformly unknown tick phase: 1/10 of the step in the first period, then 1/5
    # in each of four, the last 1/10 in the sixth.
    expected = [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0]
    for (left, right), fraction in zip(shares, expected):
        assert left == pytest.approx(fraction * step_v)
        assert right == pytest.approx(-fraction * step_v)


def test_large_step_is_held_to_the_ramp():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    per_tick_v = md25_output.speed_to_volts(md25_output.ACCEL_MAX, BATTERY_V)
    volts = [model.period(12.0, 0.0)[0] for _ in range(5)]
    # After one tick interval each phase has ticked once, so the mean is one ramp
    # step (the phase that ticked last counts half of it).
    assert volts[-1] == pytest.approx(0.9 * per_tick_v)
    assert all(b >= a for a, b in zip(volts, volts[1:]))


def test_reset_stops_the_board():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    for _ in range(20):
        model.period(3.0, 3.0)
    model.reset()
    assert model.period(0.0, 0.0) == (0.0, 0.0)


def test_a_slower_loop_gets_the_same_settled_volts():
    # At 100 Hz a tick does not fall on a whole period; a step still arrives in full
    # and never overshoots.
    model = Md25InputModel(0.01, BATTERY_V)
    step_v = _byte_volts(0.5)
    volts = [model.period(step_v, step_v)[0] for _ in range(6)]
    assert volts[-1] == pytest.approx(step_v)
    assert all(0.0 < v <= step_v + 1e-12 for v in volts)
    assert volts[0] == pytest.approx(0.2 * step_v)
