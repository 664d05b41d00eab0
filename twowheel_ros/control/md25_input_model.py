"""
The volts the MD25 applies, as far as the loop can know them: bytes, ramp and ticks.

The board takes the newest speed byte only at its 25 ms ticks and moves its output
toward it by at most the acceleration register per tick (`md25.output`). The loop
knows every byte it wrote, but not where the board's ticks fall within its control
periods (the board's clock is its own). So the model keeps one replica of the output
stage per tick phase, a tick in the middle of each of the control periods that make
up a tick interval, and returns their mean: the expected applied volts when the phase
is unknown and uniform. Over one period that weighs the command of the last period
1/10, the four before it 1/5 each and the one before those 1/10 (with a 5 ms period),
where the byte alone puts all the weight on the last command, which has not reached
the motors yet in four periods of five.
"""

from twowheel_ros.devices.md25 import output as md25_output


class Md25InputModel:
    """Expected MD25 output volts over each control period (module docstring)."""

    def __init__(self, period_s, accel=md25_output.ACCEL_MAX,
                 tick_s=md25_output.RAMP_TICK_S):
        """Create for the control period (s), the acceleration register and the tick (s)."""
        phases = round(tick_s / period_s)
        if phases < 1 or abs(phases * period_s - tick_s) > 1e-9:
            raise ValueError(f'the MD25 tick {tick_s} s must be a whole number of control '
                             f'periods {period_s} s')
        self._stages = [(md25_output.Md25OutputStage(accel), md25_output.Md25OutputStage(accel))
                        for _ in range(phases)]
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
        due = self._count % len(self._stages)
        self._count += 1
        sum_l = 0.0
        sum_r = 0.0
        for i, (left, right) in enumerate(self._stages):
            left.target = speed_l
            right.target = speed_r
            if i == due:
                # This phase ticks mid-period: half the period at the old output.
                before_l, before_r = left.output, right.output
                left.advance(self._tick_s)
                right.advance(self._tick_s)
                sum_l += 0.5 * (before_l + left.output)
                sum_r += 0.5 * (before_r + right.output)
            else:
                sum_l += left.output
                sum_r += right.output
        n = len(self._stages)
        return (md25_output.speed_to_volts(sum_l / n, battery_v),
                md25_output.speed_to_volts(sum_r / n, battery_v))
