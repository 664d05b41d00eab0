"""
Wheel and payload references: trajectory following, cmd_vel shaping, payload limits.

- `TrajectoryFollower`: a time-stamped wheel trajectory (absolute wheel angles, rad,
  relative to the pose at enable) sampled with linear interpolation; the velocity it
  returns (the controller's feedforward) is the trajectory's own where given, else the
  segment slope. A repeated knot time is a step (right-continuous).
- `CmdVelShaper`: body speed and yaw rate commands turned into wheel-angle references,
  with speed and acceleration limits and a command timeout (then it brakes to zero);
  the forward speed is also jerk-limited, since the body must lean into each change
  of acceleration.
- `ReferenceBlend`: carries the wheel reference across a change of source (a new
  trajectory, a second publisher, cmd_vel after a trajectory and back) without a step:
  the gap between where the reference was going and the new one is closed within the
  acceleration limits.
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
        # Right-continuous at the first knot too: a trajectory that starts moving has its
        # rate from its first instant.
        if tau < times[0]:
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


def approach_speed(err, speed, max_accel, dt_s, max_speed=math.inf, kp_per_s=None):
    """
    Return the next speed that closes `err` (signed distance to go) within max_accel.

    The fastest speed from which the acceleration limit still stops at the goal, in
    its discrete-time form (speeds fall by max_accel dt each step), never more than
    reaches the goal within this step, nor max_speed, nor kp_per_s |err| when given.
    """
    half = 0.5 * max_accel * dt_s
    v_want = min(-half + math.sqrt(half * half + 2.0 * max_accel * abs(err)), max_speed,
                 abs(err) / dt_s)
    if kp_per_s is not None:
        v_want = min(v_want, kp_per_s * abs(err))
    return slew(speed, math.copysign(v_want, err), max_accel * dt_s)


class CmdVelShaper:
    """
    Integrates limited body speed and yaw rate into wheel-angle references.

    The forward speed approaches its command time-optimally within the acceleration
    limit and a jerk limit of `jerk_per_s` times it: the lean the body needs follows
    the acceleration, so an acceleration step would ask for a lean step. The yaw rate
    is only acceleration-limited (turning needs no lean).
    """

    def __init__(self, params, max_linear_m_s=0.5, max_angular_rad_s=2.0,
                 max_linear_acc=0.5, max_angular_acc=2.0, timeout_s=0.5, jerk_per_s=6.0):
        """Create for the vehicle geometry in `params` with the given limits (SI)."""
        self.params = params
        self.jerk_per_s = _positive('cmd_vel jerk per acceleration', jerk_per_s)
        self.set_limits(max_linear_m_s, max_angular_rad_s, max_linear_acc, max_angular_acc,
                        timeout_s)
        self.reset(0.0, 0.0)

    def set_limits(self, max_linear_m_s, max_angular_rad_s, max_linear_acc, max_angular_acc,
                   timeout_s, jerk_per_s=None):
        """Set the speed (m/s, rad/s), acceleration (m/s^2, rad/s^2), timeout (s), jerk (1/s)."""
        if jerk_per_s is not None:
            self.jerk_per_s = _positive('cmd_vel jerk per acceleration', jerk_per_s)
        self.max_linear = _positive('cmd_vel max linear speed', max_linear_m_s)
        self.max_angular = _positive('cmd_vel max angular speed', max_angular_rad_s)
        self.max_linear_acc = _positive('cmd_vel max linear acceleration', max_linear_acc)
        self.max_angular_acc = _positive('cmd_vel max angular acceleration',
                                         max_angular_acc)
        self.timeout_s = _positive('cmd_vel timeout', timeout_s)

    def reset(self, left_rad, right_rad, left_rate_rad_s=0.0, right_rate_rad_s=0.0):
        """
        Start integrating from the given wheel angles (rad) and rates (rad/s).

        The shaped speeds start from the body speed and yaw rate of those wheel rates
        (within the speed limits), so that taking over from another reference does not
        step the rate; with no command they brake to zero.
        """
        self.left_rad = float(left_rad)
        self.right_rad = float(right_rad)
        lin = kinematics.forward(left_rate_rad_s, right_rate_rad_s, self.params)
        ang = kinematics.yaw(left_rate_rad_s, right_rate_rad_s, self.params)
        self.linear = min(max(lin, -self.max_linear), self.max_linear)
        self.angular = min(max(ang, -self.max_angular), self.max_angular)
        self.linear_acc = 0.0
        self._cmd = (0.0, 0.0)
        self._cmd_time = -math.inf

    def wheel_acc_limits(self):
        """Return the limits as wheel accelerations (common, differential), rad/s^2."""
        return (self.max_linear_acc / self.params.wheel_radius,
                self.max_angular_acc / (2.0 * kinematics.yaw_per_wheel(self.params)))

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
        # The speed's approach to its command, one derivative up: the acceleration
        # closes the speed gap within the jerk limit and stops on the command.
        self.linear_acc = approach_speed(lin_cmd - self.linear, self.linear_acc,
                                         self.jerk_per_s * self.max_linear_acc, dt_s,
                                         self.max_linear_acc)
        before = self.linear
        self.linear += self.linear_acc * dt_s
        # The last step of the approach lands on the command, never past it.
        if (self.linear - lin_cmd) * (before - lin_cmd) <= 0.0:
            self.linear, self.linear_acc = lin_cmd, 0.0
        self.angular = slew(self.angular, ang_cmd, self.max_angular_acc * dt_s)
        rate_l, rate_r = kinematics.wheel_rates(self.linear, self.angular, self.params)
        self.left_rad += rate_l * dt_s
        self.right_rad += rate_r * dt_s
        return self.left_rad, self.right_rad, rate_l, rate_r


class ReferenceBlend:
    """
    Blends the wheel reference into a new source instead of stepping to it.

    `restart` marks a change of source; the next `step` measures the gap between the
    last output, carried on one period at its rate, and the new reference, in angle and
    rate, for the common mode (dL + dR) / 2 and the differential mode (dR - dL) / 2.
    The output is the new reference plus that gap, and the gap is closed like a
    time-optimal approach within the given wheel accelerations: the reference starts
    from where it was, at its rate, and joins the new one.
    """

    def __init__(self):
        """Start at rest at zero with no gap."""
        self.reset(0.0, 0.0)

    def reset(self, left_rad, right_rad):
        """Hold the last output at the given wheel angles (rad), at rest, with no gap."""
        self.last = (float(left_rad), float(right_rad), 0.0, 0.0)
        self._gap = [0.0, 0.0]
        self._gap_rate = [0.0, 0.0]
        self._pending = False

    def restart(self):
        """Mark a change of source: the next step blends from the last output."""
        self._pending = True

    def hand_over(self):
        """
        Let a new source that starts exactly at the last output, at its rate, take over.

        The gap is dropped: the new source (a `CmdVelShaper` reset from `last`) carries
        on from there within its own limits.
        """
        self._gap = [0.0, 0.0]
        self._gap_rate = [0.0, 0.0]
        self._pending = False

    @property
    def blending(self):
        """Return True while a gap is still being closed."""
        return self._pending or any(self._gap) or any(self._gap_rate)

    def step(self, ref, dt_s, max_acc_rad_s2):
        """
        Return the blended (left, right, left_rate, right_rate) for the new `ref`.

        `max_acc_rad_s2` is (common, differential), the wheel accelerations the gap
        may use.
        """
        c, d, c_rate, d_rate = _modes(ref)
        if self._pending:
            last_c, last_d, last_c_rate, last_d_rate = _modes(self.last)
            self._gap = [last_c + last_c_rate * dt_s - c, last_d + last_d_rate * dt_s - d]
            self._gap_rate = [last_c_rate - c_rate, last_d_rate - d_rate]
            self._pending = False
        else:
            for i, acc in enumerate(max_acc_rad_s2):
                gap, rate = self._gap[i], self._gap_rate[i]
                if gap == 0.0 and rate == 0.0:
                    continue
                rate = approach_speed(-gap, rate, acc, dt_s)
                gap += rate * dt_s
                if abs(gap) < 1e-12 and abs(rate) <= acc * dt_s:
                    gap, rate = 0.0, 0.0
                self._gap[i], self._gap_rate[i] = gap, rate
        c += self._gap[0]
        d += self._gap[1]
        c_rate += self._gap_rate[0]
        d_rate += self._gap_rate[1]
        self.last = (c - d, c + d, c_rate - d_rate, c_rate + d_rate)
        return self.last


def _modes(ref):
    """Return (common, differential, their rates) of (left, right, rates)."""
    left, right, left_rate, right_rate = ref
    return (0.5 * (left + right), 0.5 * (right - left), 0.5 * (left_rate + right_rate),
            0.5 * (right_rate - left_rate))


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
        self.speed_m_s = approach_speed(err, self.speed_m_s, self.max_accel, dt_s,
                                        self.max_speed, self.kp)
        new = self.target_m + self.speed_m_s * dt_s
        # Never step past the setpoint (the last step of the approach).
        if (new - self.setpoint_m) * (self.target_m - self.setpoint_m) < 0.0:
            new = self.setpoint_m
            self.speed_m_s = 0.0
        self.target_m = min(max(new, 0.0), self.stroke_m)
        return self.target_m
