"""
Odometry kinematics of the paper: the planar pose (X, Y, phi) from the wheel angles.

Absolute wheel angles d (against the ground) give the axle travel
s = Rw (dL + dR) / 2 and the yaw phi = Rw (dR - dL) / H; the position integrates
X' = s' cos(phi), Y' = s' sin(phi). Encoders measure the angle relative to the body,
alpha = d - theta, so the tilt must be added back (d = alpha + theta) before the
wheel angles reach this: forgetting it turns every tilt into travel.
"""

import math


def wheel_angles_from_encoders(alpha_l_rad, alpha_r_rad, theta_rad):
    """Return the absolute wheel angles (dL, dR) = alpha + theta, rad."""
    return alpha_l_rad + theta_rad, alpha_r_rad + theta_rad


class Odometry:
    """
    Dead-reckoned pose from a sequence of absolute wheel angles.

    Each update moves along the chord of the arc between the previous and the new
    angles at the midpoint heading: exact for a constant-curvature step.
    """

    def __init__(self, params, d_l_rad=0.0, d_r_rad=0.0):
        """Start at pose (0, 0, 0) with the wheels at the given absolute angles."""
        self._rw = params.wheel_radius
        self._track = params.wheel_track
        self.reset(d_l_rad, d_r_rad)

    def reset(self, d_l_rad=0.0, d_r_rad=0.0):
        """Put the pose back to (0, 0, 0) at the given wheel angles."""
        self._dl = float(d_l_rad)
        self._dr = float(d_r_rad)
        self._phi0 = self._rw * (self._dr - self._dl) / self._track
        self.x_m = 0.0
        self.y_m = 0.0
        self.phi_rad = 0.0

    def update(self, d_l_rad, d_r_rad):
        """Integrate to the new absolute wheel angles; return (X_m, Y_m, phi_rad)."""
        rw = self._rw
        ds = 0.5 * rw * ((d_l_rad - self._dl) + (d_r_rad - self._dr))
        phi = rw * (d_r_rad - d_l_rad) / self._track - self._phi0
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
        d_l, d_r = wheel_angles_from_encoders(alpha_l_rad, alpha_r_rad, theta_rad)
        return self.update(d_l, d_r)

    @property
    def pose(self):
        """Return (X_m, Y_m, phi_rad)."""
        return self.x_m, self.y_m, self.phi_rad
