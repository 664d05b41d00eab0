"""
What a fault run showed: the trace of one run and the verdicts drawn from it.

A `Trace` holds, per control sample, the true tilt, whether the body lay on its roller
and the volts the motor board really put out, plus every diagnostic status and log
line the graph produced, each with the simulated time it appeared. The verdicts
measure from the fault's onset:

- detection: the first WARN/ERROR diagnostic, warning/error log line, or rise of an
  error counter a diagnostic carries (retries, errors, rejections) after onset;
- safe stop: the first time from which the board's outputs stay at 0 V to the end;
- ride-through: upright (|tilt| below the bound, never on the roller) and no stop.
"""

import dataclasses
import math

DIAG_WARN = 1
DIAG_ERROR = 2
# rcl_interfaces/Log levels.
LOG_WARN = 30
LOG_ERROR = 40
UPRIGHT_TILT_RAD = math.radians(15.0)
# A diagnostic value whose key holds one of these counts faults; a rise reports one.
COUNTER_WORDS = ('error', 'retr', 'nack', 'reject', 'drop', 'timeout', 'fault', 'lost',
                 'reset', 'brown', 'refused', 'clamp', 'mismatch')
# The loop's wall-clock deadline reports: in a run stepped faster than real time they
# tell of the machine's load, not of the fault.
WALL_CLOCK_WORDS = ('deadline',)


def _wall_clock(text):
    return any(word in text for word in WALL_CLOCK_WORDS)


def _number(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


@dataclasses.dataclass
class Sample:
    """One control sample of a run: time, true tilt, roller contact, board output volts."""

    t_s: float
    pitch_rad: float
    on_roller: bool
    motor_volts: tuple


@dataclasses.dataclass
class Event:
    """A diagnostic status (level 0-3, its key-values) or a log line (rcl level 10-50)."""

    t_s: float
    level: int
    source: str
    text: str
    values: dict = None


@dataclasses.dataclass
class Trace:
    """Everything one run showed; `ignore_sources` are statuses not about the robot."""

    samples: list = dataclasses.field(default_factory=list)
    diagnostics: list = dataclasses.field(default_factory=list)
    logs: list = dataclasses.field(default_factory=list)
    ignore_sources: tuple = ('sim: simulator',)

    def alarms(self, since_s):
        """Return the reports of a fault from `since_s` on, by time (module docstring)."""
        diag = [e for e in self.diagnostics if e.t_s >= since_s - 1e-9
                and e.level >= DIAG_WARN and e.source not in self.ignore_sources
                and not _wall_clock(e.text)]
        logs = [e for e in self.logs if e.t_s >= since_s - 1e-9 and e.level >= LOG_WARN
                and not _wall_clock(e.text)]
        return sorted(diag + logs + self._counter_rises(since_s), key=lambda e: e.t_s)

    def _counter_rises(self, since_s):
        last = {}
        rises = []
        for event in self.diagnostics:
            if event.source in self.ignore_sources:
                continue
            for key, text in (event.values or {}).items():
                value = _number(text)
                if (value is None or not any(word in key for word in COUNTER_WORDS)
                        or _wall_clock(key)):
                    continue
                before = last.get((event.source, key), 0.0)
                last[(event.source, key)] = value
                if event.t_s >= since_s - 1e-9 and value > before:
                    rises.append(Event(event.t_s, DIAG_WARN, event.source,
                                       f'{key} rose to {text}'))
        return rises

    def detect_s(self, onset_s):
        """Return the time from onset to the first alarm, s (None: nothing reported)."""
        alarms = self.alarms(onset_s)
        return None if not alarms else max(0.0, alarms[0].t_s - onset_s)

    def safe_stop_s(self, onset_s):
        """Return the time from onset until the outputs stay at 0 V to the end (None: never)."""
        stop_t = None
        for sample in self.samples:
            if sample.t_s < onset_s - 1e-9:
                continue
            idle = all(abs(v) < 1e-9 for v in sample.motor_volts)
            if idle and stop_t is None:
                stop_t = sample.t_s
            elif not idle:
                stop_t = None
        return None if stop_t is None else max(0.0, stop_t - onset_s)

    def worst_tilt_rad(self, since_s=0.0):
        """Return the largest |true tilt| from `since_s` on, rad."""
        return max((abs(s.pitch_rad) for s in self.samples if s.t_s >= since_s - 1e-9),
                   default=0.0)

    def fell(self, since_s=0.0):
        """Return True if the body touched its roller from `since_s` on."""
        return any(s.on_roller for s in self.samples if s.t_s >= since_s - 1e-9)

    def upright(self, since_s=0.0, bound_rad=UPRIGHT_TILT_RAD):
        """Return True if the tilt stayed within `bound_rad` and off the roller."""
        return not self.fell(since_s) and self.worst_tilt_rad(since_s) < bound_rad

    def first_error(self, since_s, logs=False, level=DIAG_ERROR):
        """Return the first diagnostic of `level` or above (or warning log) from `since_s`."""
        if logs:
            found = [e for e in self.logs if e.t_s >= since_s - 1e-9 and e.level >= LOG_WARN]
        else:
            found = [e for e in self.diagnostics if e.t_s >= since_s - 1e-9
                     and e.level >= level and e.source not in self.ignore_sources]
        return None if not found else f'{found[0].source}: {found[0].text}'


def _fmt_s(value):
    return 'none' if value is None else f'{value:.3f} s'


def judge_ride_through(trace, onset_s, need_alarm=True):
    """
    Return (passed, observed) for a fault the robot must ride through upright.

    Passed: upright from onset to the end, no safe stop, and (with `need_alarm`) the
    fault reported by a diagnostic or a log line.
    """
    tilt_deg = math.degrees(trace.worst_tilt_rad(onset_s))
    detect = trace.detect_s(onset_s)
    stop = trace.safe_stop_s(onset_s)
    upright = trace.upright(onset_s)
    alarms = trace.alarms(onset_s)
    first = f'; first report: {alarms[0].source}: {alarms[0].text}' if alarms else ''
    observed = (f'{"upright" if upright else "FELL"}, worst tilt {tilt_deg:.2f} deg, '
                f'{"stopped" if stop is not None else "kept driving"}, '
                f'{len(alarms)} reports{first}')
    passed = upright and stop is None and (detect is not None or not need_alarm)
    return passed, observed


def judge_safe_stop(trace, onset_s, within_s, level=DIAG_ERROR):
    """
    Return (passed, observed) for a fault that must stop the motors and latch.

    Passed: the outputs reach 0 V within `within_s` of onset and stay there to the end
    (latched), the reason is on `diagnostics` (a status of `level` or above, ERROR
    unless the part's contract says WARN) and in the log.
    """
    stop = trace.safe_stop_s(onset_s)
    diag = trace.first_error(onset_s, level=level)
    log = trace.first_error(onset_s, logs=True)
    tilt_deg = math.degrees(trace.worst_tilt_rad(onset_s))
    missing = f'no {"ERROR" if level >= DIAG_ERROR else "WARN"} status'
    observed = (f'stop after {_fmt_s(stop)} (latched to the end: '
                f'{"yes" if stop is not None else "no"}), worst tilt {tilt_deg:.1f} deg'
                f'{", fell onto the roller" if trace.fell(onset_s) else ""}; '
                f'diagnostics: {diag or missing}; log: {log or "no log line"}')
    passed = stop is not None and stop <= within_s and diag is not None and log is not None
    return passed, observed
