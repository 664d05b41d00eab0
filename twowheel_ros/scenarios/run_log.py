"""
The time-series record of one closed-loop run and its CSV form.

One row per control sample k, all values at t_k in SI units: the references the
controller was given, the simulator's ground truth (absolute wheel angles, tilt,
payload stroke and their rates), what the controller saw and decided (estimated and
naive tilt, the volts it computed for [t_k, t_k+1], the payload target), and the
plant's running totals (electrical energy, lost steps, roller contact). The headless
runner writes it and the ROS report tool reads it back, so `RUN_LOG_COLUMNS` is a
contract: add columns at the end only.

CSV form: one header line with the column names, then one line per sample; floats
are written with `repr` so that a file read back is bit-identical; `status` is text;
a value that was not available is written as `nan`.
"""

import csv
import math
import os

import numpy as np

# (name, meaning). Booleans are stored as 0.0 / 1.0.
RUN_LOG_FIELDS = (
    ('t_s', 'sample time t_k, s'),
    ('ref_left_rad', 'left wheel reference, absolute angle, rad'),
    ('ref_right_rad', 'right wheel reference, absolute angle, rad'),
    ('ref_left_rate_rad_s', 'left wheel reference rate, rad/s'),
    ('ref_right_rate_rad_s', 'right wheel reference rate, rad/s'),
    ('true_left_rad', 'true absolute left wheel angle dL, rad'),
    ('true_right_rad', 'true absolute right wheel angle dR, rad'),
    ('true_theta_rad', 'true tilt theta, rad'),
    ('true_payload_m', 'true payload stroke Q, m'),
    ('true_left_rate_rad_s', 'true dL rate, rad/s'),
    ('true_right_rate_rad_s', 'true dR rate, rad/s'),
    ('true_theta_rate_rad_s', 'true tilt rate, rad/s'),
    ('true_payload_rate_m_s', 'true payload rate, m/s'),
    ('enc_left_counts', 'left encoder counts as read'),
    ('enc_right_counts', 'right encoder counts as read'),
    ('est_theta_rad', 'estimated tilt, rad'),
    ('est_theta_rate_rad_s', 'estimated tilt rate, rad/s'),
    ('naive_theta_rad', 'naive atan2(-fx, fz) tilt from the accelerometer, rad'),
    ('volts_left', 'left motor voltage commanded for [t_k, t_k+1], V'),
    ('volts_right', 'right motor voltage commanded for [t_k, t_k+1], V'),
    ('payload_setpoint_m', 'payload setpoint given to the controller, m'),
    ('payload_target_m', 'payload target the controller sent to the actuator, m'),
    ('cmd_linear_m_s', 'cmd_vel speed given to the controller, m/s (nan: none)'),
    ('cmd_angular_rad_s', 'cmd_vel yaw rate given to the controller, rad/s (nan: none)'),
    ('disturbance_force_n', 'horizontal push force applied over [t_k, t_k+1], N'),
    ('on_roller', '1 if the body rests on an auxiliary roller at t_k'),
    ('roller_contact_s', 'cumulative time on a roller, s'),
    ('energy_j', 'cumulative electrical energy drawn by both motors, J'),
    ('lost_steps', 'cumulative actuator steps lost'),
    ('status', 'controller status text'),
)
RUN_LOG_COLUMNS = tuple(name for name, _ in RUN_LOG_FIELDS)
_TEXT_COLUMNS = ('status',)
_NUMERIC_COLUMNS = tuple(c for c in RUN_LOG_COLUMNS if c not in _TEXT_COLUMNS)


class RunLog:
    """A column-oriented record of a run: append one row per control sample."""

    def __init__(self):
        """Create an empty log with the `RUN_LOG_COLUMNS`."""
        self._rows = {name: [] for name in RUN_LOG_COLUMNS}

    def __len__(self):
        """Return the number of samples."""
        return len(self._rows['t_s'])

    def append(self, **values):
        """
        Append one sample; missing numeric columns are nan, missing status ''.

        Unknown column names raise ValueError (a typo would otherwise lose data).
        """
        unknown = set(values) - set(RUN_LOG_COLUMNS)
        if unknown:
            raise ValueError(f'run log: unknown column(s) {", ".join(sorted(unknown))}')
        if 't_s' not in values:
            raise ValueError('run log: every sample needs t_s')
        for name in _NUMERIC_COLUMNS:
            value = values.get(name)
            self._rows[name].append(math.nan if value is None else float(value))
        self._rows['status'].append(str(values.get('status', '')))

    def column(self, name):
        """Return one column: a float numpy array, or a list of str for `status`."""
        if name not in self._rows:
            raise ValueError(f'run log: unknown column {name!r}')
        if name in _TEXT_COLUMNS:
            return list(self._rows[name])
        return np.asarray(self._rows[name], dtype=float)

    def arrays(self):
        """Return a dict of every column (numpy arrays; `status` a list of str)."""
        return {name: self.column(name) for name in RUN_LOG_COLUMNS}

    def write_csv(self, path):
        """Write the log as CSV (header line, then one line per sample)."""
        with open(os.fspath(path), 'w', encoding='utf-8', newline='') as stream:
            writer = csv.writer(stream, lineterminator='\n')
            writer.writerow(RUN_LOG_COLUMNS)
            columns = [self._rows[name] for name in RUN_LOG_COLUMNS]
            for row in zip(*columns):
                writer.writerow([v if isinstance(v, str) else repr(v) for v in row])


def read_run_log_csv(path):
    """Read a run log written by `RunLog.write_csv`; ValueError with the line if malformed."""
    path = os.fspath(path)
    log = RunLog()
    with open(path, 'r', encoding='utf-8', newline='') as stream:
        reader = csv.reader(stream)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f'{path}: empty run log (no header)') from None
        if tuple(header) != RUN_LOG_COLUMNS:
            missing = [c for c in RUN_LOG_COLUMNS if c not in header]
            extra = [c for c in header if c not in RUN_LOG_COLUMNS]
            raise ValueError(f'{path}:1: header does not match the run log columns '
                             f'(missing: {missing}, unknown: {extra})')
        for line_no, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise ValueError(f'{path}:{line_no}: {len(row)} values, expected {len(header)}')
            values = {}
            for name, text in zip(header, row):
                if name in _TEXT_COLUMNS:
                    values[name] = text
                    continue
                try:
                    values[name] = float(text)
                except ValueError:
                    raise ValueError(f'{path}:{line_no}: {name}: {text!r} is not a '
                                     'number') from None
            log.append(**values)
    return log
