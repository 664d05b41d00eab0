"""The shared MD25 output stage: ramp timing, quantisation and the volts conversion."""

import pytest

from twowheel_ros.devices.md25.output import Md25OutputStage
from twowheel_ros.devices.md25.output import quantised_volts
from twowheel_ros.devices.md25.output import RAMP_TICK_S
from twowheel_ros.devices.md25.output import ramp_v_per_s
from twowheel_ros.devices.md25.output import speed_to_volts
from twowheel_ros.devices.md25.output import volts_to_speed


def _time_to_reach(stage, target, dt_s=0.001, limit_s=5.0):
    stage.set_target(target)
    t = 0.0
    while stage.output != stage.target and t < limit_s:
        stage.advance(dt_s)
        t += dt_s
    return t


def test_full_range_at_accel_10_takes_about_0_64_s():
    stage = Md25OutputStage(accel=10)
    stage.set_target(-128)
    stage.output = -128.0
    # 255 units at 10 per 25 ms tick: 26 ticks, the last one partial.
    assert _time_to_reach(stage, 127) == pytest.approx(26 * RAMP_TICK_S, abs=0.0015)


def test_accel_1_moves_one_unit_per_tick():
    stage = Md25OutputStage(accel=1)
    stage.set_target(50)
    stage.advance(10 * RAMP_TICK_S)
    assert stage.output == 10.0


def test_ramp_off_and_quantise_off_are_ideal():
    stage = Md25OutputStage(accel=1, ramp=False, quantise=False)
    stage.set_target(12.3)
    assert stage.output == 12.3
    assert stage.volts(12.0) == pytest.approx(12.0 * 12.3 / 127.0)


def test_quantised_target_rounds_and_clamps():
    stage = Md25OutputStage(ramp=False)
    stage.set_target(12.6)
    assert stage.output == 13.0
    stage.set_target(500)
    assert stage.output == 127.0
    stage.set_target(-500)
    assert stage.output == -128.0


def test_volts_to_speed_rounds_to_nearest_and_clamps():
    assert volts_to_speed(6.0, 12.0) == 64  # 63.5 rounds half to even -> 64
    assert volts_to_speed(-12.0, 12.0) == -127
    assert volts_to_speed(30.0, 12.0) == 127
    assert volts_to_speed(-30.0, 12.0) == -128
    assert volts_to_speed(1.0, 12.0, quantise=False) == pytest.approx(127.0 / 12.0)


def test_quantised_volts_are_whole_speed_bytes():
    # 5 V at 12 V is 52.9 units: the board applies 53 of them.
    assert quantised_volts(5.0, 12.0) == speed_to_volts(53, 12.0) == pytest.approx(53 * 12.0 / 127)
    assert quantised_volts(-30.0, 12.0) == speed_to_volts(-128, 12.0)
    assert speed_to_volts(127, 11.5) == pytest.approx(11.5)


def test_stage_volts_are_the_same_float_as_quantised_volts():
    # The estimator is told exactly the volts the simulated bridge applies.
    stage = Md25OutputStage(ramp=False)
    for battery_v in (12.0, 11.3, 12.6):
        for volts in (-14.0, -7.77, -0.05, 0.0, 0.3, 3.3, 9.99, 14.0):
            stage.set_target(volts_to_speed(volts, battery_v))
            assert stage.volts(battery_v) == quantised_volts(volts, battery_v)


def test_ramp_rate_is_accel_units_per_tick():
    # Setting 10: 400 units/s of 127 per battery voltage.
    assert ramp_v_per_s(12.0) == pytest.approx(400.0 / 127.0 * 12.0)
    assert ramp_v_per_s(12.0, 1) == pytest.approx(40.0 / 127.0 * 12.0)
    stage = Md25OutputStage(accel=4)
    stage.set_target(127)
    stage.advance(20 * RAMP_TICK_S)
    assert stage.output == 80.0
    assert speed_to_volts(stage.output, 12.0) == pytest.approx(
        ramp_v_per_s(12.0, 4) * 20 * RAMP_TICK_S)


@pytest.mark.parametrize('accel', [0, 11])
def test_bad_accel_is_refused(accel):
    with pytest.raises(ValueError, match='1..10'):
        Md25OutputStage(accel=accel)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match='battery voltage must be positive'):
        volts_to_speed(1.0, 0.0)
    with pytest.raises(ValueError, match='finite'):
        Md25OutputStage().set_target(float('nan'))
