"""
Wheel reference trajectories loaded from a CSV or YAML file, validated.

A reference file gives absolute wheel angles (rad, relative to the pose when the
controller was enabled, as on the `wheel_trajectory` topic) over time, optionally
their rates (rad/s, used as velocity feed-forward) and a payload setpoint (m).
Between points the references are interpolated linearly; after the last point they
hold.

CSV format (extension `.csv`)::

    # Lines starting with '#' and blank lines are ignored.
    time_s,left_wheel_joint,right_wheel_joint,left_wheel_joint_velocity,right_wheel_joint_velocity
    0.0,0.0,0.0,0.0,0.0
    1.0,0.1,-0.1,0.1,-0.1

The first other line is the header. Columns, in any order: `time_s` (s) and
`left_wheel_joint`, `right_wheel_joint` (rad) are required;
`left_wheel_joint_velocity` and `right_wheel_joint_velocity` (rad/s) are optional
but come together; `payload_joint` (m) is optional. Every row has one value per
header column.

YAML format (extension `.yaml` or `.yml`), the shape of a JointTrajectory::

    joint_names: [left_wheel_joint, right_wheel_joint]   # payload_joint optional
    points:
      - time_from_start: 0.0          # s
        positions: [0.0, 0.0]         # one per joint name, rad (payload: m)
        velocities: [0.0, 0.0]        # optional; on every point or on none
      - time_from_start: 1.0
        positions: [0.1, -0.1]

Rules for both: `left_wheel_joint` and `right_wheel_joint` exactly once each (no
other names but `payload_joint`), at least one point, every number finite, times
non-negative and strictly increasing. A file that breaks a rule is refused with
`ReferenceFileError` (a ValueError) naming the file, the line and the reason.
"""

import csv
import dataclasses
import math
import os

import numpy as np
import yaml

from twowheel_ros.model import joints  # noqa: I100
from twowheel_ros.scenarios.catalogue import PiecewiseLinear
from twowheel_ros.scenarios.catalogue import PiecewiseWheelReference

LEFT_JOINT = joints.LEFT_WHEEL_JOINT
RIGHT_JOINT = joints.RIGHT_WHEEL_JOINT
PAYLOAD_JOINT = joints.PAYLOAD_JOINT
TIME_COLUMN = 'time_s'
VELOCITY_SUFFIX = '_velocity'
_WHEEL_JOINTS = (LEFT_JOINT, RIGHT_JOINT)
_KNOWN_JOINTS = (LEFT_JOINT, RIGHT_JOINT, PAYLOAD_JOINT)
_CSV_COLUMNS = (TIME_COLUMN, LEFT_JOINT, RIGHT_JOINT, LEFT_JOINT + VELOCITY_SUFFIX,
                RIGHT_JOINT + VELOCITY_SUFFIX, PAYLOAD_JOINT)


class ReferenceFileError(ValueError):
    """A reference file that breaks the format; names file, line (or None) and reason."""

    def __init__(self, source, line, reason):
        """Store the location and build the message `source:line: reason`."""
        self.source = source
        self.line = line
        self.reason = reason
        where = source if line is None else f'{source}:{line}'
        super().__init__(f'{where}: {reason}')


@dataclasses.dataclass(frozen=True)
class ReferenceData:
    """
    A validated reference: times (s), wheel positions (n, 2) rad, optional rest.

    `velocities` (n, 2) rad/s and `payload_m` (n,) are None when the file has none.
    """

    source: str
    times_s: np.ndarray
    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray = None
    payload_m: np.ndarray = None

    def wheel_reference(self):
        """Return the `PiecewiseWheelReference` through the points."""
        pos = self.positions_rad
        vel = self.velocities_rad_s
        if vel is None:
            return PiecewiseWheelReference(self.times_s, pos[:, 0], pos[:, 1])
        return PiecewiseWheelReference(self.times_s, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1])

    def payload_setpoint(self):
        """Return the payload setpoint profile (`PiecewiseLinear`, m), or None."""
        if self.payload_m is None:
            return None
        return PiecewiseLinear(self.times_s, self.payload_m)


def _number(value, source, line, what):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ReferenceFileError(source, line, f'{what} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ReferenceFileError(source, line, f'{what} must be finite, got {value}')
    return value


def _check_times(times, lines, source):
    if not times:
        raise ReferenceFileError(source, None, 'no points: a reference needs at least one')
    if times[0] < 0.0:
        raise ReferenceFileError(source, lines[0], f'time {times[0]} s is negative')
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise ReferenceFileError(
                source, lines[i], f'time {times[i]} s is not after the previous point '
                f'({times[i - 1]} s): times must increase strictly')


def _build(source, times, positions, velocities, payload):
    return ReferenceData(
        source=source,
        times_s=np.asarray(times, dtype=float),
        positions_rad=np.asarray(positions, dtype=float).reshape(-1, 2),
        velocities_rad_s=(None if velocities is None
                          else np.asarray(velocities, dtype=float).reshape(-1, 2)),
        payload_m=None if payload is None else np.asarray(payload, dtype=float),
    )


def parse_reference_csv(text, source='<csv>'):
    """Parse and validate the CSV form; return `ReferenceData`."""
    header = None
    header_line = None
    rows = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped or stripped.startswith('#'):
            continue
        fields = [f.strip() for f in next(csv.reader([raw]))]
        if header is None:
            header = fields
            header_line = line_no
            continue
        rows.append((line_no, fields))
    if header is None:
        raise ReferenceFileError(source, None, 'empty file: no header line')
    seen = set()
    for name in header:
        if name not in _CSV_COLUMNS:
            raise ReferenceFileError(source, header_line,
                                     f'unknown column {name!r} (known: {", ".join(_CSV_COLUMNS)})')
        if name in seen:
            raise ReferenceFileError(source, header_line, f'column {name!r} appears twice')
        seen.add(name)
    for name in (TIME_COLUMN,) + _WHEEL_JOINTS:
        if name not in seen:
            raise ReferenceFileError(source, header_line, f'missing column {name!r}')
    vel_cols = [j + VELOCITY_SUFFIX for j in _WHEEL_JOINTS]
    has_vel = [c in seen for c in vel_cols]
    if any(has_vel) and not all(has_vel):
        raise ReferenceFileError(source, header_line,
                                 f'give both {vel_cols[0]!r} and {vel_cols[1]!r} or neither')
    col = {name: i for i, name in enumerate(header)}
    times, lines, positions, velocities, payload = [], [], [], [], []
    for line_no, fields in rows:
        if len(fields) != len(header):
            raise ReferenceFileError(source, line_no, f'{len(fields)} values but the header '
                                     f'has {len(header)} columns')
        values = {}
        for name, i in col.items():
            try:
                number = float(fields[i])
            except ValueError:
                raise ReferenceFileError(source, line_no, f'{name}: {fields[i]!r} is not a '
                                         'number') from None
            values[name] = _number(number, source, line_no, name)
        times.append(values[TIME_COLUMN])
        lines.append(line_no)
        positions.append([values[LEFT_JOINT], values[RIGHT_JOINT]])
        if all(has_vel):
            velocities.append([values[c] for c in vel_cols])
        if PAYLOAD_JOINT in col:
            payload.append(values[PAYLOAD_JOINT])
    _check_times(times, lines, source)
    return _build(source, times, positions, velocities if all(has_vel) else None,
                  payload if PAYLOAD_JOINT in col else None)


class _LinedDict(dict):
    """A YAML mapping that remembers the line of each value and of itself."""

    line = None
    lines = None


class _LineLoader(yaml.SafeLoader):
    """A safe loader whose mappings carry line numbers and refuse duplicate keys."""


def _construct_lined_mapping(loader, node):
    loader.flatten_mapping(node)
    mapping = _LinedDict()
    mapping.line = node.start_mark.line + 1
    mapping.lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in mapping:
            raise ReferenceFileError(loader.name, key_node.start_mark.line + 1,
                                     f'key {key!r} appears twice')
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.lines[key] = value_node.start_mark.line + 1
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                            _construct_lined_mapping)


def _vector(value, count, source, line, what):
    if not isinstance(value, list):
        raise ReferenceFileError(source, line, f'{what} must be a list, got {value!r}')
    if len(value) != count:
        raise ReferenceFileError(source, line, f'{what} has {len(value)} values, expected '
                                 f'{count} (one per joint name)')
    return [_number(v, source, line, f'{what}[{i}]') for i, v in enumerate(value)]


def parse_reference_yaml(text, source='<yaml>'):
    """Parse and validate the YAML form; return `ReferenceData`."""
    loader = _LineLoader(text)
    loader.name = source
    try:
        data = loader.get_single_data()
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        line = None if mark is None else mark.line + 1
        raise ReferenceFileError(source, line, f'not valid YAML: {err}') from err
    finally:
        loader.dispose()
    if not isinstance(data, _LinedDict):
        raise ReferenceFileError(source, None, 'the file must be a mapping with joint_names '
                                 'and points')
    for key in data:
        if key not in ('joint_names', 'points'):
            raise ReferenceFileError(source, data.lines[key], f'unknown key {key!r} (known: '
                                     'joint_names, points)')
    for key in ('joint_names', 'points'):
        if key not in data:
            raise ReferenceFileError(source, data.line, f'missing key {key!r}')
    names = data['joint_names']
    names_line = data.lines['joint_names']
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ReferenceFileError(source, names_line, 'joint_names must be a list of names')
    for name in names:
        if name not in _KNOWN_JOINTS:
            raise ReferenceFileError(source, names_line, f'unknown joint {name!r} (known: '
                                     f'{", ".join(_KNOWN_JOINTS)})')
        if names.count(name) > 1:
            raise ReferenceFileError(source, names_line, f'joint {name!r} appears twice')
    for name in _WHEEL_JOINTS:
        if name not in names:
            raise ReferenceFileError(source, names_line, f'joint_names lacks {name!r}')
    points = data['points']
    if not isinstance(points, list):
        raise ReferenceFileError(source, data.lines['points'], 'points must be a list')
    index = {name: i for i, name in enumerate(names)}
    wheel_idx = [index[LEFT_JOINT], index[RIGHT_JOINT]]
    times, lines, positions, velocities, payload = [], [], [], [], []
    has_vel = None
    for k, point in enumerate(points):
        if not isinstance(point, _LinedDict):
            raise ReferenceFileError(source, data.lines['points'],
                                     f'point {k} must be a mapping, got {point!r}')
        for key in point:
            if key not in ('time_from_start', 'positions', 'velocities'):
                raise ReferenceFileError(source, point.lines[key], f'point {k}: unknown key '
                                         f'{key!r} (known: time_from_start, positions, '
                                         'velocities)')
        for key in ('time_from_start', 'positions'):
            if key not in point:
                raise ReferenceFileError(source, point.line, f'point {k}: missing {key!r}')
        t = _number(point['time_from_start'], source, point.lines['time_from_start'],
                    f'point {k}: time_from_start')
        pos = _vector(point['positions'], len(names), source, point.lines['positions'],
                      f'point {k}: positions')
        if has_vel is None:
            has_vel = 'velocities' in point
        elif has_vel != ('velocities' in point):
            raise ReferenceFileError(source, point.line, f'point {k}: velocities must be '
                                     'given on every point or on none')
        times.append(t)
        lines.append(point.line)
        positions.append([pos[i] for i in wheel_idx])
        if PAYLOAD_JOINT in index:
            payload.append(pos[index[PAYLOAD_JOINT]])
        if has_vel:
            vel = _vector(point['velocities'], len(names), source, point.lines['velocities'],
                          f'point {k}: velocities')
            velocities.append([vel[i] for i in wheel_idx])
    _check_times(times, lines, source)
    return _build(source, times, positions, velocities if has_vel else None,
                  payload if PAYLOAD_JOINT in index else None)


def load_reference_file(path):
    """Load and validate a reference file; the extension picks CSV or YAML."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in ('.csv', '.yaml', '.yml'):
        raise ReferenceFileError(path, None, f'unknown extension {ext!r}: use .csv, .yaml '
                                 'or .yml')
    try:
        with open(path, 'r', encoding='utf-8') as stream:
            text = stream.read()
    except OSError as err:
        raise ReferenceFileError(path, None, f'cannot read: {err.strerror}') from err
    except UnicodeDecodeError as err:
        raise ReferenceFileError(path, None, f'not UTF-8 text: {err.reason}') from err
    if ext == '.csv':
        return parse_reference_csv(text, source=path)
    return parse_reference_yaml(text, source=path)


def write_reference_csv(path, times_s, positions_rad, velocities_rad_s=None):
    """Write a reference in the CSV form (the inverse of `parse_reference_csv`)."""
    times = np.asarray(times_s, dtype=float)
    pos = np.asarray(positions_rad, dtype=float).reshape(-1, 2)
    header = [TIME_COLUMN, LEFT_JOINT, RIGHT_JOINT]
    columns = [times, pos[:, 0], pos[:, 1]]
    if velocities_rad_s is not None:
        vel = np.asarray(velocities_rad_s, dtype=float).reshape(-1, 2)
        header += [LEFT_JOINT + VELOCITY_SUFFIX, RIGHT_JOINT + VELOCITY_SUFFIX]
        columns += [vel[:, 0], vel[:, 1]]
    with open(os.fspath(path), 'w', encoding='utf-8', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(header)
        for row in zip(*columns):
            writer.writerow([repr(float(v)) for v in row])
