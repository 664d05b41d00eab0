"""
Vehicle parameters: the schema of config/vehicle.yaml, its loader and validator.

The vehicle file is the one source of truth for the physical parameters: the
simulator, the tilt estimator and the gain design all take a `VehicleParams`
built here. Nothing silently defaults: a missing key, a wrong type, an unknown
key (a typo), a non-positive mass, length or inertia, or a stroke outside the
actuator's travel raises `ValueError` naming the key and the file.
"""

import dataclasses
import math
import os
import re

from twowheel_ros.devices.sca3000.variants import VARIANT_NAMES
from twowheel_ros.model import kinematics
import yaml

# The linear actuator of the rig has 48 mm of travel; a longer stroke cannot be real.
ACTUATOR_TRAVEL_M = 0.048


class _VehicleYamlLoader(yaml.SafeLoader):
    """
    SafeLoader that reads exponent floats without a dot (1e-4) as numbers.

    PyYAML follows YAML 1.1, where `1e-4` is a string; YAML 1.2 and every other
    tool read it as a float, so a hand-written inertia would otherwise be refused.
    """


_VehicleYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$'),
    list('-+0123456789'))

# (yaml section, yaml key, attribute, kind). Kinds: 'pos' > 0, 'nonneg' >= 0,
# 'real' any finite, 'int' positive integer, 'stroke', 'variant'.
_SCHEMA = (
    ('wheel', 'radius', 'wheel_radius', 'pos'),
    ('wheel', 'track', 'wheel_track', 'pos'),
    ('wheel', 'mass', 'wheel_mass', 'pos'),
    ('wheel', 'spin_inertia', 'wheel_spin_inertia', 'pos'),
    ('wheel', 'diametral_inertia', 'wheel_diametral_inertia', 'pos'),
    ('wheel', 'encoder_counts_per_rev', 'wheel_encoder_counts_per_rev', 'int'),
    ('motor', 'resistance', 'motor_resistance', 'pos'),
    ('motor', 'torque_constant', 'motor_torque_constant', 'pos'),
    ('motor', 'back_emf_constant', 'motor_back_emf_constant', 'pos'),
    ('motor', 'rotor_inertia', 'motor_rotor_inertia', 'pos'),
    ('motor', 'viscous_friction', 'motor_viscous_friction', 'nonneg'),
    ('motor', 'coulomb_friction', 'motor_coulomb_friction', 'nonneg'),
    ('motor', 'battery_voltage', 'motor_battery_voltage', 'pos'),
    ('chassis', 'mass', 'chassis_mass', 'pos'),
    ('chassis', 'com_height', 'chassis_com_height', 'pos'),
    ('chassis', 'pitch_inertia', 'chassis_pitch_inertia', 'pos'),
    ('chassis', 'axial_inertia', 'chassis_axial_inertia', 'pos'),
    ('lower', 'mass', 'lower_mass', 'pos'),
    ('lower', 'half_length', 'lower_half_length', 'pos'),
    ('lower', 'pitch_inertia', 'lower_pitch_inertia', 'pos'),
    ('lower', 'axial_inertia', 'lower_axial_inertia', 'pos'),
    ('actuator', 'mass', 'actuator_mass', 'pos'),
    ('actuator', 'pitch_inertia', 'actuator_pitch_inertia', 'pos'),
    ('actuator', 'axial_inertia', 'actuator_axial_inertia', 'pos'),
    ('actuator', 'stroke', 'actuator_stroke', 'stroke'),
    ('actuator', 'thrust_limit', 'actuator_thrust_limit', 'pos'),
    ('actuator', 'lead', 'actuator_lead', 'pos'),
    ('actuator', 'steps_per_rev', 'actuator_steps_per_rev', 'int'),
    ('actuator', 'max_step_rate', 'actuator_max_step_rate', 'pos'),
    ('upper', 'mass', 'upper_mass', 'pos'),
    ('upper', 'half_length', 'upper_half_length', 'pos'),
    ('upper', 'pitch_inertia', 'upper_pitch_inertia', 'pos'),
    ('upper', 'axial_inertia', 'upper_axial_inertia', 'pos'),
    ('payload', 'mass', 'payload_mass', 'pos'),
    ('payload', 'pitch_inertia', 'payload_pitch_inertia', 'pos'),
    ('payload', 'axial_inertia', 'payload_axial_inertia', 'pos'),
    ('ground', 'gravity', 'gravity', 'pos'),
    ('ground', 'yaw_viscous', 'yaw_viscous', 'nonneg'),
    ('ground', 'yaw_coulomb', 'yaw_coulomb', 'nonneg'),
    ('aux_wheels', 'radius', 'aux_wheel_radius', 'pos'),
    ('aux_wheels', 'horizontal_offset', 'aux_wheel_horizontal_offset', 'pos'),
    ('aux_wheels', 'vertical_offset', 'aux_wheel_vertical_offset', 'real'),
    ('imu', 'height', 'imu_height', 'pos'),
)

# Optional keys and the value used when they are absent (documented in the schema).
_OPTIONAL = (
    ('imu', 'variant', 'imu_variant', 'variant', 'd01'),
    ('imu', 'noise_counts', 'imu_noise_counts', 'nonneg', 3.0),
    ('imu', 'mounting_pitch', 'imu_mounting_pitch', 'real', 0.0),
    ('imu', 'offset_x', 'imu_offset_x', 'real', 0.0),
    ('imu', 'offset_y', 'imu_offset_y', 'real', 0.0),
    ('imu', 'offset_z', 'imu_offset_z', 'real', 0.0),
    ('imu', 'scale_x', 'imu_scale_x', 'pos', 1.0),
    ('imu', 'scale_y', 'imu_scale_y', 'pos', 1.0),
    ('imu', 'scale_z', 'imu_scale_z', 'pos', 1.0),
    ('chassis', 'com_forward_offset', 'chassis_com_forward_offset', 'real', 0.0),
)


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    """
    Physical parameters of the vehicle, SI units, flat attribute names.

    Attribute names are `<section>_<key>` of the YAML file (for example
    `wheel_radius` is `wheel.radius`, in m; `wheel_encoder_counts_per_rev` is the
    encoder counts per wheel revolution the MD25 reports), except `gravity`, `yaw_viscous`,
    `yaw_coulomb` (section `ground`) and `aux_wheel_*` (section `aux_wheels`).

    Optional imperfections, zero on an ideal build: `imu_mounting_pitch` (rad) is the
    accelerometer's pitch on the body about +y, positive in the sense of the tilt (the
    sensor reads the tilt plus this angle); `imu_offset_x/y/z` (m/s^2) are the biases
    each sensor axis adds to its reading; `imu_scale_x/y/z` (1 = the part's nominal
    counts per g) are each sensor axis's reading per unit of the specific force along
    it; `chassis_com_forward_offset` (m) is how far
    the chassis centre of mass sits ahead of the body axis (+x), which makes the body
    balance leaning back.
    """

    wheel_radius: float
    wheel_track: float
    wheel_mass: float
    wheel_spin_inertia: float
    wheel_diametral_inertia: float
    wheel_encoder_counts_per_rev: int
    motor_resistance: float
    motor_torque_constant: float
    motor_back_emf_constant: float
    motor_rotor_inertia: float
    motor_viscous_friction: float
    motor_coulomb_friction: float
    motor_battery_voltage: float
    chassis_mass: float
    chassis_com_height: float
    chassis_pitch_inertia: float
    chassis_axial_inertia: float
    lower_mass: float
    lower_half_length: float
    lower_pitch_inertia: float
    lower_axial_inertia: float
    actuator_mass: float
    actuator_pitch_inertia: float
    actuator_axial_inertia: float
    actuator_stroke: float
    actuator_thrust_limit: float
    actuator_lead: float
    actuator_steps_per_rev: int
    actuator_max_step_rate: float
    upper_mass: float
    upper_half_length: float
    upper_pitch_inertia: float
    upper_axial_inertia: float
    payload_mass: float
    payload_pitch_inertia: float
    payload_axial_inertia: float
    gravity: float
    yaw_viscous: float
    yaw_coulomb: float
    aux_wheel_radius: float
    aux_wheel_horizontal_offset: float
    aux_wheel_vertical_offset: float
    imu_height: float
    imu_variant: str = 'd01'
    imu_noise_counts: float = 3.0
    imu_mounting_pitch: float = 0.0
    imu_offset_x: float = 0.0
    imu_offset_y: float = 0.0
    imu_offset_z: float = 0.0
    imu_scale_x: float = 1.0
    imu_scale_y: float = 1.0
    imu_scale_z: float = 1.0
    chassis_com_forward_offset: float = 0.0
    source: str = '<defaults>'

    @property
    def encoder_count_rad(self):
        """Wheel angle of one encoder count, rad (2 pi / counts per revolution)."""
        return kinematics.encoder_count_rad(self.wheel_encoder_counts_per_rev)

    @property
    def encoder_counts_per_rad(self):
        """Return the encoder counts per radian of wheel angle (counts per rev / 2 pi)."""
        return kinematics.encoder_counts_per_rad(self.wheel_encoder_counts_per_rev)

    @property
    def step_length_m(self):
        """Payload travel per actuator step, m (lead / steps per revolution)."""
        return self.actuator_lead / self.actuator_steps_per_rev

    @property
    def stroke_steps(self):
        """Whole actuator steps in the stroke."""
        return int(math.floor(self.actuator_stroke / self.step_length_m + 1e-9))

    def body_parts(self, payload_q_m):
        """
        Return the body parts as (mass_kg, r_m, pitch_inertia, axial_inertia, moves).

        r is the distance of each part's centre of mass from the axle along the body
        axis at payload stroke `payload_q_m`; `moves` is True for the two parts that
        the actuator slides (their r' equals Q').
        """
        ll = self.lower_half_length
        lu = self.upper_half_length
        q = payload_q_m
        return (
            (self.chassis_mass, self.chassis_com_height, self.chassis_pitch_inertia,
             self.chassis_axial_inertia, False),
            (self.lower_mass, ll, self.lower_pitch_inertia, self.lower_axial_inertia, False),
            (self.actuator_mass, 2.0 * ll, self.actuator_pitch_inertia,
             self.actuator_axial_inertia, False),
            (self.upper_mass, 2.0 * ll + lu + q, self.upper_pitch_inertia,
             self.upper_axial_inertia, True),
            (self.payload_mass, 2.0 * ll + 2.0 * lu + q, self.payload_pitch_inertia,
             self.payload_axial_inertia, True),
        )

    @property
    def body_mass_kg(self):
        """Mass of the intermediate body (every part but the wheels), kg."""
        return sum(part[0] for part in self.body_parts(0.0))

    @property
    def vehicle_mass_kg(self):
        """Whole vehicle mass: body plus both wheels, kg."""
        return self.body_mass_kg + 2.0 * self.wheel_mass

    def body_com_height_m(self, payload_q_m):
        """Body centre-of-mass distance from the axle Lg at stroke Q, m."""
        parts = self.body_parts(payload_q_m)
        return sum(m * r for m, r, _, _, _ in parts) / sum(m for m, _, _, _, _ in parts)

    def replace(self, **changes):
        """Return a copy with some attributes changed, validated again."""
        new = dataclasses.replace(self, **changes)
        _validate(new, new.source)
        return new

    def to_yaml_dict(self):
        """Return the nested dict form of config/vehicle.yaml."""
        out = {}
        for section, key, attr, _ in _SCHEMA:
            out.setdefault(section, {})[key] = getattr(self, attr)
        for section, key, attr, _, _ in _OPTIONAL:
            out.setdefault(section, {})[key] = getattr(self, attr)
        return out


def yaml_key_of(attr):
    """Return the (section, key) of the vehicle file that holds attribute `attr`."""
    for section, key, name, *_ in _SCHEMA + _OPTIONAL:
        if name == attr:
            return section, key
    raise KeyError(f'no vehicle file key holds {attr!r}')


def _check_value(value, kind, where):
    if kind == 'variant':
        if not isinstance(value, str) or value.lower() not in VARIANT_NAMES:
            raise ValueError(f'{where}: must be one of {", ".join(VARIANT_NAMES)}, got {value!r}')
        return value.lower()
    if kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f'{where}: must be an integer, got {type(value).__name__} '
                             f'{value!r}')
        if value <= 0:
            raise ValueError(f'{where}: must be positive, got {value}')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{where}: must be a number, got {type(value).__name__} {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{where}: must be finite, got {value}')
    if kind in ('pos', 'stroke') and value <= 0.0:
        raise ValueError(f'{where}: must be positive, got {value}')
    if kind == 'nonneg' and value < 0.0:
        raise ValueError(f'{where}: must not be negative, got {value}')
    if kind == 'stroke' and value > ACTUATOR_TRAVEL_M + 1e-12:
        raise ValueError(f'{where}: {value} m is outside the actuator travel '
                         f'(0, {ACTUATOR_TRAVEL_M}] m')
    return value


def _validate(params, path):
    for section, key, attr, kind in _SCHEMA:
        _check_value(getattr(params, attr), kind, f'{path}: {section}.{key}')
    for section, key, attr, kind, _ in _OPTIONAL:
        _check_value(getattr(params, attr), kind, f'{path}: {section}.{key}')
    if params.aux_wheel_radius >= params.wheel_radius:
        raise ValueError(f'{path}: aux_wheels.radius ({params.aux_wheel_radius} m) must be '
                         f'smaller than wheel.radius ({params.wheel_radius} m)')
    if params.stroke_steps < 1:
        raise ValueError(f'{path}: actuator.stroke is shorter than one step '
                         f'({params.step_length_m} m)')


def vehicle_params_from_dict(data, source='<dict>'):
    """Build and validate `VehicleParams` from the nested dict of a vehicle file."""
    if not isinstance(data, dict):
        raise ValueError(f'{source}: a vehicle file must be a mapping of sections, '
                         f'got {type(data).__name__}')
    known_sections = {s for s, _, _, _ in _SCHEMA} | {s for s, _, _, _, _ in _OPTIONAL}
    for section in data:
        if section not in known_sections:
            raise ValueError(f'{source}: unknown section {section!r} '
                             f'(known: {", ".join(sorted(known_sections))})')
        if not isinstance(data[section], dict):
            raise ValueError(f'{source}: section {section!r} must be a mapping, '
                             f'got {type(data[section]).__name__}')
    known_keys = {(s, k) for s, k, _, _ in _SCHEMA} | {(s, k) for s, k, _, _, _ in _OPTIONAL}
    for section, values in data.items():
        for key in values:
            if (section, key) not in known_keys:
                raise ValueError(f'{source}: unknown key {section}.{key}')
    kwargs = {'source': source}
    for section, key, attr, kind in _SCHEMA:
        if key not in data.get(section, {}):
            raise ValueError(f'{source}: missing required key {section}.{key}')
        kwargs[attr] = _check_value(data[section][key], kind, f'{source}: {section}.{key}')
    for section, key, attr, kind, default in _OPTIONAL:
        value = data.get(section, {}).get(key, default)
        kwargs[attr] = _check_value(value, kind, f'{source}: {section}.{key}')
    params = VehicleParams(**kwargs)
    _validate(params, source)
    return params


def load_vehicle_params(path):
    """Load and validate a vehicle parameter file (config/vehicle.yaml schema)."""
    path = os.fspath(path)
    try:
        with open(path, 'r', encoding='utf-8') as stream:
            data = yaml.load(stream, Loader=_VehicleYamlLoader)
    except OSError as err:
        raise ValueError(f'{path}: cannot read vehicle file: {err.strerror}') from err
    except yaml.YAMLError as err:
        raise ValueError(f'{path}: not valid YAML: {err}') from err
    return vehicle_params_from_dict(data, source=path)


# The source checkout: twowheel_ros/model/vehicle.py is two folders below it.
_REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def default_vehicle_params_path():
    """Return the path of the default vehicle file: installed share/ first, then the repo."""
    try:
        from ament_index_python.packages import get_package_share_directory
        from ament_index_python.packages import PackageNotFoundError
    except ImportError:
        get_package_share_directory = None
    if get_package_share_directory is not None:
        try:
            share = get_package_share_directory('twowheel_ros')
            candidate = os.path.join(share, 'config', 'vehicle.yaml')
            if os.path.isfile(candidate):
                return candidate
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            # Not installed through ament (pip route or a source checkout).
            pass
    return os.path.join(_REPO_ROOT, 'config', 'vehicle.yaml')


def default_vehicle_params():
    """Load the default vehicle file."""
    return load_vehicle_params(default_vehicle_params_path())
