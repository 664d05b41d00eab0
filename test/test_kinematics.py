"""Differential-drive kinematics and the modules that use them."""

import math

import pytest

from twowheel_ros.control.references import CmdVelShaper
from twowheel_ros.model import kinematics
from twowheel_ros.model.odometry import Odometry
from twowheel_ros.model.vehicle import default_vehicle_params

PARAMS = default_vehicle_params()


def test_forward_and_yaw_of_known_wheel_angles():
    rw, track = PARAMS.wheel_radius, PARAMS.wheel_track
    # Both wheels one turn: the axle rolls one circumference, no yaw.
    assert kinematics.forward(2 * math.pi, 2 * math.pi, PARAMS) == pytest.approx(2 * math.pi * rw)
    assert kinematics.yaw(2 * math.pi, 2 * math.pi, PARAMS) == 0.0
    # Right wheel ahead turns left (+yaw) about the axle centre.
    assert kinematics.forward(-1.0, 1.0, PARAMS) == 0.0
    assert kinematics.yaw(-1.0, 1.0, PARAMS) == pytest.approx(2 * rw / track)
    assert kinematics.yaw_per_wheel(PARAMS) == pytest.approx(rw / track)


@pytest.mark.parametrize('linear_m_s, angular_rad_s', [(0.3, -0.7), (0.0, 1.5), (-0.2, 0.0)])
def test_wheel_rates_invert_forward_and_yaw(linear_m_s, angular_rad_s):
    left, right = kinematics.wheel_rates(linear_m_s, angular_rad_s, PARAMS)
    assert kinematics.forward(left, right, PARAMS) == pytest.approx(linear_m_s, abs=1e-15)
    assert kinematics.yaw(left, right, PARAMS) == pytest.approx(angular_rad_s, abs=1e-15)


def test_encoder_angles_get_the_tilt_back():
    assert kinematics.wheel_angles_from_encoders(0.1, -0.2, 0.05) == pytest.approx((0.15, -0.15))


def test_cmd_vel_shaper_settles_on_the_kinematic_wheel_rates():
    shaper = CmdVelShaper(PARAMS)
    shaper.set_command(0.2, 0.5, 0.0)
    t = 0.0
    for _ in range(400):
        t += 0.005
        shaper.set_command(0.2, 0.5, t)
        ref = shaper.step(t, 0.005)
    assert ref[2:] == kinematics.wheel_rates(0.2, 0.5, PARAMS)


def test_odometry_follows_forward_and_yaw():
    odo = Odometry(PARAMS, 1.0, 1.0)
    x, y, phi = odo.update(3.0, 3.0)
    assert (x, y, phi) == pytest.approx((kinematics.forward(2.0, 2.0, PARAMS), 0.0, 0.0))
    odo = Odometry(PARAMS)
    x, y, phi = odo.update(-0.4, 0.4)
    assert phi == pytest.approx(kinematics.yaw(-0.4, 0.4, PARAMS))
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-15)
