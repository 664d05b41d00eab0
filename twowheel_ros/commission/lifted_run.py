"""
Driving the lifted wheels through the MD25 and recording what the board reports.

Both wheels get the same byte sequence (each fitted on its own); bytes go through
the calibration's channel map and motor inversions, counts come back through its
encoder map, so the record is per wheel with + forward. The board's acceleration
register is read back and used by the fit; the motors are stopped at the end and on
any error.
"""

import dataclasses

import numpy as np

# Longer than the MD25 ramp from full speed to stop at the slowest setting used (0.64 s).
SETTLE_S = 0.7


@dataclasses.dataclass
class LiftedRecord:
    """Per-sample bytes (forward +), counts and currents (left, right), battery (V)."""

    sample_s: float
    bytes_per_sample: np.ndarray
    counts: np.ndarray
    currents_a: np.ndarray
    battery_v: float
    accel: int


def channel_bytes(calibration, left_byte, right_byte):
    """Return the MD25 (speed 1, speed 2) bytes that drive the wheels with these bytes."""
    return tuple(max(-128, min(127, int(b)))
                 for b in calibration.channel_volts(left_byte, right_byte))


def record_lifted_run(robot, calibration, bytes_per_sample, sample_s, read_currents=True):
    """Drive both lifted wheels with the byte sequence; return a `LiftedRecord`."""
    md25 = robot.md25
    battery_v = md25.read_battery_v()
    accel = md25.read_accel()
    n = len(bytes_per_sample)
    counts = np.zeros((n, 2))
    currents = np.zeros((n, 2))
    # The fit starts from a stopped output: let any earlier command ramp out first.
    robot.stop_motors()
    robot.advance(SETTLE_S)
    md25.reset_encoders()
    try:
        for k, byte in enumerate(bytes_per_sample):
            md25.write_speeds(*channel_bytes(calibration, int(byte), int(byte)))
            robot.advance(sample_s)
            counts[k] = calibration.wheel_counts(*md25.read_counters())
            if read_currents:
                currents[k] = calibration.wheel_currents(*md25.read_currents_a())
    finally:
        robot.stop_motors()
    return LiftedRecord(sample_s, np.asarray(bytes_per_sample), counts, currents, battery_v,
                        accel)
