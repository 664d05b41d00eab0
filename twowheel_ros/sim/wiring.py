"""
How the simulated robot's devices are wired to its mechanics: the faults a builder makes.

`Wiring()` is a correctly built robot: MD25 motor 1 and encoder 1 on the left wheel,
each motor turning its wheel forward for a positive voltage, each encoder counting up
when its wheel turns forward relative to the body, the accelerometer's chip axes along
the sensor frame. Each field is one mistake the rig can be built with:

- `swap_channels`: the motor and encoder cables of the two sides are on each other's
  connectors (MD25 motor 1 and encoder 1 serve the right wheel);
- `invert_motor_left` / `invert_motor_right`: that motor's leads are reversed (a
  positive voltage turns the wheel backward);
- `invert_encoder_left` / `invert_encoder_right`: that encoder's A and B are
  reversed (it counts down when its wheel turns forward);
- `accel_axes`: for the chip's x, y and z in turn, the sensor-frame axis it points
  along with its sign, e.g. ('-x', '-y', 'z') for a chip turned half a turn about z.
"""

import dataclasses

from twowheel_ros.devices.sca3000.driver import parse_axis_map


@dataclasses.dataclass(frozen=True)
class Wiring:
    """The wiring of one simulated robot (the defaults are a correct build)."""

    swap_channels: bool = False
    invert_motor_left: bool = False
    invert_motor_right: bool = False
    invert_encoder_left: bool = False
    invert_encoder_right: bool = False
    accel_axes: tuple = ('x', 'y', 'z')

    def __post_init__(self):
        """Check the fields (the axis map must be a proper rotation)."""
        for field in dataclasses.fields(self):
            if field.name != 'accel_axes' and not isinstance(getattr(self, field.name), bool):
                raise ValueError(f'Wiring.{field.name} must be true or false, got '
                                 f'{getattr(self, field.name)!r}')
        object.__setattr__(self, 'accel_axes', tuple(self.accel_axes))
        parse_axis_map(self.accel_axes)

    @property
    def is_correct(self):
        """Return True for a correct build (every field at its default)."""
        return self == Wiring()

    def motor_volts(self, volts_1, volts_2):
        """Return the (left, right) wheel motor volts for MD25 outputs 1 and 2."""
        left, right = (volts_2, volts_1) if self.swap_channels else (volts_1, volts_2)
        return (-left if self.invert_motor_left else left,
                -right if self.invert_motor_right else right)

    def encoder_counts(self, left, right):
        """Return what MD25 encoders 1 and 2 count for the (left, right) wheel counts."""
        left = -left if self.invert_encoder_left else left
        right = -right if self.invert_encoder_right else right
        return (right, left) if self.swap_channels else (left, right)

    def motor_currents(self, left_a, right_a):
        """Return the currents of MD25 outputs 1 and 2 for the (left, right) motors."""
        return (right_a, left_a) if self.swap_channels else (left_a, right_a)

    def accel_codes(self, sensor_codes):
        """Return the chip's (x, y, z) codes for the sensor-frame codes."""
        return tuple(int(sign * sensor_codes[index])
                     for index, sign in parse_axis_map(self.accel_axes))
