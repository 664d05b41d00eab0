"""
The volts the MD25 applies, as far as the filter can know them: bytes, ramp and ticks.

The board takes the newest speed byte only at its 25 ms ticks and moves its output
toward it by at most the acceleration register per tick (`md25.output`). The filter
is given the volts of every byte written, but not where the board's ticks fall within
the control periods (the board's clock is its own). So the model keeps replicas of
the output stage whose ticks fall at PHASES evenly spread phases of the tick interval
and returns the mean of their outputs over each period: the expected applied volts
when the phase is unknown and uniform. At a 5 ms period that weighs the command of the
last period 1/10, the four before it 1/5 each and the one before those 1/10, where the
byte alone puts all the weight on the last command, which has not reached the motors
yet in four periods of five.
"""

import math

from twowheel_ros.devices.md25 import output as md25_output

# Tick phases the model averages over (a tick in the middle of each fifth of the
# interval: at 200 Hz, one in each control period).
PHASES = 5


class Md25InputModel:
    """Expected MD25 output volts over each control period (module docstring)."""

    def __init__(self, period_s, battery_v, accel=md25_output.ACCEL_MAX,
                 tick_s=md25_output.RAMP_TICK_S):
        """Create for the control period (s), the battery (V, the bytes' scale), the tick."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s must be positive, got {period_s}')
        if not (math.isfinite(battery_v) and battery_v > 0.0):
            raise ValueError(f'battery_v must be positive, got {battery_v}')
        self._accel = accel
        self._battery_v = float(battery_v)
        self._phases_s = [(i + 0.5) * tick_s / PHASES for i in range(PHASES)]
        self._period_s = float(period_s)
        self._tick_s = float(tick_s)
        self.reset()

    def reset(self):
        """Start from a stopped board (both outputs 0)."""
        # The volts given are whole bytes already: the replicas do not round again.
        self._stages = [[md25_output.Md25OutputStage(self._accel, quantise=False)
                         for _ in range(2)] for _ in range(PHASES)]
        self._count = 0

    def period(self, volts_l, volts_r):
        """
        Return (left, right) mean volts over the period whose command is (volts_l, volts_r).

        Call once per control period with the volts of the bytes written at its start.
        """
        battery = self._battery_v
        targets = (md25_output.volts_to_speed(volts_l, battery, quantise=False),
                   md25_output.volts_to_speed(volts_r, battery, quantise=False))
        period = self._period_s
        tick = self._tick_s
        t0 = self._count * period
        t1 = t0 + period
        self._count += 1
        sums = [0.0, 0.0]
        for stages, phase in zip(self._stages, self._phases_s):
            first = phase + math.ceil((t0 - phase) / tick - 1e-9) * tick
            for k, stage in enumerate(stages):
                stage.set_target(targets[k])
                t = t0
                at = first
                while at < t1 - 1e-12:
                    # Each tick of this phase within the period: the output before it
                    # counts for the time up to it, then the board ramps toward the byte.
                    sums[k] += stage.output * (at - t)
                    stage.advance(tick)
                    t = at
                    at += tick
                sums[k] += stage.output * (t1 - t)
        scale = 1.0 / (PHASES * period)
        return (md25_output.speed_to_volts(sums[0] * scale, battery),
                md25_output.speed_to_volts(sums[1] * scale, battery))
