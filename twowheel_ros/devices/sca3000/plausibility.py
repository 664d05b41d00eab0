"""
Outliers of the accelerometer: samples no motion of the vehicle explains.

A sample is an outlier when its magnitude is farther than `magnitude_g` from 1 g, or
when it differs from the sample before by more than `jump_g` on any axis. Outliers
are counted, not removed: the tilt filter weighs the accelerometer itself.
"""

import math


class AccelOutlierCheck:
    """Count accelerometer outliers; `gravity_mps2` converts g to m/s^2."""

    def __init__(self, magnitude_g, jump_g, gravity_mps2):
        """Flag |f| beyond 1 g +- `magnitude_g` and jumps beyond `jump_g` (0 = off)."""
        self.magnitude_mps2 = float(magnitude_g) * gravity_mps2
        self.jump_mps2 = float(jump_g) * gravity_mps2
        self.gravity_mps2 = float(gravity_mps2)
        self.outliers = 0
        self.last_outlier = ''
        self._previous = None

    def update(self, accel_mps2):
        """Take one sample (m/s^2, 3 axes); return True if it is an outlier."""
        previous, self._previous = self._previous, tuple(accel_mps2)
        g = self.gravity_mps2
        magnitude = math.sqrt(sum(a * a for a in accel_mps2))
        reason = ''
        if self.magnitude_mps2 > 0.0 and abs(magnitude - g) > self.magnitude_mps2:
            reason = f'|f| {magnitude / g:.2f} g'
        elif self.jump_mps2 > 0.0 and previous is not None:
            jump = max(abs(a - b) for a, b in zip(accel_mps2, previous))
            if jump > self.jump_mps2:
                reason = f'jump of {jump / g:.2f} g in one sample'
        if not reason:
            return False
        self.outliers += 1
        self.last_outlier = reason
        return True
