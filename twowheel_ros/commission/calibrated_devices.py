"""
The drivers seen through a calibration record, as the nodes use them.

`CalibratedMd25` wraps an `Md25Driver`: `read_encoders` returns (left, right) with
+ forward through the record's channel map and encoder inversions, `set_voltages`
takes wheel volts and returns the written speeds in wheel order and sense (so the
volts the board applied to each wheel follow from them as for a plain driver).
`CalibratedSca3000` wraps an `Sca3000Driver` (opened with the record's axis map):
`read_accel_body_mps2` subtracts the offsets and turns out the mounting pitch and
the balance trim. Every other attribute is the driver's own.
"""

from twowheel_ros.devices.sca3000.driver import parse_axis_map


class CalibratedMd25:
    """An Md25Driver with the wheels mapped and signed by a Calibration."""

    def __init__(self, driver, calibration):
        """Wrap `driver` (its own invert_left/right must be off: the record replaces them)."""
        if driver.invert_left or driver.invert_right:
            raise ValueError('a calibration file replaces invert_left/invert_right: leave '
                             'them false')
        self._driver = driver
        self.calibration = calibration

    def __getattr__(self, name):
        """Everything not mapped is the driver's."""
        return getattr(self._driver, name)

    def read_encoders(self):
        """Read both encoders: (left, right) counts, + forward."""
        return self.calibration.wheel_counts(*self._driver.read_counters())

    def set_voltages(self, left_v, right_v, battery_v=None):
        """Command wheel volts; return the signed speeds in wheel order, + forward."""
        speeds = self._driver.set_voltages(*self.calibration.channel_volts(left_v, right_v),
                                           battery_v=battery_v)
        cal = self.calibration
        left, right = speeds if cal.left_channel == 1 else (speeds[1], speeds[0])
        return (-left if cal.invert_motor_left else left,
                -right if cal.invert_motor_right else right)


class CalibratedSca3000:
    """An Sca3000Driver whose body-frame reading is corrected by a Calibration."""

    def __init__(self, driver, calibration):
        """Wrap `driver`; its axis map becomes the record's."""
        driver.axis_map = parse_axis_map(calibration.axis_map)
        self._driver = driver
        self.calibration = calibration

    def __getattr__(self, name):
        """Everything not corrected is the driver's."""
        return getattr(self._driver, name)

    def read_accel_body_mps2(self):
        """Read the corrected specific force in the body frame (m/s^2)."""
        return self.calibration.correct_accel(self._driver.read_accel_body_mps2())
