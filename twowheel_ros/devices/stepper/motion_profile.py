"""
Trapezoidal motion profiles for the payload stepper, in steps, and steps <-> metres.

A profile starts from any position and velocity (a new move may arrive while
the actuator is still moving) and ends at rest on an integer target. It is a
short list of constant-acceleration segments: brake first when the actuator
moves away from the target or cannot stop before it, then accelerate (or slow
down to the new rate), cruise, and decelerate. Speeds never exceed the move's
rate (except while braking from a faster earlier move), accelerations never
exceed its acceleration, and positions stay between the start and the target
unless braking requires an overshoot.

`MotionLimits` holds the soft limits 0..stroke_steps and the step rate and
acceleration ceilings; `StepScale` converts steps to metres with
params.step_length_m (lead / 48).
"""

import dataclasses
import math

# Acceleration ceiling when nothing else says: full rate (500 steps/s) in 0.25 s. Assumed.
DEFAULT_MAX_ACCEL_STEPS_S2 = 2000.0
_EPS = 1e-12


@dataclasses.dataclass(frozen=True)
class Segment:
    """One constant-acceleration piece: start time, position, velocity, accel, duration."""

    t0_s: float
    x0_steps: float
    v0_steps_s: float
    accel_steps_s2: float
    duration_s: float

    def position(self, t_s):
        """Return the position at absolute time t_s (clamped to the segment)."""
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        return self.x0_steps + self.v0_steps_s * tau + 0.5 * self.accel_steps_s2 * tau * tau

    def velocity(self, t_s):
        """Return the velocity at absolute time t_s (clamped to the segment)."""
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        return self.v0_steps_s + self.accel_steps_s2 * tau


def _check_positive(value, name):
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f'{name} must be a positive finite number, got {value}')
    return value


class TrapezoidalProfile:
    """
    A time-optimal move to `target_steps` under a rate and an acceleration limit.

    Time runs from 0 at the start of the move. `position(t)` and `velocity(t)`
    are continuous; `step_position(t)` is the whole step the driver has emitted
    (nearest integer); after `duration_s` the profile holds the target at rest.
    """

    def __init__(self, start_steps, target_steps, rate_steps_s, accel_steps_s2,
                 start_velocity_steps_s=0.0):
        """Plan the move; raise ValueError for a non-positive rate or acceleration."""
        self.rate = _check_positive(rate_steps_s, 'step rate (steps/s)')
        self.accel = _check_positive(accel_steps_s2, 'step acceleration (steps/s^2)')
        if isinstance(target_steps, bool) or int(target_steps) != target_steps:
            raise ValueError(f'target must be a whole number of steps, got {target_steps!r}')
        self.start = float(start_steps)
        self.start_velocity = float(start_velocity_steps_s)
        if not (math.isfinite(self.start) and math.isfinite(self.start_velocity)):
            raise ValueError('profile start position and velocity must be finite')
        self.target = int(target_steps)
        self.segments = []
        self._plan(self.start, self.start_velocity, 0.0)
        self.duration_s = sum(s.duration_s for s in self.segments)

    def _add(self, t0, x0, v0, accel, duration):
        if duration > _EPS:
            self.segments.append(Segment(t0, x0, v0, accel, duration))
        return (t0 + duration, x0 + v0 * duration + 0.5 * accel * duration * duration,
                v0 + accel * duration)

    def _plan(self, x0, v0, t0):
        a = self.accel
        distance = self.target - x0
        direction = 1.0 if distance > 0.0 else -1.0 if distance < 0.0 else (
            -1.0 if v0 > 0.0 else 1.0)
        u = v0 * direction  # speed toward the target
        remaining = abs(distance)
        if u < 0.0 or u * u / (2.0 * a) > remaining + 1e-9:
            # Moving away, or too fast to stop in time: brake to rest first.
            t0, x0, v0 = self._add(t0, x0, v0, -math.copysign(a, v0), abs(v0) / a)
            if abs(self.target - x0) > 1e-9:
                self._plan(x0, 0.0, t0)
            return
        vmax = self.rate
        if u > vmax:
            # A slower rate than the move in progress: slow down to it, cruise, stop.
            t0, x0, v0 = self._add(t0, x0, v0, -direction * a, (u - vmax) / a)
            u = vmax
            peak = vmax
        else:
            accel_dist = (vmax * vmax - u * u) / (2.0 * a)
            if accel_dist + vmax * vmax / (2.0 * a) <= remaining:
                peak = vmax
            else:
                peak = math.sqrt(max(a * remaining + 0.5 * u * u, u * u))
            t0, x0, v0 = self._add(t0, x0, v0, direction * a, (peak - u) / a)
        cruise = abs(self.target - x0) - peak * peak / (2.0 * a)
        if cruise > 0.0:
            t0, x0, v0 = self._add(t0, x0, direction * peak, 0.0, cruise / peak)
        self._add(t0, x0, direction * peak, -direction * a, peak / a)

    def _segment_at(self, t_s):
        for segment in self.segments:
            if t_s < segment.t0_s + segment.duration_s:
                return segment
        return None

    def position(self, t_s):
        """Return the planned position in steps (fractional) at the given time."""
        if t_s <= 0.0:
            return self.start
        segment = self._segment_at(t_s)
        return float(self.target) if segment is None else segment.position(t_s)

    def velocity(self, t_s):
        """Return the planned velocity in steps/s at the given time."""
        if t_s < 0.0:
            return self.start_velocity
        segment = self._segment_at(t_s)
        return 0.0 if segment is None else segment.velocity(t_s)

    def step_position(self, t_s):
        """Return the whole step emitted by time t_s (exactly the target at the end)."""
        if t_s >= self.duration_s:
            return self.target
        return int(math.floor(self.position(t_s) + 0.5))

    def done(self, t_s):
        """Return True once the move is complete at time t_s."""
        return t_s >= self.duration_s


def stop_profile(position_steps, velocity_steps_s, accel_steps_s2):
    """Return a profile that brakes from (position, velocity) to rest on the next whole step."""
    a = _check_positive(accel_steps_s2, 'step acceleration (steps/s^2)')
    stop_at = position_steps + velocity_steps_s * abs(velocity_steps_s) / (2.0 * a)
    # Round the stop point onward so that braking at `a` reaches it without reversing.
    target = int(math.ceil(stop_at - 1e-9)) if velocity_steps_s >= 0 else int(
        math.floor(stop_at + 1e-9))
    rate = max(abs(velocity_steps_s), 1.0)
    return TrapezoidalProfile(position_steps, target, rate, a, velocity_steps_s)


@dataclasses.dataclass(frozen=True)
class MotionLimits:
    """Soft limits 0..max_steps and the rate and acceleration ceilings of the actuator."""

    max_steps: int
    max_rate_steps_s: float
    max_accel_steps_s2: float = DEFAULT_MAX_ACCEL_STEPS_S2

    def __post_init__(self):
        """Validate the limits."""
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) \
                or self.max_steps < 1:
            raise ValueError(f'max_steps must be an int >= 1, got {self.max_steps!r}')
        _check_positive(self.max_rate_steps_s, 'max_rate_steps_s')
        _check_positive(self.max_accel_steps_s2, 'max_accel_steps_s2')

    @classmethod
    def from_params(cls, params, max_accel_steps_s2=DEFAULT_MAX_ACCEL_STEPS_S2):
        """Build the limits from VehicleParams (stroke_steps, actuator_max_step_rate)."""
        return cls(params.stroke_steps, float(params.actuator_max_step_rate),
                   float(max_accel_steps_s2))

    def check_move(self, target_steps, rate_steps_s, accel_steps_s2):
        """Raise ValueError naming the problem if a move breaks a limit."""
        if isinstance(target_steps, bool) or int(target_steps) != target_steps:
            raise ValueError(f'target must be a whole number of steps, got {target_steps!r}')
        if not 0 <= target_steps <= self.max_steps:
            raise ValueError(f'target {target_steps} steps is outside the soft limits '
                             f'0..{self.max_steps}')
        rate = _check_positive(rate_steps_s, 'step rate (steps/s)')
        if rate > self.max_rate_steps_s:
            raise ValueError(f'step rate {rate} steps/s exceeds the limit '
                             f'{self.max_rate_steps_s} steps/s')
        accel = _check_positive(accel_steps_s2, 'step acceleration (steps/s^2)')
        if accel > self.max_accel_steps_s2:
            raise ValueError(f'step acceleration {accel} steps/s^2 exceeds the limit '
                             f'{self.max_accel_steps_s2} steps/s^2')

    def clamp_target(self, target_steps):
        """Return the target clamped into the soft limits 0..max_steps."""
        return min(max(int(target_steps), 0), self.max_steps)


@dataclasses.dataclass(frozen=True)
class StepScale:
    """Conversion between actuator steps and payload stroke in metres."""

    step_length_m: float
    stroke_steps: int

    def __post_init__(self):
        """Validate the scale."""
        _check_positive(self.step_length_m, 'step_length_m')
        if not isinstance(self.stroke_steps, int) or self.stroke_steps < 1:
            raise ValueError(f'stroke_steps must be an int >= 1, got {self.stroke_steps!r}')

    @classmethod
    def from_params(cls, params):
        """Build the scale from VehicleParams (step_length_m = lead / steps per rev)."""
        return cls(params.step_length_m, params.stroke_steps)

    @property
    def stroke_m(self):
        """Return the usable stroke (whole steps), m."""
        return self.stroke_steps * self.step_length_m

    def to_m(self, steps):
        """Convert steps to metres of stroke."""
        return steps * self.step_length_m

    def to_steps(self, q_m, clamp=False):
        """Convert metres to the nearest whole step; outside the stroke raises unless clamped."""
        q_m = float(q_m)
        if not math.isfinite(q_m):
            raise ValueError(f'payload position must be finite, got {q_m}')
        steps_f = q_m / self.step_length_m
        if clamp:
            # Clamp before rounding: a huge finite position overflows int(floor(inf)).
            steps_f = min(max(steps_f, 0.0), float(self.stroke_steps))
            return int(math.floor(steps_f + 0.5))
        if not math.isfinite(steps_f):
            raise ValueError(f'payload position {q_m} m is outside the stroke '
                             f'0..{self.stroke_m:.6f} m')
        steps = int(math.floor(steps_f + 0.5))
        if not 0 <= steps <= self.stroke_steps:
            raise ValueError(f'payload position {q_m} m is outside the stroke '
                             f'0..{self.stroke_m:.6f} m')
        return steps

    def rate_to_steps_s(self, rate_m_s):
        """Convert a payload speed in m/s to steps/s."""
        return float(rate_m_s) / self.step_length_m
