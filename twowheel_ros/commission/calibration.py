"""
The calibration record (`calibration.yaml`) and how it corrects the drivers' readings.

What the commissioning steps measure about one built robot, beside its physics (which
goes to the vehicle file), and what the nodes load at start (`calibration_file`):

    md25:       left_channel (1 or 2: the MD25 motor and encoder connector of the
                left wheel), invert_motor_left/right (a positive voltage turns that
                wheel backward), invert_encoder_left/right (it counts down forward)
    imu:        axis_map (the driver's: for body x, y, z the chip axis along it),
                offset_mps2 [x, y, z] (bias of each axis, sensor frame, after the
                axis map), scale [x, y, z] (each sensor axis's reading per unit of
                the specific force along it, 1 = the part's nominal counts per g),
                mounting_pitch_rad (the sensor's pitch on the body)
    balance:    tilt_trim_rad (the tilt, as the corrected sensor sees it, at which the
                body balances: the controller's upright)

Every section and key is optional; a missing one means "as built correctly". An
unknown key or a wrong type is refused with the key's name.
"""

import dataclasses
import math
import os

from twowheel_ros.devices.sca3000.driver import parse_axis_map
import yaml


@dataclasses.dataclass(frozen=True)
class Calibration:
    """One robot's calibration; the defaults are a correctly built robot."""

    left_channel: int = 1
    invert_motor_left: bool = False
    invert_motor_right: bool = False
    invert_encoder_left: bool = False
    invert_encoder_right: bool = False
    axis_map: tuple = ('x', 'y', 'z')
    offset_mps2: tuple = (0.0, 0.0, 0.0)
    scale: tuple = (1.0, 1.0, 1.0)
    mounting_pitch_rad: float = 0.0
    tilt_trim_rad: float = 0.0

    def __post_init__(self):
        """Validate every field (ValueError naming it)."""
        if self.left_channel not in (1, 2) or isinstance(self.left_channel, bool):
            raise ValueError(f'md25.left_channel must be 1 or 2, got {self.left_channel!r}')
        for name in ('invert_motor_left', 'invert_motor_right', 'invert_encoder_left',
                     'invert_encoder_right'):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f'md25.{name} must be true or false, got '
                                 f'{getattr(self, name)!r}')
        object.__setattr__(self, 'axis_map', tuple(str(a) for a in self.axis_map))
        parse_axis_map(self.axis_map)
        offsets = tuple(self.offset_mps2)
        if len(offsets) != 3 or not all(_finite(v) for v in offsets):
            raise ValueError(f'imu.offset_mps2 must be three finite numbers, got {offsets!r}')
        object.__setattr__(self, 'offset_mps2', tuple(float(v) for v in offsets))
        scale = tuple(self.scale)
        if len(scale) != 3 or not all(_finite(v) and 0.5 <= v <= 2.0 for v in scale):
            raise ValueError(f'imu.scale must be three numbers within 0.5..2, got {scale!r}')
        object.__setattr__(self, 'scale', tuple(float(v) for v in scale))
        for name in ('mounting_pitch_rad', 'tilt_trim_rad'):
            value = getattr(self, name)
            if not _finite(value) or abs(value) > math.radians(45.0):
                raise ValueError(f'{name} must be a finite angle within 45 deg, got {value!r}')
            object.__setattr__(self, name, float(value))

    def replace(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- the MD25 side ----------------------------------------------------------------
    def channel_volts(self, left_v, right_v):
        """Return the MD25 (motor 1, motor 2) volts that drive the wheels (left, right)."""
        left_v = -left_v if self.invert_motor_left else left_v
        right_v = -right_v if self.invert_motor_right else right_v
        return (left_v, right_v) if self.left_channel == 1 else (right_v, left_v)

    def wheel_counts(self, enc1, enc2):
        """Return the (left, right) counts, + forward, from MD25 encoders 1 and 2."""
        left, right = (enc1, enc2) if self.left_channel == 1 else (enc2, enc1)
        return (-left if self.invert_encoder_left else left,
                -right if self.invert_encoder_right else right)

    def wheel_currents(self, current_1, current_2):
        """Return the (left, right) motor currents from MD25 channels 1 and 2."""
        return (current_1, current_2) if self.left_channel == 1 else (current_2, current_1)

    # -- the accelerometer side -------------------------------------------------------
    @property
    def total_pitch_rad(self):
        """Return the rotation from the sensor to the balance frame (mounting + trim)."""
        return self.mounting_pitch_rad + self.tilt_trim_rad

    def correct_accel(self, sensor_mps2, trim=True):
        """
        Return the body-frame specific force from the axis-mapped sensor reading.

        Subtracts the offsets, divides by the scales and turns the reading back by the
        mounting pitch (and the trim, with `trim`), so that the balance point reads as
        upright.
        """
        x, y, z = ((v - o) / k for v, o, k in zip(sensor_mps2, self.offset_mps2, self.scale))
        pitch = self.total_pitch_rad if trim else self.mounting_pitch_rad
        s = math.sin(pitch)
        c = math.cos(pitch)
        return (x * c + z * s, y, -x * s + z * c)

    # -- the file ---------------------------------------------------------------------
    def to_yaml_dict(self):
        """Return the nested dict of calibration.yaml."""
        return {
            'md25': {'left_channel': self.left_channel,
                     'invert_motor_left': self.invert_motor_left,
                     'invert_motor_right': self.invert_motor_right,
                     'invert_encoder_left': self.invert_encoder_left,
                     'invert_encoder_right': self.invert_encoder_right},
            'imu': {'axis_map': list(self.axis_map),
                    'offset_mps2': [round(v, 6) for v in self.offset_mps2],
                    'scale': [round(v, 6) for v in self.scale],
                    'mounting_pitch_rad': round(self.mounting_pitch_rad, 7)},
            'balance': {'tilt_trim_rad': round(self.tilt_trim_rad, 7)},
        }


def _finite(value):
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


_KEYS = {
    'md25': ('left_channel', 'invert_motor_left', 'invert_motor_right',
             'invert_encoder_left', 'invert_encoder_right'),
    'imu': ('axis_map', 'offset_mps2', 'scale', 'mounting_pitch_rad'),
    'balance': ('tilt_trim_rad',),
}


def calibration_from_dict(data, source='<dict>'):
    """Build a Calibration from the nested dict of calibration.yaml."""
    if data is None:
        return Calibration()
    if not isinstance(data, dict):
        raise ValueError(f'{source}: a calibration file is a mapping of sections')
    kwargs = {}
    for section, values in data.items():
        if section not in _KEYS:
            raise ValueError(f'{source}: unknown section {section!r} '
                             f'(known: {", ".join(_KEYS)})')
        if not isinstance(values, dict):
            raise ValueError(f'{source}: section {section!r} must be a mapping')
        for key, value in values.items():
            if key not in _KEYS[section]:
                raise ValueError(f'{source}: unknown key {section}.{key}')
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    try:
        return Calibration(**kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f'{source}: {err}') from err


def load_calibration(path):
    """Load calibration.yaml; '' or None gives the correct-build defaults."""
    if not path:
        return Calibration()
    path = os.fspath(path)
    try:
        with open(path, 'r', encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except OSError as err:
        raise ValueError(f'{path}: cannot read calibration file: {err.strerror}') from err
    except yaml.YAMLError as err:
        raise ValueError(f'{path}: not valid YAML: {err}') from err
    return calibration_from_dict(data, source=path)


def write_calibration(calibration, path, header=''):
    """Write calibration.yaml (with an optional comment header)."""
    text = yaml.safe_dump(calibration.to_yaml_dict(), sort_keys=False,
                          default_flow_style=None)
    lines = ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines())
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(lines + text)
