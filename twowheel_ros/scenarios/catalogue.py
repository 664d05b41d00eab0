"""
The scored scenarios of doc/scenarios.md as reference generators.

A `Scenario` holds everything a run needs besides the vehicle and the controller:

- a wheel reference: absolute wheel angles (rad, relative to the start pose) and their
  rates (rad/s) over time, for `left_wheel_joint` and `right_wheel_joint`; "opposite"
  means right = -left (the paper turns on the spot while it balances);
- a payload setpoint profile Q(t) (m), ramped at the actuator's top speed
  (max step rate x step length) where the scenario moves the payload;
- a `cmd_vel` script (the `drive` scenario): body speed (m/s) and yaw rate (rad/s)
  held over time windows;
- a disturbance schedule (the `push` scenario): horizontal forces at a height on the
  body axis, held for a time window;
- the reference moves (ramps or steps of the left wheel, the right one mirrored) that
  settling time and overshoot are scored on, the duration, and the set of metric keys
  of metrics.json that apply (the others are written as null).

`build_scenario(name, params)` builds one; `SCENARIO_NAMES` lists them. Nothing here
depends on ROS or on the controller: the headless runner and the `wheel_trajectory`
node both sample the same objects.
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.model import joints
from twowheel_ros.model import kinematics

SCENARIO_NAMES = ('step', 'staged', 'sine', 'payload', 'push', 'drive', 'combined')

JOINT_NAMES = joints.WHEEL_JOINTS

# Reference motion starts after this settling period in the scenarios this project adds;
# roller contact is scored only after it (doc/scenarios.md: "after start-up").
STARTUP_S = 1.0

STEP_AMPLITUDE_RAD = math.radians(5.0)
STEP_TIME_S = 1.0
SINE_AMPLITUDE_RAD = math.radians(10.0)
SINE_FREQUENCY_HZ = 0.1
PAYLOAD_CYCLES = 3
# Held at each end of a payload stroke so that each move is scored on its own.
PAYLOAD_DWELL_S = 1.0
# Two seconds of standing still before the push give the envelope recovery is judged by.
PUSH_TIME_S = 3.0
PUSH_HOLD_S = 0.1
PUSH_RECOVERY_WINDOW_S = 6.0
DEFAULT_PUSH_IMPULSE_NS = 0.5
DRIVE_SPEED_M_S = 0.2
DRIVE_TIME_S = 5.0
DRIVE_TURN_RATE_RAD_S = 0.5
DRIVE_TURN_RAD = math.pi / 2.0
DRIVE_PAUSE_S = 1.0

# The metric keys of metrics.json (doc/scenarios.md), in its order.
METRIC_KEYS = (
    'scenario', 'controller', 'sensors', 'seed', 'duration_s', 'fell',
    'settling_time_s', 'overshoot_pct', 'tracking_rms_deg', 'max_tilt_deg',
    'rms_tilt_deg', 'roller_contact_s', 'estimator_rms_deg', 'payload_max_error_mm',
    'lost_steps', 'energy_j', 'max_impulse_ns', 'recovery_time_s',
)

# Scored in every scenario.
_COMMON_METRICS = frozenset((
    'tracking_rms_deg', 'max_tilt_deg', 'rms_tilt_deg', 'roller_contact_s',
    'estimator_rms_deg', 'energy_j',
))
_STEP_METRICS = frozenset(('settling_time_s', 'overshoot_pct'))
_PAYLOAD_METRICS = frozenset(('payload_max_error_mm', 'lost_steps'))
_PUSH_METRICS = frozenset(('max_impulse_ns', 'recovery_time_s'))


class PiecewiseLinear:
    """
    A piecewise-linear vector function of time.

    Knots `times_s` must not decrease; a repeated knot is a jump, and the function is
    right-continuous there (at the jump time it already has the new value). Before
    the first knot the first value holds, after the last the last one, both with
    zero rate. `rates` (optional, same shape as `values`) are given velocities,
    interpolated linearly inside a segment; without them the rate is the segment's
    slope (zero on a jump).
    """

    def __init__(self, times_s, values, rates=None):
        """Build from knot times (n,) and values (n, k) or (n,)."""
        times = np.asarray(times_s, dtype=float)
        vals = np.asarray(values, dtype=float)
        if vals.ndim == 1:
            vals = vals[:, None]
        if times.ndim != 1 or times.size < 1:
            raise ValueError('piecewise-linear function needs a 1-D array of at least one '
                             'knot time')
        if vals.shape[0] != times.size:
            raise ValueError(f'piecewise-linear function: {times.size} knot times but '
                             f'{vals.shape[0]} values')
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(vals))):
            raise ValueError('piecewise-linear function: knot times and values must be finite')
        if np.any(np.diff(times) < 0.0):
            raise ValueError('piecewise-linear function: knot times must not decrease')
        if rates is not None:
            rates = np.asarray(rates, dtype=float)
            if rates.ndim == 1:
                rates = rates[:, None]
            if rates.shape != vals.shape:
                raise ValueError(f'piecewise-linear function: rates shape {rates.shape} '
                                 f'differs from values shape {vals.shape}')
            if not np.all(np.isfinite(rates)):
                raise ValueError('piecewise-linear function: rates must be finite')
        self.times_s = times
        self.values = vals
        self.rates = rates

    @property
    def width(self):
        """Return the number of components of the value."""
        return self.values.shape[1]

    def sample(self, t_s):
        """Return (values (m, k), rates (m, k)) at the times t_s (scalar or array)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        times = self.times_s
        n = times.size
        out = np.empty((t.size, self.width))
        rate = np.zeros((t.size, self.width))
        if n == 1:
            out[:] = self.values[0]
            return out, rate
        idx = np.clip(np.searchsorted(times, t, side='right') - 1, 0, n - 2)
        t0 = times[idx]
        t1 = times[idx + 1]
        span = t1 - t0
        inside = (t >= times[0]) & (t < times[-1]) & (span > 0.0)
        safe_span = np.where(span > 0.0, span, 1.0)
        frac = np.clip((t - t0) / safe_span, 0.0, 1.0)[:, None]
        v0 = self.values[idx]
        v1 = self.values[idx + 1]
        out[:] = v0 + frac * (v1 - v0)
        before = t < times[0]
        after = t >= times[-1]
        out[before] = self.values[0]
        out[after] = self.values[-1]
        if self.rates is None:
            slope = (v1 - v0) / safe_span[:, None]
        else:
            r0 = self.rates[idx]
            r1 = self.rates[idx + 1]
            slope = r0 + frac * (r1 - r0)
        rate[inside] = slope[inside]
        return out, rate

    def value(self, t_s):
        """Return the value at one time, an array of k components."""
        return self.sample(t_s)[0][0]


@dataclasses.dataclass(frozen=True)
class WheelSetpoint:
    """Wheel references at one instant: absolute angles (rad) and rates (rad/s)."""

    left_rad: float
    right_rad: float
    left_rate_rad_s: float
    right_rate_rad_s: float


class WheelReference:
    """Absolute wheel angle references for both wheels, rad relative to the start pose."""

    end_time_s = 0.0

    def sample_many(self, t_s):
        """Return (positions (m, 2) rad, rates (m, 2) rad/s) at the times t_s."""
        raise NotImplementedError

    def sample(self, t_s):
        """Return the `WheelSetpoint` at one time."""
        pos, rate = self.sample_many(t_s)
        return WheelSetpoint(float(pos[0, 0]), float(pos[0, 1]),
                             float(rate[0, 0]), float(rate[0, 1]))

    def points(self, period_s, end_s=None):
        """
        Return (times (m,), positions (m, 2), rates (m, 2)) sampled every period_s.

        The form a `trajectory_msgs/JointTrajectory` or `BalanceLoop.set_trajectory`
        takes; the samples run from 0 to `end_s` (default: the reference's end).
        """
        if not period_s > 0.0:
            raise ValueError(f'sampling period must be positive, got {period_s}')
        end = self.end_time_s if end_s is None else float(end_s)
        count = int(math.floor(end / period_s + 1e-9)) + 1
        times = np.arange(count) * period_s
        pos, rate = self.sample_many(times)
        return times, pos, rate


class PiecewiseWheelReference(WheelReference):
    """Wheel references as a piecewise-linear path (steps, ramps, reference files)."""

    def __init__(self, times_s, left_rad, right_rad, left_rate=None, right_rate=None):
        """Build from knots; a repeated knot time is a step (right-continuous)."""
        if (left_rate is None) != (right_rate is None):
            raise ValueError('wheel reference: give rates for both wheels or for neither')
        rates = None
        if left_rate is not None:
            rates = np.column_stack([left_rate, right_rate])
        self.path = PiecewiseLinear(times_s, np.column_stack([left_rad, right_rad]), rates)
        self.end_time_s = float(self.path.times_s[-1])

    def sample_many(self, t_s):
        """Return (positions (m, 2) rad, rates (m, 2) rad/s) at the times t_s."""
        return self.path.sample(t_s)


class SineWheelReference(WheelReference):
    """Left = amplitude sin(2 pi f t), right = -left (paper VI.C)."""

    def __init__(self, amplitude_rad, frequency_hz, end_time_s):
        """Build the opposite-wheel sine of the given amplitude and frequency."""
        self.amplitude_rad = float(amplitude_rad)
        self.frequency_hz = float(frequency_hz)
        self.end_time_s = float(end_time_s)

    def sample_many(self, t_s):
        """Return (positions (m, 2) rad, rates (m, 2) rad/s) at the times t_s."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        w = 2.0 * math.pi * self.frequency_hz
        left = self.amplitude_rad * np.sin(w * t)
        left_rate = self.amplitude_rad * w * np.cos(w * t)
        return (np.column_stack([left, -left]), np.column_stack([left_rate, -left_rate]))


@dataclasses.dataclass(frozen=True)
class Move:
    """
    One scored reference move of the left wheel (the right one is its mirror).

    The reference goes from `from_rad` at `start_s` to `to_rad` at `end_s` (equal
    times: a step) and holds until `hold_end_s`. Settling time is counted from
    `end_s`; overshoot is scored over [`start_s`, `hold_end_s`].
    """

    start_s: float
    end_s: float
    from_rad: float
    to_rad: float
    hold_end_s: float

    @property
    def size_rad(self):
        """Return the signed size of the move, rad."""
        return self.to_rad - self.from_rad


@dataclasses.dataclass(frozen=True)
class CmdVelSegment:
    """Body velocity command held over [start_s, end_s): speed m/s, yaw rate rad/s."""

    start_s: float
    end_s: float
    linear_m_s: float
    angular_rad_s: float


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """
    A horizontal push: force_n held over [start_s, start_s + duration_s).

    `height_m` is the distance from the axle along the body axis where it acts;
    None means the payload's height at the present stroke.
    """

    start_s: float
    duration_s: float
    force_n: float
    height_m: float = None

    @property
    def impulse_ns(self):
        """Return the impulse of the push, N s."""
        return self.force_n * self.duration_s


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything that defines one scored run apart from vehicle and controller."""

    name: str
    duration_s: float
    wheel_reference: WheelReference
    payload_setpoint: PiecewiseLinear
    cmd_vel_script: tuple = ()
    disturbances: tuple = ()
    moves: tuple = ()
    metrics: frozenset = frozenset()
    startup_s: float = STARTUP_S
    # One encoder count of the vehicle it was built for (rad): the settling band's floor.
    encoder_count_rad: float = None

    def wheel_setpoint(self, t_s):
        """Return the `WheelSetpoint` at t_s."""
        return self.wheel_reference.sample(t_s)

    def payload_setpoint_m(self, t_s):
        """Return the payload setpoint Q (m) at t_s."""
        return float(self.payload_setpoint.value(t_s)[0])

    def cmd_vel(self, t_s):
        """
        Return the (linear m/s, angular rad/s) command at t_s, or None outside the script.

        None means the scenario does not drive by cmd_vel at that time.
        """
        if not self.cmd_vel_script:
            return None
        for seg in self.cmd_vel_script:
            if seg.start_s <= t_s < seg.end_s:
                return seg.linear_m_s, seg.angular_rad_s
        return 0.0, 0.0

    def disturbance_at(self, t_s):
        """Return the `Disturbance` active at t_s, or None."""
        for dist in self.disturbances:
            if dist.start_s <= t_s < dist.start_s + dist.duration_s:
                return dist
        return None

    def applies(self, metric_key):
        """Return True if the metric key is scored in this scenario."""
        return metric_key in self.metrics


def payload_top_speed_m_s(params):
    """Return the actuator's top payload speed, m/s (max step rate x step length)."""
    return params.actuator_max_step_rate * params.step_length_m


def _payload_cycles(params, start_s, cycles):
    """Knots of `cycles` full strokes 0 -> top -> 0 at top speed with dwells."""
    stroke = params.stroke_steps * params.step_length_m
    ramp_s = stroke / payload_top_speed_m_s(params)
    times = [0.0, start_s]
    values = [0.0, 0.0]
    t = start_s
    for _ in range(cycles):
        t += ramp_s
        times.append(t)
        values.append(stroke)
        t += PAYLOAD_DWELL_S
        times.append(t)
        values.append(stroke)
        t += ramp_s
        times.append(t)
        values.append(0.0)
        t += PAYLOAD_DWELL_S
        times.append(t)
        values.append(0.0)
    return PiecewiseLinear(times, values), t


def _still_reference(end_s):
    return PiecewiseWheelReference([0.0, end_s], [0.0, 0.0], [0.0, 0.0])


def _no_payload():
    return PiecewiseLinear([0.0], [0.0])


def cmd_vel_script_reference(script, params, end_s):
    """
    Return the wheel reference that integrates a cmd_vel script without shaping.

    The controller adds acceleration limits on top; this is the unshaped path, used
    to draw the intended motion and to check the script.
    """
    times = [0.0]
    left = [0.0]
    right = [0.0]
    t = 0.0
    for seg in script:
        if seg.start_s > t:
            times.append(seg.start_s)
            left.append(left[-1])
            right.append(right[-1])
        rate_l, rate_r = kinematics.wheel_rates(seg.linear_m_s, seg.angular_rad_s, params)
        span = seg.end_s - seg.start_s
        times.append(seg.end_s)
        left.append(left[-1] + rate_l * span)
        right.append(right[-1] + rate_r * span)
        t = seg.end_s
    if end_s > t:
        times.append(end_s)
        left.append(left[-1])
        right.append(right[-1])
    return PiecewiseWheelReference(times, left, right)


def _truncate(moves, duration_s):
    kept = []
    for move in moves:
        if move.start_s < duration_s:
            kept.append(dataclasses.replace(move, hold_end_s=min(move.hold_end_s, duration_s)))
    return tuple(kept)


def _step(params, duration_s, **_):
    duration = 20.0 if duration_s is None else duration_s
    a = STEP_AMPLITUDE_RAD
    t1 = STEP_TIME_S
    end = max(duration, t1)
    ref = PiecewiseWheelReference([0.0, t1, t1, end], [0.0, 0.0, a, a], [0.0, 0.0, -a, -a])
    moves = _truncate((Move(t1, t1, 0.0, a, end),), duration)
    return Scenario('step', duration, ref, _no_payload(), moves=moves,
                    metrics=_COMMON_METRICS | _STEP_METRICS)


def _staged(params, duration_s, **_):
    duration = 100.0 if duration_s is None else duration_s
    times = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 70.0, 80.0, 100.0]
    left = [0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 0.0, 0.0]
    ref = PiecewiseWheelReference(times, left, [-x for x in left])
    moves = (Move(0.0, 10.0, 0.0, 1.0, 20.0), Move(20.0, 30.0, 1.0, 2.0, 40.0),
             Move(40.0, 50.0, 2.0, 3.0, 70.0), Move(70.0, 80.0, 3.0, 0.0, 100.0))
    if duration > 100.0:
        moves = moves[:-1] + (dataclasses.replace(moves[-1], hold_end_s=duration),)
    return Scenario('staged', duration, ref, _no_payload(), moves=_truncate(moves, duration),
                    metrics=_COMMON_METRICS | _STEP_METRICS)


def _sine(params, duration_s, **_):
    duration = 100.0 if duration_s is None else duration_s
    ref = SineWheelReference(SINE_AMPLITUDE_RAD, SINE_FREQUENCY_HZ, duration)
    return Scenario('sine', duration, ref, _no_payload(), metrics=_COMMON_METRICS)


def _payload(params, duration_s, **_):
    profile, end = _payload_cycles(params, STARTUP_S, PAYLOAD_CYCLES)
    duration = end + 2.0 if duration_s is None else duration_s
    return Scenario('payload', duration, _still_reference(duration), profile,
                    metrics=_COMMON_METRICS | _PAYLOAD_METRICS)


def _push(params, duration_s, impulse_ns=DEFAULT_PUSH_IMPULSE_NS, **_):
    impulse = float(impulse_ns)
    if not math.isfinite(impulse):
        raise ValueError(f'push impulse must be finite, got {impulse_ns}')
    duration = PUSH_TIME_S + PUSH_RECOVERY_WINDOW_S if duration_s is None else duration_s
    if duration <= PUSH_TIME_S + PUSH_HOLD_S:
        raise ValueError(f'push scenario duration {duration} s ends before the push does '
                         f'({PUSH_TIME_S} s + {PUSH_HOLD_S} s)')
    push = Disturbance(PUSH_TIME_S, PUSH_HOLD_S, impulse / PUSH_HOLD_S)
    return Scenario('push', duration, _still_reference(duration), _no_payload(),
                    disturbances=(push,),
                    metrics=_COMMON_METRICS | _PAYLOAD_METRICS | _PUSH_METRICS)


def drive_script():
    """
    Return the drive scenario's cmd_vel script and the time the payload is at the top.

    The payload is raised first (standing still); then 0.2 m/s forward for 5 s, a
    90 deg turn on the spot, 0.2 m/s back for 5 s, stop, with pauses between.
    """
    t = STARTUP_S + DRIVE_PAUSE_S
    forward = CmdVelSegment(t, t + DRIVE_TIME_S, DRIVE_SPEED_M_S, 0.0)
    t = forward.end_s + DRIVE_PAUSE_S
    turn = CmdVelSegment(t, t + DRIVE_TURN_RAD / DRIVE_TURN_RATE_RAD_S, 0.0,
                         DRIVE_TURN_RATE_RAD_S)
    t = turn.end_s + DRIVE_PAUSE_S
    back = CmdVelSegment(t, t + DRIVE_TIME_S, -DRIVE_SPEED_M_S, 0.0)
    return (forward, turn, back)


def _drive(params, duration_s, **_):
    stroke = params.stroke_steps * params.step_length_m
    ramp_s = stroke / payload_top_speed_m_s(params)
    lift = PiecewiseLinear([0.0, STARTUP_S, STARTUP_S + ramp_s], [0.0, 0.0, stroke])
    script = tuple(dataclasses.replace(seg, start_s=seg.start_s + ramp_s,
                                       end_s=seg.end_s + ramp_s) for seg in drive_script())
    end = script[-1].end_s + 3.0
    duration = end if duration_s is None else duration_s
    ref = cmd_vel_script_reference(script, params, max(duration, end))
    return Scenario('drive', duration, ref, lift, cmd_vel_script=script,
                    metrics=_COMMON_METRICS | _PAYLOAD_METRICS)


def _combined(params, duration_s, **_):
    duration = 100.0 if duration_s is None else duration_s
    ref = SineWheelReference(SINE_AMPLITUDE_RAD, SINE_FREQUENCY_HZ, duration)
    profile, _ = _payload_cycles(params, STARTUP_S, PAYLOAD_CYCLES)
    return Scenario('combined', duration, ref, profile,
                    metrics=_COMMON_METRICS | _PAYLOAD_METRICS)


_BUILDERS = {
    'step': _step, 'staged': _staged, 'sine': _sine, 'payload': _payload,
    'push': _push, 'drive': _drive, 'combined': _combined,
}


def build_scenario(name, params, duration_s=None, impulse_ns=DEFAULT_PUSH_IMPULSE_NS):
    """
    Build the named scenario for a vehicle (`VehicleParams`).

    `duration_s` overrides the scenario's run length (moves past it are not scored);
    `impulse_ns` is the push scenario's impulse (force held for 0.1 s at payload
    height). Unknown names and non-positive durations raise ValueError.
    """
    if name not in _BUILDERS:
        raise ValueError(f'unknown scenario {name!r} (known: {", ".join(SCENARIO_NAMES)})')
    if duration_s is not None:
        duration_s = float(duration_s)
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f'scenario duration must be positive and finite, got {duration_s}')
    scenario = _BUILDERS[name](params, duration_s, impulse_ns=impulse_ns)
    return dataclasses.replace(scenario, encoder_count_rad=params.encoder_count_rad)


def scenario_from_reference(name, reference, duration_s=None, payload_setpoint=None):
    """
    Build a scored scenario around a loaded wheel reference (a reference file).

    Scored like `sine`: tracking, tilt, estimator, energy; payload metrics when a
    payload profile is given.
    """
    duration = reference.end_time_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f'scenario duration must be positive and finite, got {duration}')
    metrics = _COMMON_METRICS
    if payload_setpoint is None:
        payload_setpoint = _no_payload()
    else:
        metrics = metrics | _PAYLOAD_METRICS
    return Scenario(name, duration, reference, payload_setpoint, metrics=metrics)
