"""
Tests of twowheel_ros.model.vehicle: the default file, and every error path of the loader.

Each bad file must raise ValueError naming the file and the key (or the reason).
Files are written as JSON, which is YAML, except where YAML syntax is the point.
"""

import copy
import json
import math

import pytest

from twowheel_ros.model import vehicle as params_mod
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.model.vehicle import vehicle_params_from_dict


@pytest.fixture(scope='module')
def good():
    return default_vehicle_params().to_yaml_dict()


def _write(tmp_path, data, name='vehicle.yaml'):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return str(path)


def _expect_error(tmp_path, data, *fragments):
    path = _write(tmp_path, data)
    with pytest.raises(ValueError) as info:
        load_vehicle_params(path)
    message = str(info.value)
    assert path in message, message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_default_file_has_model_md_values():
    p = default_vehicle_params()
    assert p.source == default_vehicle_params_path()
    assert (p.wheel_radius, p.wheel_track, p.wheel_mass) == (0.05, 0.20, 0.14)
    assert (p.motor_resistance, p.motor_torque_constant, p.motor_back_emf_constant) == \
        (7.1, 0.486, 0.486)
    assert (p.motor_rotor_inertia, p.motor_viscous_friction, p.motor_coulomb_friction) == \
        (3.65e-4, 9.31e-4, 0.0746)
    assert (p.payload_mass, p.actuator_stroke, p.actuator_thrust_limit) == (0.5, 0.048, 13.3)
    assert p.step_length_m == pytest.approx(0.0254e-3)
    assert p.stroke_steps == 1889  # floor(48 / 0.0254)
    assert p.vehicle_mass_kg == pytest.approx(2.73)
    assert p.body_com_height_m(0.0) == pytest.approx(0.264 / 2.45)
    assert p.imu_variant == 'd01' and p.imu_noise_counts == 3.0
    assert p.wheel_encoder_counts_per_rev == 360
    assert p.encoder_count_rad == pytest.approx(math.radians(1.0))
    assert p.encoder_counts_per_rad * p.encoder_count_rad == pytest.approx(1.0)


def test_default_file_marks_assumed_values():
    # doc/model.md: every assumed value says so next to it.
    with open(default_vehicle_params_path(), encoding='utf-8') as stream:
        lines = stream.read().splitlines()
    sections = {}
    section = None
    for line in lines:
        if line and not line.startswith((' ', '#')):
            section = line.rstrip(':')
        elif line.startswith('  ') and ':' in line:
            sections.setdefault(section, []).append(line)
    for name in ('chassis', 'lower', 'upper', 'payload'):
        for line in sections[name]:
            assert 'ASSUMED' in line, line
    assert 'ASSUMED' not in ''.join(sections['wheel'][:1])  # the radius is the paper's


def test_round_trip_through_a_file(tmp_path, good):
    p = load_vehicle_params(_write(tmp_path, good))
    assert p.replace(source='x') == default_vehicle_params().replace(source='x')


def test_missing_key(tmp_path, good):
    data = copy.deepcopy(good)
    del data['motor']['torque_constant']
    _expect_error(tmp_path, data, 'missing required key motor.torque_constant')
    data = copy.deepcopy(good)
    del data['ground']
    _expect_error(tmp_path, data, 'missing required key ground.gravity')


def test_unknown_key_and_section(tmp_path, good):
    data = copy.deepcopy(good)
    data['wheel']['raduis'] = 0.05
    _expect_error(tmp_path, data, 'unknown key wheel.raduis')
    data = copy.deepcopy(good)
    data['wheels'] = {'radius': 0.05}
    _expect_error(tmp_path, data, "unknown section 'wheels'")


@pytest.mark.parametrize('section, key, value, fragment', [
    ('wheel', 'radius', '0.05', 'must be a number, got str'),
    ('wheel', 'mass', True, 'must be a number, got bool'),
    ('motor', 'resistance', [7.1], 'must be a number, got list'),
    ('chassis', 'mass', None, 'must be a number, got NoneType'),
    ('actuator', 'steps_per_rev', 48.0, 'must be an integer, got float'),
    ('actuator', 'steps_per_rev', True, 'must be an integer, got bool'),
    ('actuator', 'steps_per_rev', 0, 'must be positive, got 0'),
    ('wheel', 'encoder_counts_per_rev', 360.0, 'must be an integer, got float'),
    ('wheel', 'encoder_counts_per_rev', -360, 'must be positive, got -360'),
    ('imu', 'variant', 'd02', 'must be one of d01, e02, e04, e05'),
    ('imu', 'variant', 1, 'must be one of'),
])
def test_wrong_type(tmp_path, good, section, key, value, fragment):
    data = copy.deepcopy(good)
    data[section][key] = value
    _expect_error(tmp_path, data, f'{section}.{key}', fragment)


@pytest.mark.parametrize('section, key', [
    ('wheel', 'radius'), ('wheel', 'mass'), ('wheel', 'spin_inertia'),
    ('chassis', 'pitch_inertia'), ('lower', 'half_length'), ('payload', 'mass'),
    ('upper', 'axial_inertia'), ('motor', 'resistance'), ('ground', 'gravity'),
    ('aux_wheels', 'horizontal_offset'), ('imu', 'height'), ('actuator', 'lead'),
])
@pytest.mark.parametrize('value', [0.0, -0.1])
def test_non_positive_mass_length_inertia(tmp_path, good, section, key, value):
    data = copy.deepcopy(good)
    data[section][key] = value
    _expect_error(tmp_path, data, f'{section}.{key}', 'must be positive')


@pytest.mark.parametrize('section, key', [
    ('motor', 'viscous_friction'), ('motor', 'coulomb_friction'),
    ('ground', 'yaw_viscous'), ('ground', 'yaw_coulomb'), ('imu', 'noise_counts'),
])
def test_negative_friction_and_noise(tmp_path, good, section, key):
    data = copy.deepcopy(good)
    data[section][key] = 0.0
    load_vehicle_params(_write(tmp_path, data))  # zero is allowed: frictionless
    data[section][key] = -1e-3
    _expect_error(tmp_path, data, f'{section}.{key}', 'must not be negative')


def test_non_finite_values(tmp_path, good):
    # YAML spellings of infinity and NaN reach the loader as floats.
    text = json.dumps(good).replace('"gravity": 9.81', '"gravity": .inf')
    path = tmp_path / 'inf.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=r'ground\.gravity: must be finite'):
        load_vehicle_params(str(path))
    text = json.dumps(good).replace('"vertical_offset": 0.0', '"vertical_offset": .nan')
    path.write_text(text)
    with pytest.raises(ValueError, match=r'aux_wheels\.vertical_offset: must be finite'):
        load_vehicle_params(str(path))


def test_stroke_outside_the_travel(tmp_path, good):
    data = copy.deepcopy(good)
    data['actuator']['stroke'] = 0.05
    _expect_error(tmp_path, data, 'actuator.stroke', 'outside the actuator travel')
    data['actuator']['stroke'] = 0.0
    _expect_error(tmp_path, data, 'actuator.stroke', 'must be positive')
    data['actuator']['stroke'] = 1e-6  # shorter than one 25.4 um step
    _expect_error(tmp_path, data, 'actuator.stroke is shorter than one step')


def test_roller_not_smaller_than_the_wheel(tmp_path, good):
    data = copy.deepcopy(good)
    data['aux_wheels']['radius'] = 0.05
    _expect_error(tmp_path, data, 'aux_wheels.radius', 'must be smaller than wheel.radius')


def test_negative_vertical_offset_is_allowed(tmp_path, good):
    data = copy.deepcopy(good)
    data['aux_wheels']['vertical_offset'] = -0.01
    assert load_vehicle_params(_write(tmp_path, data)).aux_wheel_vertical_offset == -0.01


def test_optional_keys_default_and_variant_case(tmp_path, good):
    data = copy.deepcopy(good)
    del data['imu']['variant']
    del data['imu']['noise_counts']
    p = load_vehicle_params(_write(tmp_path, data))
    assert (p.imu_variant, p.imu_noise_counts) == ('d01', 3.0)
    data['imu']['variant'] = 'E05'
    assert load_vehicle_params(_write(tmp_path, data)).imu_variant == 'e05'


def test_file_level_problems(tmp_path):
    with pytest.raises(ValueError, match='cannot read vehicle file'):
        load_vehicle_params(str(tmp_path / 'absent.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('wheel: [radius: 0.05\n')
    with pytest.raises(ValueError, match='not valid YAML') as info:
        load_vehicle_params(str(bad))
    assert str(bad) in str(info.value)
    bad.write_text('')
    with pytest.raises(ValueError, match='must be a mapping of sections, got NoneType'):
        load_vehicle_params(str(bad))
    bad.write_text('- 1\n- 2\n')
    with pytest.raises(ValueError, match='must be a mapping of sections, got list'):
        load_vehicle_params(str(bad))
    bad.write_text('wheel: 0.05\n')
    with pytest.raises(ValueError, match="section 'wheel' must be a mapping, got float"):
        load_vehicle_params(str(bad))


def test_from_dict_names_its_source(good):
    data = copy.deepcopy(good)
    data['wheel']['track'] = -1.0
    with pytest.raises(ValueError, match=r'^robot-7: wheel\.track: must be positive'):
        vehicle_params_from_dict(data, source='robot-7')


def test_replace_validates_again():
    p = default_vehicle_params()
    assert p.replace(payload_mass=1.3).payload_mass == 1.3
    with pytest.raises(ValueError, match='payload.mass: must be positive'):
        p.replace(payload_mass=-1.0)
    with pytest.raises(ValueError, match='actuator.stroke'):
        p.replace(actuator_stroke=0.1)
    assert math.isclose(params_mod.ACTUATOR_TRAVEL_M, 0.048)


def test_exponent_floats_without_a_dot_are_numbers(tmp_path, good):
    # PyYAML alone (YAML 1.1) reads 2e-5 as a string; the loader reads it as YAML 1.2
    # does. A quoted '2e-5' stays a string and is refused.
    text = json.dumps(good).replace('"pitch_inertia": 2e-05', '"pitch_inertia": 2e-5')
    assert '2e-5' in text
    path = tmp_path / 'exp.yaml'
    path.write_text(text)
    assert load_vehicle_params(str(path)).actuator_pitch_inertia == 2e-5
    path.write_text(text.replace('2e-5', '"2e-5"'))
    with pytest.raises(ValueError, match=r'actuator\.pitch_inertia: must be a number, got str'):
        load_vehicle_params(str(path))
