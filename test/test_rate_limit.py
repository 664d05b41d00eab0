"""The one rate limiter and the references that use it."""

import math

import pytest

from twowheel_ros.control.rate_limit import slew
from twowheel_ros.control.references import CmdVelShaper
from twowheel_ros.control.references import PayloadLimiter
from twowheel_ros.model.vehicle import default_vehicle_params


def test_slew_moves_by_at_most_the_step():
    assert slew(0.0, 5.0, 0.5) == 0.5
    assert slew(0.0, -5.0, 0.5) == -0.5
    assert slew(1.0, 1.2, 0.5) == 1.2
    assert slew(1.0, 1.0, 0.0) == 1.0
    assert slew(-2.0, 3.0, 0.0) == -2.0
    assert math.isnan(slew(0.0, math.nan, 0.5))


def test_slew_reaches_the_target_in_whole_steps():
    value, steps = 0.0, 0
    while value != 1.0:
        value = slew(value, 1.0, 0.25)
        steps += 1
    assert steps == 4


def test_cmd_vel_shaper_accelerates_at_its_limits():
    shaper = CmdVelShaper(default_vehicle_params(), max_linear_acc=0.4, max_angular_acc=1.0)
    shaper.set_command(0.5, -2.0, 0.0)
    jerk = shaper.jerk_per_s * 0.4
    for k in range(1, 6):
        shaper.step(0.01 * k, 0.01)
        # The forward acceleration itself ramps at the jerk limit; the yaw rate does not.
        assert shaper.linear_acc == pytest.approx(min(jerk * 0.01 * k, 0.4))
        assert shaper.angular == pytest.approx(-0.01 * k)
    for k in range(6, 60):
        # Commands keep arriving, so the shaper does not time out and brake.
        shaper.set_command(0.5, -2.0, 0.01 * k)
        shaper.step(0.01 * k, 0.01)
    assert shaper.linear_acc == pytest.approx(0.4)


def test_payload_limiter_accelerates_at_its_limit():
    payload = PayloadLimiter(0.048, max_speed_m_s=0.01, max_accel_m_s2=0.05)
    payload.set_setpoint(0.048)
    for k in range(1, 6):
        payload.step(0.01)
        assert payload.speed_m_s == pytest.approx(0.0005 * k)
