"""
Wheel and payload references: trajectory following, cmd_vel shaping, payload limits.

- `TrajectoryFollower`: a time-stamped wheel trajectory (absolute wheel angles, rad,
  relative to the pose at enable) sampled with linear interpolation; the velocity it
  returns (the controller's feedforward) is the trajectory's own where given, else the
  segment slope. A repeated knot time is a step (right-continuous).
- `CmdVelShaper`: body speed and yaw rate commands turned into wheel-angle references,
  with speed and acceleration limits and a command timeout (then it brakes to zero).
- `PayloadLimiter`: the payload position loop. The setpoint is followed with a speed
  and an acceleration limit (a trapezoidal approach that stops on the setpoint), which
  bounds the inertial reaction the moving payload puts on the body.
"""

import math

import numpy as np

from twowheel_ros.control.rate_limit import slew
from twowheel_ros.model import kinematics


def _finite(name, value):
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value}')
    return value


def _positive(name, value):
    value = _finite(name, value)
    if value <= 0.0:
        raise ValueError(f'{name} must be positive, got {value}')
    return value


class TrajectoryFollower:
    """Samples a wheel trajectory set with `load`; `sample` returns None when empty."""

    def __init__(self):
        """Create with no trajectory."""
        self.clear()

    def clear(self):
        """Forget the trajectory."""
        self._times = None
        self._pos = None
        self._rates = None
        self.start_time_s = 0.0

    @property
    def active(self):
        """Return True if a trajectory is loaded."""
        return self._times is not None

    @property
    def end_time_s(self):
        """Return the absolute time of the last knot (nan when empty)."""
        if self._times is None:
            return float('nan')
        return self.start_time_s + float(self._times[-1])

    def load(self, times_s, positions_rad, rates_rad_s=None, start_time_s=0.0):
        """
        Load knots: times (m,) s from start, positions (m, 2) rad, optional rates (m, 2).

        Raises ValueError naming the first bad knot (non-finite, time going backwards,
        wrong shape).
        """
        times = np.asarray(times_s, dtype=float).reshape(-1)
        pos = np.asarray(positions_rad, dtype=float)
        if times.size < 1:
            raise ValueError('trajectory: needs at least one knot')
        if pos.shape != (times.size, 2):
            raise ValueError(f'trajectory: positions must have shape ({times.size}, 2), '
                             f'got {pos.shape}')
        rates = None
        if rates_rad_s is not None:
            rates = np.asarray(rates_rad_s, dtype=float)
            if rates.shape != (times.size, 2):
                raise ValueError(f'trajectory: rates must have shape ({times.size}, 2), '
                                 f'got {rates.shape}')
            bad = np.flatnonzero(~np.all(np.isfinite(rates), axis=1))
            if bad.size:
                raise ValueError(f'trajectory: knot {bad[0]} has a non-finite rate')
        bad = np.flatnonzero(~(np.isfinite(times) & np.all(np.isfinite(pos), axis=1)))
        if bad.size:
            raise ValueError(f'trajectory: knot {bad[0]} has a non-finite time or position')
        back = np.flatnonzero(np.diff(times) < 0.0)
        if back.size:
            i = back[0] + 1
            raise ValueError(f'trajectory: knot {i} time {times[i]} s is before knot {i - 1} '
                             f'({times[i - 1]} s); times must not decrease')
        self._times = times
        self._pos = pos
        self._rates = rates
        self.start_time_s = _finite('trajectory start_time_s', start_time_s)

    def sample(self, t_s):
        """Return (left, right, left_rate, right_rate) at absolute time t_s, or None."""
        if self._times is None:
            return None
        times = self._times
        tau = t_s - self.start_time_s
        if tau <= times[0]:
            p = self._pos[0]
            return p[0], p[1], 0.0, 0.0
        if tau >= times[-1]:
            p = self._pos[-1]
            return p[0], p[1], 0.0, 0.0
        i = int(np.searchsorted(times, tau, side='right')) - 1
        t0, t1 = times[i], times[i + 1]
        f = (tau - t0) / (t1 - t0)
        p = (1.0 - f) * self._pos[i] + f * self._pos[i + 1]
        if self._rates is not None:
            r = (1.0 - f) * self._rates[i] + f * self._rates[i + 1]
        else:
            r = (self._pos[i + 1] - self._pos[i]) / (t1 - t0)
        return float(p[0]), float(p[1]), float(r[0]), float(r[1])


class CmdVelShaper:
    """Integrates limited body speed and yaw rate into wheel-angle references."""

    def __init__(self, params, max_linear_m_s=0.5, max_angular_rad_s=2.0,
                 max_linear_acc=0.5, max_angular_acc=2.0, timeout_s=0.5):
        """Create for the vehicle geometry in `params` with the given limits (SI)."""
        self.params = params
        self.set_limits(max_linear_m_s, max_angular_rad_s, max_linear_acc, max_angular_acc,
                        timeout_s)
        self.reset(0.0, 0.0)

    def set_limits(self, max_linear_m_s, max_angular_rad_s, max_linear_acc, max_angular_acc,
                   timeout_s):
        """Set the speed (m/s, rad/s), acceleration (m/s^2, rad/s^2) and timeout (s)."""
        self.max_linear = _positive('cmd_vel max linear speed', max_linear_m_s)
        self.max_angular = _positive('cmd_vel max angular speed', max_angular_rad_s)
        self.max_linear_acc = _positive('cmd_vel max linear acceleration', max_linear_acc)
        self.max_angular_acc = _positive('cmd_vel max angular acceleration',
                                         max_angular_acc)
        self.timeout_s = _positive('cmd_vel timeout', timeout_s)

    def reset(self, left_rad, right_rad):
        """Stop and start integrating from the given wheel angles (rad)."""
        self.left_rad = float(left_rad)
        self.right_rad = float(right_rad)
        self.linear = 0.0
        self.angular = 0.0
        self._cmd = (0.0, 0.0)
        self._cmd_time = -math.inf

    def set_command(self, linear_m_s, angular_rad_s, t_s):
        """Set the commanded body speed (m/s) and yaw rate (rad/s) received at t_s."""
        lin = _finite('cmd_vel linear', linear_m_s)
        ang = _finite('cmd_vel angular', angular_rad_s)
        lin = min(max(lin, -self.max_linear), self.max_linear)
        ang = min(max(ang, -self.max_angular), self.max_angular)
        self._cmd = (lin, ang)
        self._cmd_time = float(t_s)

    def command_age_s(self, t_s):
        """Return the age of the last command (s); inf if none."""
        return t_s - self._cmd_time

    @property
    def moving(self):
        """Return True while the shaped speed is not zero."""
        return self.linear != 0.0 or self.angular != 0.0

    def step(self, t_s, dt_s):
        """Advance by dt_s; return (left, right, left_rate, right_rate) references."""
        lin_cmd, ang_cmd = self._cmd
        if self.command_age_s(t_s) > self.timeout_s:
            lin_cmd, ang_cmd = 0.0, 0.0
        self.linear = slew(self.linear, lin_cmd, self.max_linear_acc * dt_s)
        self.angular = slew(self.angular, ang_cmd, self.max_angular_acc * dt_s)
        rate_l, rate_r = kinematics.wheel_rates(self.linear, self.angular, self.params)
        self.left_rad += rate_l * dt_s
        self.right_rad += rate_r * dt_s
        return self.left_rad, self.right_rad, rate_l, rate_r


class PayloadLimiter:
    """Payload position loop: moves the target toward the setpoint within limits."""

    def __init__(self, stroke_m, max_speed_m_s, max_accel_m_s2, kp_per_s=20.0):
        """Create for a stroke (m) with speed (m/s) and acceleration (m/s^2) limits."""
        self.stroke_m = _positive('payload stroke', stroke_m)
        self.set_limits(max_speed_m_s, max_accel_m_s2, kp_per_s)
        self.reset(0.0)

    def set_limits(self, max_speed_m_s, max_accel_m_s2, kp_per_s):
        """Set the speed (m/s), acceleration (m/s^2) and loop gain (1/s) limits."""
        self.max_speed = _positive('payload max speed', max_speed_m_s)
        self.max_accel = _positive('payload max acceleration', max_accel_m_s2)
        self.kp = _positive('payload loop gain', kp_per_s)

    def reset(self, q_m, keep_setpoint=False):
        """Hold at q_m (m) with zero speed (and make it the setpoint unless kept)."""
        q = min(max(_finite('payload position', q_m), 0.0), self.stroke_m)
        self.target_m = q
        if not keep_setpoint:
            self.setpoint_m = q
        self.speed_m_s = 0.0

    def set_setpoint(self, q_m):
        """Set the requested payload height (m); it must lie within the stroke."""
        q = _finite('payload setpoint', q_m)
        if q < -1e-9 or q > self.stroke_m + 1e-9:
            raise ValueError(f'payload setpoint {q} m is outside the stroke '
                             f'[0, {self.stroke_m}] m')
        self.setpoint_m = min(max(q, 0.0), self.stroke_m)

    def step(self, dt_s):
        """Advance by dt_s; return the new target (m)."""
        err = self.setpoint_m - self.target_m
        # Largest speed from which the acceleration limit still stops on the setpoint
        # (the discrete-time form: speeds fall by a dt each step).
        half = 0.5 * self.max_accel * dt_s
        v_stop = -half + math.sqrt(half * half + 2.0 * self.max_accel * abs(err))
        # ... and never more than reaches the setpoint within this step.
        v_want = min(self.kp * abs(err), v_stop, self.max_speed, abs(err) / dt_s)
        v_want = math.copysign(v_want, err)
        self.speed_m_s = slew(self.speed_m_s, v_want, self.max_accel * dt_s)
        new = self.target_m + self.speed_m_s * dt_s
        # Never step past the setpoint (the last step of the approach).
        if (new - self.setpoint_m) * (self.target_m - self.setpoint_m) < 0.0:
            new = self.setpoint_m
            self.speed_m_s = 0.0
        self.target_m = min(max(new, 0.0), self.stroke_m)
        return self.target_m
