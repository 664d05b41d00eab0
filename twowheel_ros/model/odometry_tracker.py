"""The `odom` pose and twist of the balance controller, from successive samples."""

import math

from twowheel_ros.model import kinematics
from twowheel_ros.model import odometry


class OdometryTracker:
    """
    `odometry.Odometry` plus the body speed and yaw rate from successive samples.

    The first sample sets the origin (pose 0 at the wheels' angles then).
    """

    def __init__(self, params):
        """Create for VehicleParams `params` (wheel radius and track)."""
        self._odometry = odometry.Odometry(params)
        self._last = None
        self.v_m_s = 0.0
        self.yaw_rate_rad_s = 0.0

    @property
    def pose(self):
        """Return (x_m, y_m, yaw_rad)."""
        return self._odometry.x_m, self._odometry.y_m, self._odometry.phi_rad

    def update(self, t_s, encoder_l_rad, encoder_r_rad, tilt_rad):
        """Advance with encoder angles relative to the body and the tilt at time t_s."""
        d_l, d_r = kinematics.wheel_angles_from_encoders(encoder_l_rad, encoder_r_rad,
                                                         tilt_rad)
        if self._last is None:
            self._odometry.reset(d_l, d_r)
            self._last = (t_s, 0.0, 0.0, 0.0)
            return
        x, y, yaw = self._odometry.update(d_l, d_r)
        t0, x0, y0, yaw0 = self._last
        dt = t_s - t0
        if dt > 0.0:
            self.v_m_s = math.hypot(x - x0, y - y0) / dt * (
                1.0 if (x - x0) * math.cos(yaw) + (y - y0) * math.sin(yaw) >= 0.0 else -1.0)
            self.yaw_rate_rad_s = (yaw - yaw0) / dt
        self._last = (t_s, x, y, yaw)
