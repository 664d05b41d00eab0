"""
Wheel trajectories on their way in: bounds, incremental conversion, re-sends.

A trajectory arrives as a point source: `stamp_ns`, `joint_names`, `point_count`
known up front, and `next_point()` -> (time_from_start_s, positions, velocities)
read one at a time (ros/infra/trajectory_wire.py reads them straight from the
serialized message). `TrajectoryConversion` turns a source into arrays a
bounded number of points at a time, so that a large trajectory costs the control
loop at most a fixed amount of work per period; `TrajectoryIntake` holds the one
trajectory waiting to be converted, refuses one that is too large before reading a
point, and recognises a re-send of the trajectory in force. `check_bounds` is what
`BalanceLoop.set_trajectory` enforces on every trajectory: point count, duration,
magnitude of positions and rates, and the distance of the first point from the
reference in force.
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.model import joints

WHEEL_JOINTS = joints.WHEEL_JOINTS
# More joint names than any wheel trajectory needs: a message with more is refused
# before its names are compared.
MAX_JOINT_NAMES = 64


@dataclasses.dataclass(frozen=True)
class TrajectoryLimits:
    """What a wheel trajectory may hold (the loop's trajectory_max_* tunables)."""

    max_points: int
    max_duration_s: float
    max_position_rad: float
    max_rate_rad_s: float
    max_jump_rad: float

    @classmethod
    def from_params(cls, p):
        """Return the limits from the loop's tunables `p`."""
        return cls(p['trajectory_max_points'], p['trajectory_max_duration_s'],
                   p['trajectory_max_position_rad'], p['trajectory_max_rate_rad_s'],
                   p['trajectory_max_jump_rad'])


def check_bounds(times_s, positions_rad, rates_rad_s, limits, current_ref_rad):
    """
    Raise ValueError naming the first bound a trajectory breaks, else return None.

    times (m,) s, positions (m, 2) rad, rates (m, 2) rad/s or None; current_ref_rad
    is the (left, right) reference in force, which the first point may not be
    farther from than limits.max_jump_rad.
    """
    times = np.asarray(times_s, dtype=float).reshape(-1)
    pos = np.asarray(positions_rad, dtype=float)
    if times.size > limits.max_points:
        raise ValueError(f'trajectory: {times.size} points, more than '
                         f'trajectory_max_points {limits.max_points}')
    if times.size and times[-1] > limits.max_duration_s:
        raise ValueError(f'trajectory: lasts {times[-1]:g} s, longer than '
                         f'trajectory_max_duration_s {limits.max_duration_s:g} s')
    _check_magnitude(pos, limits.max_position_rad, 'position', 'rad',
                     'trajectory_max_position_rad')
    if rates_rad_s is not None:
        _check_magnitude(np.asarray(rates_rad_s, dtype=float), limits.max_rate_rad_s,
                         'rate', 'rad/s', 'trajectory_max_rate_rad_s')
    if pos.size:
        jump = float(np.max(np.abs(pos[0] - np.asarray(current_ref_rad, dtype=float))))
        if not jump <= limits.max_jump_rad:
            raise ValueError(f'trajectory: first point {jump:g} rad from the reference in '
                             f'force, more than trajectory_max_jump_rad '
                             f'{limits.max_jump_rad:g} rad')


def _check_magnitude(values, bound, what, unit, name):
    with np.errstate(invalid='ignore'):
        bad = np.flatnonzero(~np.all(np.abs(values) <= bound, axis=-1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f'trajectory: point {k} has a {what} of {values[k].tolist()} '
                         f'{unit}, beyond {name} {bound:g} {unit}')


@dataclasses.dataclass
class ConvertedTrajectory:
    """A wheel trajectory ready for BalanceLoop.set_trajectory."""

    stamp_ns: int
    times_s: np.ndarray
    positions_rad: np.ndarray
    rates_rad_s: np.ndarray = None
    fingerprint: object = None

    @property
    def duration_s(self):
        """Return the time of the last point (s from the start)."""
        return float(self.times_s[-1])


class TrajectoryConversion:
    """
    Convert one point source into a ConvertedTrajectory, `budget` points per `advance`.

    Joints may come in any order but must include both wheel joints exactly once
    (other joints are ignored); times must not decrease (a repeat is a step);
    every value must be finite; velocities on every point or on none. A breach
    raises ValueError naming the point and the reason.
    """

    def __init__(self, source, max_points):
        """Check the source's header (names, point count); raise ValueError if refused."""
        count = source.point_count
        if count > max_points:
            raise ValueError(f'wheel_trajectory: {count} points, more than '
                             f'trajectory_max_points {max_points}: refused unread')
        if count == 0:
            raise ValueError('wheel_trajectory: no points')
        names = source.joint_names
        if len(names) > MAX_JOINT_NAMES:
            raise ValueError(f'wheel_trajectory: {len(names)} joint names, more than '
                             f'{MAX_JOINT_NAMES}')
        names = list(names)
        for joint in WHEEL_JOINTS:
            if names.count(joint) != 1:
                raise ValueError(
                    f'wheel_trajectory: joint_names {names} must hold {joint!r} exactly once')
        self._source = source
        self._joints = len(names)
        self._left = names.index(WHEEL_JOINTS[0])
        self._right = names.index(WHEEL_JOINTS[1])
        # Python lists while reading (a numpy item store costs more than the read).
        self._times = []
        self._pos = []
        self._rates = None
        self._done = 0
        self.count = count

    @property
    def finished(self):
        """Return True once every point has been read."""
        return self._done == self.count

    def advance(self, budget=None):
        """Read at most `budget` points (None = all); return how many were read."""
        start = self._done
        stop = self.count if budget is None else min(self.count, start + int(budget))
        left, right, joints = self._left, self._right, self._joints
        for k in range(start, stop):
            t_s, positions, velocities = self._source.next_point()
            if len(positions) != joints:
                raise ValueError(f'wheel_trajectory: point {k} has {len(positions)} '
                                 f'positions for {joints} joints')
            if k == 0 and len(velocities):
                self._rates = []
            with_vel = self._rates is not None
            if (len(velocities) > 0) != with_vel or (with_vel and len(velocities) != joints):
                raise ValueError(f'wheel_trajectory: point {k}: velocities must be on every '
                                 'point (one per joint) or on none')
            if k and t_s < self._times[-1]:
                raise ValueError(f'wheel_trajectory: point {k} time_from_start {t_s} s is '
                                 f'before the previous point ({self._times[-1]} s)')
            self._times.append(t_s)
            self._pos.append((positions[left], positions[right]))
            if with_vel:
                self._rates.append((velocities[left], velocities[right]))
        self._done = stop
        return stop - start

    def result(self):
        """Return the ConvertedTrajectory (all points read); raise ValueError if not finite."""
        if not self.finished:
            raise RuntimeError('trajectory conversion not finished')
        pos = np.array(self._pos, dtype=float)
        rates = None if self._rates is None else np.array(self._rates, dtype=float)
        finite = np.all(np.isfinite(pos))
        if rates is not None:
            finite = finite and np.all(np.isfinite(rates))
        if not finite:
            raise ValueError('wheel_trajectory: a position or velocity is not finite')
        return ConvertedTrajectory(self._source.stamp_ns, np.array(self._times), pos, rates)


def convert_all(source, max_points=math.inf):
    """Return the ConvertedTrajectory of a whole point source (ValueError if refused)."""
    conversion = TrajectoryConversion(source, max_points)
    conversion.advance()
    return conversion.result()


class TrajectoryIntake:
    """
    The wheel trajectories a node received: one waiting, one converting, one in force.

    `offer` only stores (constant time, for a subscription callback); `advance`
    converts at most `budget` points and returns a ConvertedTrajectory when one is
    complete. A newer offer replaces one not yet complete (counted `superseded`);
    an offer identical to the trajectory in force (same fingerprint) while it runs
    is a re-send for a late subscriber, not a restart (counted `duplicates`).
    Refusals are counted and the last reason kept for diagnostics.
    """

    def __init__(self, open_source=None):
        """Create empty; `open_source(offered)` returns the point source (default: itself)."""
        self._open = open_source if open_source is not None else (lambda source: source)
        self._pending = None      # (source, fingerprint, received_s)
        self._converting = None   # (TrajectoryConversion, fingerprint)
        self._in_force = None     # (fingerprint, end time s)
        self.received = 0
        self.accepted = 0
        self.refused = 0
        self.duplicates = 0
        self.superseded = 0
        self.points_read = 0
        self.last_refusal = ''

    @property
    def busy(self):
        """Return True while a trajectory waits or is being converted."""
        return self._pending is not None or self._converting is not None

    def offer(self, source, fingerprint, received_s):
        """Store a received trajectory (a point source and what identifies it)."""
        self.received += 1
        if self._pending is not None or self._converting is not None:
            self.superseded += 1
            self._converting = None
        self._pending = (source, fingerprint, received_s)

    def advance(self, max_points, budget=None):
        """
        Convert at most `budget` points (None = all); return a ConvertedTrajectory or None.

        Raises ValueError with the reason when the trajectory is refused (counted).
        """
        if self._pending is not None:
            source, fingerprint, received_s = self._pending
            self._pending = None
            in_force = self._in_force
            if in_force is not None and in_force[0] == fingerprint and received_s <= in_force[1]:
                self.duplicates += 1
                return None
            try:
                self._converting = (TrajectoryConversion(self._open(source), max_points),
                                    fingerprint)
            except ValueError as exc:
                self._refuse(exc)
        if self._converting is None:
            return None
        conversion, fingerprint = self._converting
        try:
            self.points_read += conversion.advance(budget)
            if not conversion.finished:
                return None
            self._converting = None
            converted = conversion.result()
        except ValueError as exc:
            self._converting = None
            self._refuse(exc)
        converted.fingerprint = fingerprint
        return converted

    def _refuse(self, exc):
        self.refused += 1
        self.last_refusal = str(exc)
        raise exc

    def refuse(self, reason):
        """Count a trajectory refused after its conversion (by the loop's bounds)."""
        self.refused += 1
        self.last_refusal = str(reason)

    def in_force(self, fingerprint, end_s):
        """Note the trajectory now followed (until end_s), to recognise its re-sends."""
        self.accepted += 1
        self._in_force = (fingerprint, end_s)
