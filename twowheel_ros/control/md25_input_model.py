"""
The volts the MD25 applies, as far as the filter can know them: bytes, ramp and ticks.

The board takes the newest speed byte only at its 25 ms ticks and moves its output
toward it by at most the acceleration register per tick (`md25.output`). The filter
is given the volts of every byte written, but not where the board's ticks fall within
the control periods (the board's clock is its own). So the model keeps replicas of
the output stage whose ticks fall at evenly spread phases of the tick interval and
returns the mean of their outputs over each period: the expected applied volts when
the phase is unknown and uniform. At a 5 ms period that weighs the command of the
last period 1/10, the four before it 1/5 each and the one before those 1/10, where the
byte alone puts all the weight on the last command, which has not reached the motors
yet in four periods of five.

The replicas sit in the middle of the intervals between consecutive multiples of the
largest step that divides both the period and the tick (`tick_phase_step_s`): as a
tick moves within one of them it crosses no period boundary, so a period's mean is
linear in its position and the middle gives the exact expectation, at any period
(5 replicas at 5 and 10 ms, 2 at 12.5 ms). The variance of a period's mean over the
uniform phase is the model's own error, which the filter takes as noise on the volts
it predicts with. Being linear in the tick's position within each interval, it is
exact too: the variance of the replicas' means plus, per replica, the slope's share
(the jumps at its ticks in the period, times the interval's width) squared over 12.
"""

import math

from twowheel_ros.devices.md25 import output as md25_output

# At most this many replicas (a tick phase resolved to 1 ms): periods that share no
# longer step with the tick (e.g. 1/150 s) are averaged over this grid instead.
MAX_PHASES = 25


def tick_phase_step_s(period_s, tick_s=md25_output.RAMP_TICK_S):
    """Return the largest step (s) that divides both the period and the tick, to 1 ns."""
    period_ns = round(period_s * 1e9)
    tick_ns = round(tick_s * 1e9)
    if not (period_ns > 0 and tick_ns > 0):
        raise ValueError(f'period {period_s} s and tick {tick_s} s must be positive')
    step_ns = math.gcd(period_ns, tick_ns)
    if abs(period_ns * 1e-9 - period_s) > 1e-12 or abs(tick_ns * 1e-9 - tick_s) > 1e-12:
        step_ns = 1
    return step_ns * 1e-9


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
        phases = min(MAX_PHASES, max(1, round(tick_s / tick_phase_step_s(period_s, tick_s))))
        self._phases_s = [(i + 0.5) * tick_s / phases for i in range(phases)]
        self._period_s = float(period_s)
        self._tick_s = float(tick_s)
        self.reset()

    @property
    def phases(self):
        """Return the number of tick phases the model averages over."""
        return len(self._phases_s)

    def reset(self):
        """Start from a stopped board (both outputs 0)."""
        # The volts given are whole bytes already: the replicas do not round again.
        self._stages = [[md25_output.Md25OutputStage(self._accel, quantise=False)
                         for _ in range(2)] for _ in self._phases_s]
        self._count = 0
        # Variance (V^2) over the tick phase of the last period's common ((l + r) / 2)
        # and differential ((r - l) / 2) mean volts.
        self.common_var_v2 = 0.0
        self.diff_var_v2 = 0.0

    def period(self, volts_l, volts_r):
        """
        Return (left, right) mean volts over the period whose command is (volts_l, volts_r).

        Call once per control period with the volts of the bytes written at its start;
        `common_var_v2` and `diff_var_v2` then hold the variance (V^2) of that period's
        common and differential mean volts over the unknown tick phase.
        """
        battery = self._battery_v
        targets = (md25_output.volts_to_speed(volts_l, battery, quantise=False),
                   md25_output.volts_to_speed(volts_r, battery, quantise=False))
        period = self._period_s
        tick = self._tick_s
        t0 = self._count * period
        t1 = t0 + period
        self._count += 1
        means = []
        # Per replica, the jumps of its outputs at its ticks in the period: moving the
        # ticks by dt within their interval moves the period's mean by -jumps dt / period.
        jumps = []
        for stages, phase in zip(self._stages, self._phases_s):
            first = phase + math.ceil((t0 - phase) / tick - 1e-9) * tick
            sums = [0.0, 0.0]
            jump = [0.0, 0.0]
            for k, stage in enumerate(stages):
                stage.set_target(targets[k])
                t = t0
                at = first
                while at < t1 - 1e-12:
                    # Each tick of this phase within the period: the output before it
                    # counts for the time up to it, then the board ramps toward the byte.
                    before = stage.output
                    sums[k] += before * (at - t)
                    stage.advance(tick)
                    jump[k] += stage.output - before
                    t = at
                    at += tick
                sums[k] += stage.output * (t1 - t)
            means.append((sums[0] / period, sums[1] / period))
            jumps.append(jump)
        n = len(means)
        mean_l = sum(m[0] for m in means) / n
        mean_r = sum(m[1] for m in means) / n
        scale = md25_output.speed_to_volts(1.0, battery)
        # A uniform position over an interval of width w: variance (slope w)^2 / 12.
        within = (tick / n / period) ** 2 / 12.0
        self.common_var_v2 = scale ** 2 * sum(
            (0.5 * (m[0] + m[1] - mean_l - mean_r)) ** 2 + within * (0.5 * (j[0] + j[1])) ** 2
            for m, j in zip(means, jumps)) / n
        self.diff_var_v2 = scale ** 2 * sum(
            (0.5 * (m[1] - m[0] - mean_r + mean_l)) ** 2 + within * (0.5 * (j[1] - j[0])) ** 2
            for m, j in zip(means, jumps)) / n
        return (md25_output.speed_to_volts(mean_l, battery),
                md25_output.speed_to_volts(mean_r, battery))
