"""The shared MD25 output stage: ramp timing, quantisation and the volts conversion."""

import pytest

from twowheel_ros.devices.md25.output import Md25OutputStage
from twowheel_ros.devices.md25.output import RAMP_TICK_S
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


@pytest.mark.parametrize('accel', [0, 11])
def test_bad_accel_is_refused(accel):
    with pytest.raises(ValueError, match='1..10'):
        Md25OutputStage(accel=accel)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match='battery voltage must be positive'):
        volts_to_speed(1.0, 0.0)
    with pytest.raises(ValueError, match='finite'):
        Md25OutputStage().set_target(float('nan'))
