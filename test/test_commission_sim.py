"""The simulator's commissioning features: a held body, a centre-of-mass offset, the mounting."""

import math

from twowheel_ros.model.forces import motor_no_load_speed_rad_s
from twowheel_ros.model.plant import Plant
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.sensor_models import mounted_specific_force
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

PRIOR = default_vehicle_params()


def test_a_held_body_lets_the_wheels_run_to_their_no_load_speed():
    plant = Plant(PRIOR)
    plant.hold_body(0.1)
    for _ in range(1000):
        plant.step(6.0, -3.0)
    assert plant.q[2] == 0.1 and plant.qd[2] == 0.0
    assert abs(plant.qd[0] - motor_no_load_speed_rad_s(6.0, PRIOR)) < 1e-6
    assert abs(plant.qd[1] - motor_no_load_speed_rad_s(-3.0, PRIOR)) < 1e-6
    # Below the breakaway torque the wheel sticks.
    plant.hold_body(0.0)
    plant.step(0.5, 0.0)
    assert plant.qd[0] == 0.0
    plant.hold_body(0.0, wheels_blocked=True)
    plant.step(6.0, 6.0)
    assert plant.qd[0] == 0.0
    assert abs(plant.motor_currents_a[0] - 6.0 / PRIOR.motor_resistance) < 1e-12


def test_com_offset_tilts_the_resting_balance_point():
    offset = 0.005
    parts = PRIOR.body_parts(0.0)
    balance = -math.atan(PRIOR.chassis_mass * offset / sum(m * r for m, r, _, _, _ in parts))
    for theta, direction in ((balance + 0.01, 1.0), (balance - 0.01, -1.0)):
        plant = Plant(PRIOR.replace(chassis_com_forward_offset=offset))
        plant.set_state((0.0, 0.0, theta, 0.0), (0.0,) * 4)
        plant.step(0.0, 0.0)
        assert plant.qd[2] * direction > 0.0
    plant = Plant(PRIOR.replace(chassis_com_forward_offset=offset))
    plant.set_state((0.0, 0.0, balance, 0.0), (0.0,) * 4)
    for _ in range(20):
        plant.step(0.0, 0.0)
    assert abs(plant.q[2] - balance) < 1e-6


def test_mounting_pitch_and_offsets_reach_the_accelerometer():
    f = mounted_specific_force((0.0, 0.0, 9.81), 0.1, (0.2, -0.1, 0.3))
    assert abs(f[0] - (-9.81 * math.sin(0.1) + 0.2)) < 1e-12
    assert abs(f[2] - (9.81 * math.cos(0.1) + 0.3)) < 1e-12
    ideal = SimConfig(ideal=True)
    sim = Simulator(PRIOR.replace(imu_mounting_pitch=0.1, imu_offset_x=0.2), ideal)
    counts = sim.accel_counts()
    scale = sim.accelerometer.counts_per_g / PRIOR.gravity
    assert abs(counts[0] / scale - (-PRIOR.gravity * math.sin(0.1) + 0.2)) < 1e-9
    assert Simulator(PRIOR, ideal).accel_counts()[0] == 0.0


def test_axis_scales_reach_the_accelerometer():
    f = mounted_specific_force((1.0, 2.0, 9.81), 0.0, (0.2, 0.0, -0.1), (1.04, 0.9, 0.97))
    assert f == (1.04 * 1.0 + 0.2, 0.9 * 2.0, 0.97 * 9.81 - 0.1)
    ideal = SimConfig(ideal=True)
    scale = PRIOR.gravity / Simulator(PRIOR, ideal).accelerometer.counts_per_g
    upright = Simulator(PRIOR, ideal).accel_counts()[2] * scale
    scaled = Simulator(PRIOR.replace(imu_scale_z=0.97), ideal).accel_counts()[2] * scale
    assert abs(upright - PRIOR.gravity) < 1e-9
    assert abs(scaled - 0.97 * PRIOR.gravity) < 1e-9
