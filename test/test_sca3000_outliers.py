"""Stuck data registers and accelerometer outliers: found by default and reported."""

import pytest

from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.devices.sca3000 import driver as sca3000
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.devices.sca3000.plausibility import AccelOutlierCheck
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros.device_io.imu_io import IMU_IO_PARAMS
from twowheel_ros.ros.device_io.imu_io import ImuIo
from twowheel_ros.ros.device_io.imu_io import make_connect
from twowheel_ros.ros.infra import conversions

G = 9.80665


def _rig():
    emulator = Sca3000Emulator('d01')
    emulator.set_sample(3, -2, round(emulator.counts_per_g))
    driver = Sca3000Driver(emulator.spi_device(), variant='d01')
    driver.initialise()
    return emulator, driver


def test_stuck_data_registers_are_found_with_the_default_settings():
    emulator, driver = _rig()
    emulator.set_stuck(True)
    for _ in range(sca3000.DEFAULT_STUCK_LIMIT - 1):
        driver.read_accel_counts()
    with pytest.raises(sca3000.Sca3000StuckError, match='data path stuck'):
        driver.read_accel_counts()


def test_outliers_by_magnitude_and_by_jump():
    check = AccelOutlierCheck(1.0, 1.0, G)
    assert not check.update((0.0, 0.0, G))
    assert not check.update((0.5 * G, 0.0, G))
    assert check.update((2.3 * G, 0.0, G)) and '|f|' in check.last_outlier
    assert not check.update((1.5 * G, 0.0, G))
    # |f| 1.0 g on both, but 2 g apart in one sample: no motion of the body does that.
    assert check.update((-G, 0.0, 0.0)) and 'jump' in check.last_outlier
    assert check.outliers == 2
    off = AccelOutlierCheck(0.0, 0.0, G)
    assert not any(off.update((s * 3 * G, 0.0, G)) for s in (1, -1, 1))


def _imu(node, driver):
    params = default_vehicle_params()
    settings = {spec.name: spec.default for spec in IMU_IO_PARAMS}
    io = ImuIo(node, lambda: driver, TiltEstimator(params, 0.005), settings, 'test')
    io.start(0.0)
    return io


def test_imu_io_counts_spikes_and_reports_them(fake_node):
    emulator, driver = _rig()
    io = _imu(fake_node, driver)
    one_g = round(emulator.counts_per_g)
    for k in range(41):
        x = 3 + (k % 2) + (3000 if k % 10 == 9 else 0)
        emulator.set_sample(x, -2, one_g)
        assert io.read_accel(0.005 * k) is not None
    # Each spike is an outlier by magnitude; the sample after it by its jump back.
    assert io.outlier_check.outliers == 8
    status = io.diagnostic(0.2)
    assert status.level == conversions.DIAG_WARN and 'outliers' in status.message
    assert {v.key: v.value for v in status.values}['accel_outliers'] == '8'
    assert any('SCA3000 outlier' in line for line in fake_node.logger.lines)
    assert io.diagnostic(0.2 + 11.0).level == conversions.DIAG_OK


def test_stuck_limit_one_is_refused_at_configuration():
    values = {spec.name: spec.default for spec in IMU_IO_PARAMS}
    values.update(stuck_limit=1, spi_speed_hz=500_000)
    with pytest.raises(ValueError, match='stuck_limit'):
        make_connect(values, 'd01')


def _recording_connect(emulator, delays):
    """Return an ImuIo connect on `emulator` that appends each start-up delay it is given."""
    def connect(startup_delay_s=None):
        delays.append(startup_delay_s)
        driver = Sca3000Driver(emulator.spi_device(), variant='d01', sleep=lambda s: None)
        driver.initialise(startup_delay_s=startup_delay_s, check_at_rest=False)
        return driver
    return connect


def test_a_short_miso_dropout_is_back_in_the_estimate_on_the_first_sample_after_it(fake_node):
    emulator = Sca3000Emulator('d01')
    emulator.set_sample(3, -2, round(emulator.counts_per_g))
    delays = []
    connect = _recording_connect(emulator, delays)

    params = default_vehicle_params()
    settings = {spec.name: spec.default for spec in IMU_IO_PARAMS}
    io = ImuIo(fake_node, connect, TiltEstimator(params, 0.005), settings, 'test')
    io.start(0.0)
    emulator.set_miso(0xFF)
    for k in range(1, 41):
        assert io.read_accel(0.005 * k) is None
    assert io.faulted
    emulator.set_miso(None)
    assert io.read_accel(0.205) is not None and not io.faulted
    assert any('retrying every sample for 0.5 s' in line for line in fake_node.logger.lines)
    # Every try in the fault skipped the start-up delay; 1 s reconnects would miss it.
    assert len(delays) > 30 and set(delays[1:]) == {0.0}
    # Past quick_reconnect_time only every reconnect_period.
    delays.clear()
    emulator.set_miso(0xFF)
    for k in range(1, 401):
        io.read_accel(0.205 + 0.005 * k)
    assert 100 < len(delays) < 103


def test_stuck_registers_get_no_quick_reconnect_that_would_fuse_them_again(fake_node):
    emulator, _ = _rig()
    connects = []
    connect = _recording_connect(emulator, connects)

    settings = {spec.name: spec.default for spec in IMU_IO_PARAMS}
    io = ImuIo(fake_node, connect, TiltEstimator(default_vehicle_params(), 0.005), settings,
               'test')
    io.start(0.0)
    emulator.set_stuck(True)
    used = [io.read_accel(0.005 * k) is not None for k in range(1, 101)]
    # The stuck samples before the check fires, then nothing until reconnect_period.
    assert used[:sca3000.DEFAULT_STUCK_LIMIT - 1] == [True] * (sca3000.DEFAULT_STUCK_LIMIT - 1)
    assert not any(used[sca3000.DEFAULT_STUCK_LIMIT:]) and io.faulted
    assert len(connects) == 1
    assert any('retrying every 1.00 s' in line for line in fake_node.logger.lines)
