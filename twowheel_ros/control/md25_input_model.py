"""
The volts the MD25 applies, as far as the loop can know them: bytes, ramp and ticks.

The board takes the newest speed byte only at its 25 ms ticks and moves its output
toward it by at most the acceleration register per tick (`md25.output`). The loop
knows every byte it wrote, but not where the board's ticks fall within its control
periods (the board's clock is its own). So the model keeps replicas of the output
stage whose ticks fall at PHASES evenly spread phases of the tick interval and returns
the mean of their outputs over each period: the expected applied volts when the phase
is unknown and uniform. At a 5 ms period that weighs the command of the last period
1/10, the four before it 1/5 each and the one before those 1/10, where the byte alone
puts all the weight on the last command, which has not reached the motors yet in four
periods of five.
"""

import math

from twowheel_ros.devices.md25 import output as md25_output

# Tick phases the model averages over (a tick in the middle of each fifth of the
# interval: at 200 Hz, one in each control period).
PHASES = 5


class Md25InputModel:
    """Expected MD25 output volts over each control period (module docstring)."""

    def __init__(self, period_s, accel=md25_output.ACCEL_MAX,
                 tick_s=md25_output.RAMP_TICK_S):
        """Create for the control period (s), the acceleration register and the tick (s)."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s must be positive, got {period_s}')
        self._stages = [(md25_output.Md25OutputStage(accel), md25_output.Md25OutputStage(accel))
                        for _ in range(PHASES)]
        self._phases_s = [(i + 0.5) * tick_s / PHASES for i in range(PHASES)]
        self._period_s = float(period_s)
        self._tick_s = float(tick_s)
        self._count = 0

    def reset(self):
        """Start from a stopped board (both outputs 0)."""
        for left, right in self._stages:
            left.target = left.output = 0.0
            right.target = right.output = 0.0
        self._count = 0

    def period(self, volts_l, volts_r, battery_v):
        """
        Return (left, right) mean volts over the period the command (volts) was written for.

        Call once per control period with the command sent at its start.
        """
        speed_l = md25_output.volts_to_speed(volts_l, battery_v)
        speed_r = md25_output.volts_to_speed(volts_r, battery_v)
        period = self._period_s
        tick = self._tick_s
        t0 = self._count * period
        t1 = t0 + period
        self._count += 1
        sum_l = 0.0
        sum_r = 0.0
        for (left, right), phase in zip(self._stages, self._phases_s):
            left.target = speed_l
            right.target = speed_r
            t = t0
            at = phase + math.ceil((t0 - phase) / tick - 1e-9) * tick
            while at < t1 - 1e-12:
                # Each tick of this phase within the period: the output before it counts
                # for the time up to it.
                sum_l += left.output * (at - t)
                sum_r += right.output * (at - t)
                left.advance(tick)
                right.advance(tick)
                t = at
                at += tick
            sum_l += left.output * (t1 - t)
            sum_r += right.output * (t1 - t)
        scale = 1.0 / (PHASES * period)
        return (md25_output.speed_to_volts(sum_l * scale, battery_v),
                md25_output.speed_to_volts(sum_r * scale, battery_v))
