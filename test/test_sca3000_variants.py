"""The SCA3000 variant table and the modules that read it."""

import dataclasses

import pytest

from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import vehicle_params_from_dict
from twowheel_ros.sim.sensor_models import AccelerometerModel

# The datasheet figures: counts per g, -3 dB bandwidth (Hz), temperature registers.
DATASHEET = {'d01': (1333.0, 45.0, True), 'e02': (1000.0, 40.0, False),
             'e04': (500.0, 38.0, False), 'e05': (160.0, 60.0, False)}


def test_table_holds_the_datasheet_figures():
    assert variants.VARIANT_NAMES == ('d01', 'e02', 'e04', 'e05')
    for name, (counts_per_g, bandwidth_hz, temperature) in DATASHEET.items():
        part = variants.VARIANTS[name]
        assert (part.counts_per_g, part.bandwidth_hz, part.has_temperature) == \
            (counts_per_g, bandwidth_hz, temperature)
    # The D01 is sold as +-3 g; its 13-bit code reaches 3.07 g.
    assert variants.VARIANTS['d01'].range_g == pytest.approx(3.07, abs=0.005)


def test_lookup_ignores_case_and_names_the_choices():
    assert variants.variant('E05') is variants.VARIANTS['e05']
    with pytest.raises(ValueError, match='one of d01, e02, e04, e05, got .d02.'):
        variants.variant('d02')
    with pytest.raises(ValueError, match='one of'):
        variants.variant(1)


@pytest.mark.parametrize('name', variants.VARIANT_NAMES)
def test_every_reader_takes_the_table(name, monkeypatch):
    # A changed table entry reaches every reader: none keeps its own copy.
    part = dataclasses.replace(variants.VARIANTS[name], counts_per_g=777.0,
                               bandwidth_hz=12.5, has_temperature=not
                               variants.VARIANTS[name].has_temperature)
    monkeypatch.setitem(variants.VARIANTS, name, part)
    emulator = Sca3000Emulator(name)
    driver = Sca3000Driver(emulator.spi_device(), variant=name)
    model = AccelerometerModel(name, 0.0, None)
    assert emulator.counts_per_g == driver.counts_per_g == model.counts_per_g == 777.0
    assert model.bandwidth_hz == 12.5
    assert driver.has_temperature == part.has_temperature
    params = default_vehicle_params().replace(imu_variant=name)
    estimator = TiltEstimator(params, 0.005)
    assert estimator.config.accel_bandwidth_hz == 12.5
    assert estimator.config.accel_saturation_mps2 == pytest.approx(
        (variants.COUNT_MAX - 0.5) / 777.0 * params.gravity)


def test_vehicle_file_accepts_exactly_the_table():
    data = default_vehicle_params().to_yaml_dict()
    for name in variants.VARIANT_NAMES:
        data['imu']['variant'] = name.upper()
        assert vehicle_params_from_dict(data).imu_variant == name
    data['imu']['variant'] = 'e03'
    with pytest.raises(ValueError, match='imu.variant: must be one of d01, e02, e04, e05'):
        vehicle_params_from_dict(data)


def test_emulator_rates_follow_the_mode():
    emulator = Sca3000Emulator('e04')
    for mode, rate_hz in enumerate((100.0, 50.0, 400.0)):
        emulator.mode = mode
        assert emulator.sample_rate_hz == rate_hz
