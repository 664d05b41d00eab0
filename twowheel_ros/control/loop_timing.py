"""
The control loop's own timing: measured period, jitter, compute time, deadline misses.

Each step reports when it started and when its command left (wall clock, s). A
step misses its deadline when its command took longer than one control period
to leave, or, for a loop that runs on its own timer, when it started more than
`tolerance` periods late after the previous one. A loop that steps once per
sensor sample (the sim graph) is paced by the samples, so only its compute time
counts there. `report` returns the figures since the last report and the totals.
"""

import math


class LoopTiming:
    """Counts steps and deadline misses; period and compute statistics per report."""

    def __init__(self, period_s, tolerance=0.5, paced_by_samples=False):
        """Create for a nominal `period_s`; a timer step may start `tolerance` periods late."""
        self.period_s = float(period_s)
        self.tolerance = float(tolerance)
        self.paced_by_samples = bool(paced_by_samples)
        self.steps = 0
        self.misses = 0
        self._last_start_s = None
        self._reset_window()

    def _reset_window(self):
        self._n = 0
        self._sum = 0.0
        self._sum_sq = 0.0
        self._max_period = 0.0
        self._compute_sum = 0.0
        self._compute_max = 0.0
        self._steps_window = 0
        self._misses_window = 0

    def step(self, start_s, end_s):
        """Record a step that started and ended at these wall times (s); True if it missed."""
        missed = end_s - start_s > self.period_s
        if self._last_start_s is not None:
            interval = start_s - self._last_start_s
            self._n += 1
            self._sum += interval
            self._sum_sq += interval * interval
            self._max_period = max(self._max_period, interval)
            if not self.paced_by_samples and interval > self.period_s * (1.0 + self.tolerance):
                missed = True
        self._last_start_s = start_s
        compute = end_s - start_s
        self._compute_sum += compute
        self._compute_max = max(self._compute_max, compute)
        self.steps += 1
        self._steps_window += 1
        if missed:
            self.misses += 1
            self._misses_window += 1
        return missed

    def report(self):
        """Return the figures since the previous call: period in ms, jitter = its std."""
        n = self._n
        mean = self._sum / n if n else math.nan
        var = max(self._sum_sq / n - mean * mean, 0.0) if n else math.nan
        out = {
            'steps': self.steps,
            'deadline_misses': self.misses,
            'window_steps': self._steps_window,
            'window_deadline_misses': self._misses_window,
            'period_mean_ms': 1e3 * mean,
            'period_jitter_ms': 1e3 * math.sqrt(var) if n else math.nan,
            'period_max_ms': 1e3 * self._max_period if n else math.nan,
            'compute_mean_ms': (1e3 * self._compute_sum / self._steps_window
                                if self._steps_window else math.nan),
            'compute_max_ms': 1e3 * self._compute_max if self._steps_window else math.nan,
        }
        self._reset_window()
        return out
