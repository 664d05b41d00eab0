"""polarity and imu against miswired simulated robots, through the drivers."""

import math

import pytest

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.imu_calibration import run_imu
from twowheel_ros.commission.polarity import find_wheel_wiring
from twowheel_ros.commission.polarity import run_polarity
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.wiring import Wiring

PRIOR = default_vehicle_params()


def _robot(wiring, **vehicle):
    robot = open_sim_robot(PRIOR.replace(**vehicle), wiring)
    robot.md25.initialise(accel=ACCEL_MAX)
    robot.imu.initialise()
    robot.stepper.handshake()
    return robot


def _drive_left_forward(robot, calibration):
    """Command the left wheel forward through the calibration; return truth and counts."""
    before_true = robot.rig.true_state().q
    before = calibration.wheel_counts(*robot.md25.read_counters())
    robot.md25.set_voltages(*calibration.channel_volts(3.0, 0.0))
    robot.advance(0.5)
    robot.stop_motors()
    robot.advance(0.7)
    after_true = robot.rig.true_state().q
    after = calibration.wheel_counts(*robot.md25.read_counters())
    return ((after_true[0] - before_true[0], after_true[1] - before_true[1]),
            (after[0] - before[0], after[1] - before[1]))


@pytest.mark.parametrize('wiring', [
    Wiring(swap_channels=True),
    Wiring(invert_encoder_left=True),
    Wiring(swap_channels=True, invert_encoder_right=True, invert_motor_left=True),
])
def test_polarity_detects_and_corrects(wiring):
    robot = _robot(wiring)
    calibration, lines = find_wheel_wiring(robot)
    assert calibration.left_channel == (2 if wiring.swap_channels else 1)
    assert calibration.invert_encoder_left == wiring.invert_encoder_left
    assert calibration.invert_encoder_right == wiring.invert_encoder_right
    assert calibration.invert_motor_left == wiring.invert_motor_left
    moved_true, moved_counts = _drive_left_forward(robot, calibration)
    # Corrected: the left wheel, and only it, turns forward, and its count goes up.
    assert moved_true[0] > 0.5 and abs(moved_true[1]) < 0.05
    assert moved_counts[0] > 20 and moved_counts[1] == 0
    # Uncorrected, the same command does something else.
    robot.operator.place('stand')
    wrong_true, wrong_counts = _drive_left_forward(robot, Calibration())
    assert not (wrong_true[0] > 0.5 and wrong_counts[0] > 20 and wrong_counts[1] == 0)


def test_imu_recovers_offset_pitch_and_axis_flip():
    offsets = {'imu_offset_x': 0.25, 'imu_offset_y': -0.12, 'imu_offset_z': -0.3}
    pitch = math.radians(1.5)
    robot = _robot(Wiring(accel_axes=('-x', '-y', 'z')), imu_mounting_pitch=pitch,
                   **offsets)
    calibration, lines = run_polarity(robot, PRIOR, Calibration())
    assert calibration.axis_map == ('-x', '-y', 'z')
    calibration, fit, lines = run_imu(robot, PRIOR, calibration)
    for got, want in zip(calibration.offset_mps2, offsets.values()):
        assert abs(got - want) < 0.02
    assert abs(calibration.mounting_pitch_rad - pitch) < math.radians(0.1)
    assert fit['residual_mps2'] < 0.01
    # Corrected reading on the stand: upright, 1 g on z.
    robot.operator.place('stand')
    robot.advance(0.2)
    fx, fy, fz = calibration.correct_accel(robot.imu.read_accel_body_mps2())
    assert abs(math.atan2(-fx, fz)) < math.radians(0.3)
    assert abs(fy) < 0.05


@pytest.mark.parametrize('extra, fitted', [
    (('lying_front', 'lying_back', 'inverted'), (0, 2)),
    (('lying_front', 'lying_back'), (0,)),
])
def test_imu_recovers_scales_from_extra_poses(extra, fitted):
    scales = {'imu_scale_x': 1.04, 'imu_scale_z': 0.97}
    offsets = {'imu_offset_x': 0.25, 'imu_offset_y': -0.12, 'imu_offset_z': -0.3}
    pitch = math.radians(1.5)
    robot = _robot(Wiring(accel_axes=('-x', '-y', 'z')), imu_mounting_pitch=pitch,
                   **scales, **offsets)
    calibration, _ = run_polarity(robot, PRIOR, Calibration())
    calibration, fit, lines = run_imu(robot, PRIOR, calibration, extra_poses=extra)
    assert fit['scale_fitted'] == fitted
    assert abs(calibration.scale[0] - 1.04) < 0.002
    assert abs(calibration.offset_mps2[0] - 0.25) < 0.02
    assert abs(calibration.mounting_pitch_rad - pitch) < math.radians(0.2)
    if 2 in fitted:
        assert abs(calibration.scale[2] - 0.97) < 0.002
        assert abs(calibration.offset_mps2[2] + 0.3) < 0.02
        assert fit['residual_mps2'] < 0.01
    else:
        # The z scale is kept at the prior's 1: its 3 % error lands in the z offset.
        assert calibration.scale[2] == 1.0
        assert abs(calibration.offset_mps2[2] + 0.3) > 0.2
    assert any('scales (reading per g)' in line for line in lines)


def test_imu_without_extra_poses_keeps_the_prior_scales():
    robot = _robot(Wiring(), imu_scale_x=1.04)
    calibration, fit, lines = run_imu(robot, PRIOR.replace(imu_scale_x=1.04), Calibration())
    assert fit['scale_fitted'] == ()
    assert calibration.scale == (1.04, 1.0, 1.0)
    assert max(abs(v) for v in calibration.offset_mps2) < 0.02
    assert any('kept: needs the poses lying_front and lying_back' in line for line in lines)
