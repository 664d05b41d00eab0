"""
Safety supervisor: trips on a fault, forces 0 V and stays tripped until reset.

Triggers: |tilt| beyond a limit; a sensor whose newest sample is older than the
timeout (stale data, judged by the samples' own timestamps); a NaN or infinity in
any value it is shown; an estimator that diverged (tilt variance above a limit, or
the accelerometer innovation beyond a number of sigmas for many samples in a row,
or the estimator reporting not ok).

Without a gyro the model alone carries the tilt while the accelerometer is out, and
the filter's tilt variance says how well: `tilt_var_after_accel_gap` gives the
variance it reaches after a given gap, the default variance limit of the loop.
"""

import dataclasses
import functools
import math

from twowheel_ros.control.estimator import EstimatorConfig
from twowheel_ros.control.estimator import TiltEstimator

# How long the model is trusted to carry the tilt without the accelerometer, s.
ACCEL_GAP_HOLD_S = 0.3
# Samples that bring the filter to its steady variance before the gap (2 s at 200 Hz).
_SETTLE_SAMPLES = 400


@functools.lru_cache(maxsize=8)
def tilt_var_after_accel_gap(vehicle, period_s, gap_s=ACCEL_GAP_HOLD_S):
    """
    Return the tilt variance (rad^2) after `gap_s` s without the accelerometer.

    The filter (default tuning) settles at rest on both sensors, then predicts on
    the encoders and the volts alone; the variance recursion does not depend on the
    values fused, nor on the friction feed-forward (left out: it costs time). The
    smallest over the stroke is returned, so the limit is reached within `gap_s` at
    any payload height.
    """
    smallest = math.inf
    est = TiltEstimator(vehicle, period_s, EstimatorConfig(friction_feedforward=False))
    for q_m in (0.0, vehicle.actuator_stroke):
        est.reset(0.0, (0.0, 0.0))
        for _ in range(_SETTLE_SAMPLES):
            est.update((0.0, vehicle.gravity), (0.0, 0.0), (0.0, 0.0), q_m)
        for _ in range(max(1, round(gap_s / period_s))):
            last = est.update(None, (0.0, 0.0), (0.0, 0.0), q_m)
        smallest = min(smallest, last.theta_var)
    return smallest


@dataclasses.dataclass
class SupervisorConfig:
    """Trip limits: tilt (rad), sample age (s), tilt variance (rad^2), innovation."""

    max_tilt_rad: float = math.radians(15.0)
    sensor_timeout_s: float = 0.1
    max_tilt_var_rad2: float = math.radians(5.0) ** 2
    max_innovation_sigma: float = 6.0
    innovation_trip_samples: int = 40

    def validate(self):
        """Raise ValueError naming a limit out of range."""
        for name in ('max_tilt_rad', 'sensor_timeout_s', 'max_tilt_var_rad2',
                     'max_innovation_sigma'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'supervisor {name} must be positive, got {value!r}')
        if self.max_tilt_rad >= math.pi / 2:
            raise ValueError(f'supervisor max_tilt_rad must be below pi/2, got '
                             f'{self.max_tilt_rad}')
        if int(self.innovation_trip_samples) < 1:
            raise ValueError(f'supervisor innovation_trip_samples must be >= 1, got '
                             f'{self.innovation_trip_samples}')


class Supervisor:
    """Latching fault monitor; `check` returns True while it is safe to drive."""

    def __init__(self, config=None):
        """Create untripped with the given SupervisorConfig."""
        self.config = config if config is not None else SupervisorConfig()
        self.config.validate()
        self.reset()

    def reset(self):
        """Clear the latch and the counters."""
        self.tripped = False
        self.reason = ''
        self.trip_time_s = None
        self._bad_innovations = 0
        self._reported = True

    def new_trip(self):
        """Return the reason of a trip not yet reported, once; else None."""
        if not self.tripped or self._reported:
            return None
        self._reported = True
        return self.reason

    def trip(self, t_s, reason):
        """Trip now for `reason` (the first reason is kept)."""
        if not self.tripped:
            self.tripped = True
            self.reason = reason
            self.trip_time_s = t_s
            self._reported = False

    def check(self, t_s, estimate=None, stamps=None, values=None):
        """
        Check one sample; return True if not tripped.

        estimate: a TiltEstimate (or None); stamps: {sensor name: time of its newest
        sample in s, None if none yet}; values: {name: number or sequence of numbers}
        that must all be finite.
        """
        if self.tripped:
            return False
        cfg = self.config
        for name, value in (values or {}).items():
            seq = value if isinstance(value, (tuple, list)) else (value,)
            for v in seq:
                if v is None:
                    continue
                if not math.isfinite(float(v)):
                    self.trip(t_s, f'non-finite value in {name}: {v}')
                    return False
        for name, stamp in (stamps or {}).items():
            if stamp is None or not math.isfinite(float(stamp)):
                self.trip(t_s, f'stale sensor data: no valid {name} sample')
                return False
            age = t_s - stamp
            if age > cfg.sensor_timeout_s:
                self.trip(t_s, f'stale sensor data: {name} is {age:.3f} s old '
                               f'(timeout {cfg.sensor_timeout_s} s)')
                return False
        if estimate is not None:
            for field in ('theta_rad', 'rate_rad_s', 'theta_var', 'rate_var'):
                v = getattr(estimate, field)
                if not math.isfinite(v):
                    self.trip(t_s, f'non-finite estimate {field}: {v}')
                    return False
            if not estimate.ok:
                self.trip(t_s, 'estimator reports not ok')
                return False
            if abs(estimate.theta_rad) > cfg.max_tilt_rad:
                self.trip(t_s, f'tilt {math.degrees(estimate.theta_rad):.1f} deg beyond the '
                               f'limit {math.degrees(cfg.max_tilt_rad):.1f} deg')
                return False
            if estimate.theta_var > cfg.max_tilt_var_rad2:
                self.trip(t_s, f'estimator diverged: tilt variance {estimate.theta_var:.3g} '
                               f'rad^2 above {cfg.max_tilt_var_rad2:.3g}')
                return False
            sigma = estimate.innovation_sigma
            if math.isfinite(sigma) and abs(sigma) > cfg.max_innovation_sigma:
                self._bad_innovations += 1
            elif math.isfinite(sigma):
                self._bad_innovations = 0
            if self._bad_innovations >= cfg.innovation_trip_samples:
                self.trip(t_s, f'estimator diverged: accelerometer innovation beyond '
                               f'{cfg.max_innovation_sigma} sigma for '
                               f'{self._bad_innovations} samples')
                return False
        return True
