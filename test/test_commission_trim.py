"""trim recovers an injected centre-of-mass offset (with imu the mounting pitch)."""

import math

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.imu_calibration import run_imu
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.commission.trim import com_offset_m
from twowheel_ros.commission.trim import run_trim
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.model.vehicle import default_vehicle_params

PRIOR = default_vehicle_params()


def test_trim_recovers_com_offset_and_mounting_pitch():
    offset_m = 0.006
    pitch = math.radians(2.0)
    sim = PRIOR.replace(chassis_com_forward_offset=offset_m, imu_mounting_pitch=pitch)
    robot = open_sim_robot(sim)
    robot.md25.initialise(accel=ACCEL_MAX)
    robot.imu.initialise()
    robot.stepper.handshake()
    calibration, _, _ = run_imu(robot, PRIOR, Calibration())
    assert abs(calibration.mounting_pitch_rad - pitch) < math.radians(0.1)
    calibration, changes, result, lines = run_trim(robot, PRIOR, calibration, duration_s=5.0)
    moment = sum(m * r for m, r, _, _, _ in PRIOR.body_parts(0.0))
    balance_rad = -math.atan(PRIOR.chassis_mass * offset_m / moment)
    # What the controller sees is the sensor turned by pitch and trim together: that
    # rotation must put upright at the balance point to a few hundredths of a degree
    # (a 0.03 deg error already shifts the sine tracking by a few percent).
    balance_frame_error = calibration.total_pitch_rad - (balance_rad + pitch)
    assert abs(balance_frame_error) < math.radians(0.02), lines
    assert abs(calibration.tilt_trim_rad - balance_rad) < math.radians(0.1), lines
    assert abs(changes['chassis_com_forward_offset'] - offset_m) < 0.0005, lines
    assert 0.0 < result['trim_sigma_rad'] < math.radians(0.01)
    # The trim is what balancing settles at, not the mounting pitch: without the
    # pitch correction the trim would carry the pitch too.
    assert abs(calibration.tilt_trim_rad - pitch) > math.radians(2.0)


def test_com_offset_formula_inverts_the_balance_tilt():
    assert abs(com_offset_m(PRIOR, 0.0)) == 0.0
    sim = PRIOR.replace(chassis_com_forward_offset=0.004)
    moment = sum(m * r for m, r, _, _, _ in sim.body_parts(0.0))
    tilt = -math.atan(sim.chassis_mass * 0.004 / moment)
    assert abs(com_offset_m(PRIOR, tilt) - 0.004) < 1e-12
