"""
Odometry of the paper: the planar pose (X, Y, phi) from the wheel angles.

The absolute wheel angles give the axle travel s and the yaw phi (`kinematics`); the
position integrates X' = s' cos(phi), Y' = s' sin(phi). Encoder angles are relative to
the body: `update_from_encoders` adds the tilt back first.
"""

import math

from twowheel_ros.model import kinematics


class Odometry:
    """
    Dead-reckoned pose from a sequence of absolute wheel angles.

    Each update moves along the chord of the arc between the previous and the new
    angles at the midpoint heading: exact for a constant-curvature step.
    """

    def __init__(self, params, d_l_rad=0.0, d_r_rad=0.0):
        """Start at pose (0, 0, 0) with the wheels at the given absolute angles."""
        self._params = params
        self.reset(d_l_rad, d_r_rad)

    def reset(self, d_l_rad=0.0, d_r_rad=0.0):
        """Put the pose back to (0, 0, 0) at the given wheel angles."""
        self._dl = float(d_l_rad)
        self._dr = float(d_r_rad)
        self._phi0 = kinematics.yaw(self._dl, self._dr, self._params)
        self.x_m = 0.0
        self.y_m = 0.0
        self.phi_rad = 0.0

    def update(self, d_l_rad, d_r_rad):
        """Integrate to the new absolute wheel angles; return (X_m, Y_m, phi_rad)."""
        p = self._params
        ds = kinematics.forward(d_l_rad - self._dl, d_r_rad - self._dr, p)
        phi = kinematics.yaw(d_l_rad, d_r_rad, p) - self._phi0
        half = 0.5 * (phi - self.phi_rad)
        if abs(half) > 1e-9:
            # Chord of the arc: the wheels travelled ds along a circle, not a line.
            ds *= math.sin(half) / half
        mid = self.phi_rad + half
        self.x_m += ds * math.cos(mid)
        self.y_m += ds * math.sin(mid)
        self.phi_rad = phi
        self._dl = d_l_rad
        self._dr = d_r_rad
        return self.x_m, self.y_m, self.phi_rad

    def update_from_encoders(self, alpha_l_rad, alpha_r_rad, theta_rad):
        """Integrate from encoder (relative) angles and the tilt; return the pose."""
        d_l, d_r = kinematics.wheel_angles_from_encoders(alpha_l_rad, alpha_r_rad, theta_rad)
        return self.update(d_l, d_r)

    @property
    def pose(self):
        """Return (X_m, Y_m, phi_rad)."""
        return self.x_m, self.y_m, self.phi_rad
