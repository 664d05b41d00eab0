"""The nodes' device connections load calibration.yaml (calibration_file)."""

import math

import pytest

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import write_calibration
from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.ros.device_io import imu_io
from twowheel_ros.ros.device_io import md25_io


def _md25(calibration_file):
    emulator = Md25Emulator()
    values = {spec.name: spec.default for spec in md25_io.MD25_IO_PARAMS}
    values.update(transport='emulator', rate=200.0, calibration_file=calibration_file)
    return emulator, md25_io.make_connect(values, emulator)()


def test_md25_connection_applies_the_channel_map(tmp_path):
    path = tmp_path / 'calibration.yaml'
    write_calibration(Calibration(left_channel=2, invert_motor_right=True,
                                  invert_encoder_left=True), path)
    emulator, driver = _md25(str(path))
    speeds = driver.set_voltages(6.0, 3.0)
    # Left on channel 2 (+), right on channel 1 reversed (-): the registers say so,
    # and the returned speeds are per wheel, forward positive.
    assert emulator.speed_registers[0] > 127 and 0 < emulator.speed_registers[1] < 128
    assert speeds[0] > 0 and speeds[1] > 0
    assert md25_io.applied_volts(speeds, driver.battery_v)[0] == pytest.approx(6.0, abs=0.06)
    emulator.set_encoders(100, 250)
    assert driver.read_encoders() == (-250, 100)
    _, plain = _md25('')
    plain.set_voltages(6.0, 0.0)
    assert type(plain).__name__ == 'Md25Driver'


def test_imu_connection_corrects_the_reading(tmp_path):
    path = tmp_path / 'calibration.yaml'
    pitch = 0.04
    write_calibration(Calibration(axis_map=('-x', '-y', 'z'), offset_mps2=(0.2, 0.0, 0.0),
                                  mounting_pitch_rad=pitch), path)
    emulator = Sca3000Emulator('d01')
    values = {spec.name: spec.default for spec in imu_io.IMU_IO_PARAMS}
    values.update(spi_mode=0, spi_speed_hz=1000000, axis_map=['x', 'y', 'z'],
                  transport='emulator', calibration_file=str(path))
    driver = imu_io.make_connect(values, 'd01', emulator)()
    g = driver.gravity_mps2
    scale = driver.counts_per_g / g
    # Upright body: the pitched sensor reads -g sin(pitch) + offset on its x, which the
    # chip turned half a turn reports negated.
    sensor_x = -g * math.sin(pitch) + 0.2
    emulator.set_sample(round(-sensor_x * scale), 0, round(g * math.cos(pitch) * scale))
    fx, fy, fz = driver.read_accel_body_mps2()
    assert abs(math.atan2(-fx, fz)) < math.radians(0.1)


def test_a_bad_calibration_file_is_refused(tmp_path):
    path = tmp_path / 'calibration.yaml'
    path.write_text('md25: {left_channel: 7}\n')
    with pytest.raises(ValueError, match='left_channel must be 1 or 2'):
        _md25(str(path))


def test_sim_node_applies_the_accelerometer_part(tmp_path, ros_context):
    from rclpy.parameter import Parameter

    from twowheel_ros.model.vehicle import default_vehicle_params
    from twowheel_ros.ros.sim_node import SimNode
    import yaml
    vehicle = default_vehicle_params().replace(imu_offset_x=-0.3, imu_mounting_pitch=0.03)
    vehicle_path = tmp_path / 'vehicle.yaml'
    vehicle_path.write_text(yaml.safe_dump(vehicle.to_yaml_dict()))
    path = tmp_path / 'calibration.yaml'
    # The wheel and axis maps of a real robot's record must not reach the simulated one.
    write_calibration(Calibration(left_channel=2, axis_map=('-x', '-y', 'z'),
                                  offset_mps2=(-0.3, 0.0, 0.0), mounting_pitch_rad=0.03),
                      path)
    readings = []
    for calibration_file in ('', str(path)):
        node = SimNode(context=ros_context, parameter_overrides=[
            Parameter('vehicle_params_file', value=str(vehicle_path)),
            Parameter('calibration_file', value=calibration_file)])
        try:
            fx, _, fz = node._connect_imu().read_accel_body_mps2()
            readings.append(math.atan2(-fx, fz))
        finally:
            node.destroy_node()
    assert abs(readings[0]) > math.radians(2.5)
    assert abs(readings[1]) < math.radians(0.2)
