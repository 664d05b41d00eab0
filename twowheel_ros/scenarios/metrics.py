"""
The scores of doc/scenarios.md, computed from a run's time series (ground truth).

Definitions (angles reported in deg, lengths in mm, as metrics.json names them):

- settling time: for each scored reference move, the time after the move ends
  (for a step: after the step) from which the wheel angle error stays inside the band
  until the move's hold ends; band = 2 % of the move for ideal sensors, max(2 %, one
  encoder count) for realistic ones. The crossing into the band is interpolated
  between samples. The score is the worst over both wheels and all moves; a move
  still outside the band at the end of its hold has not settled (`settled` false and
  `settling_time_s` null).
- overshoot: the peak of the wheel angle beyond the move's target, in the move's
  direction, over the move and its hold, in % of the move (0 when it never passes
  the target); worst over wheels and moves.
- tracking RMS: RMS of (true - reference) wheel angle per wheel after the first
  second; `tracking_rms_deg` is the mean of both wheels.
- mode split: with eL, eR the per-wheel errors after the first second,
  `common_rms_deg` is the RMS of (eL + eR) / 2 (both wheels together: driving) and
  `diff_rms_deg` the RMS of (eR - eL) / 2 (turning), both in wheel-angle degrees;
  `heading_rms_deg` is the RMS of the vehicle's heading error, Rw (eR - eL) / H, in
  degrees of yaw (null without the vehicle's geometry).
- heading settling and overshoot (`step`, `staged`): the settling and overshoot rules
  above on the differential part (dR - dL) / 2 of each move, with a band of
  max(5 % of the move, one encoder count) for realistic sensors and 5 % for ideal
  ones. The heading overshoot counts from that band: the peak beyond the target less
  the band, in % of the move (0 while it stays inside), since the wheels cannot be
  held closer than about a count.
- tilt: max |theta| and RMS theta over the run; roller contact: time spent on an
  auxiliary roller after start-up; `fell` if there was any, or if the supervisor
  tripped, or if the state stopped being finite.
- estimator: RMS of (estimated - true) tilt over the run's recorded estimates (and
  the same for the naive atan2 tilt, `naive_tilt_rms_deg`, for comparison); a
  sample whose estimate a graph recording lost (nan) is left out.
- payload: max |Q_target - Q| over the run, and the steps lost in it.
- energy: electrical energy drawn by both motors over the run.
- push: the largest impulse survived (from the runner's search; for a single run,
  its own impulse if it did not fall) and the recovery time: from the start of the
  push until |theta| and the mean wheel rate stay, to the end of the run, within the
  envelope the robot kept standing still before the push (after start-up), but no
  tighter than 1 deg and 0.5 rad/s: back to how it stood before. With realistic
  sensors a balancing robot never rests exactly, so a fixed band would score its
  own limit cycle; the bands used are reported (`recovery_tilt_band_deg`,
  `recovery_rate_band_rad_s`).

Metrics that do not apply to a scenario (`Scenario.metrics`) are null.
"""

import json
import math
import os

import numpy as np

from twowheel_ros.scenarios.catalogue import METRIC_KEYS
from twowheel_ros.scenarios.catalogue import MODE_METRIC_KEYS

BAND_FRACTION = 0.02
HEADING_BAND_FRACTION = 0.05
TRACKING_SKIP_S = 1.0
RECOVERY_TILT_BAND_RAD = math.radians(1.0)
RECOVERY_RATE_BAND_RAD_S = 0.5
SENSOR_KINDS = ('ideal', 'realistic')


def settling_band_rad(step_rad, sensors, count_rad, fraction=BAND_FRACTION):
    """
    Return the settling band (rad) for a move of step_rad with 'ideal'/'realistic'.

    `count_rad` is one encoder count of the vehicle, rad: the realistic band's floor.
    """
    if sensors not in SENSOR_KINDS:
        raise ValueError(f'sensors must be one of {SENSOR_KINDS}, got {sensors!r}')
    band = fraction * abs(step_rad)
    if sensors == 'realistic':
        if count_rad is None:
            raise ValueError('a realistic settling band needs the encoder count (the '
                             'scenario was not built for a vehicle)')
        band = max(band, count_rad)
    return band


def _window(t, t_from, t_to):
    t = np.asarray(t, dtype=float)
    upper = np.inf if t_to is None else t_to
    return np.nonzero((t >= t_from - 1e-12) & (t <= upper + 1e-12))[0]


def settling_time_s(t_s, error, band, t_from_s, t_to_s=None):
    """
    Return the time after t_from_s from which |error| stays <= band, or None.

    Only samples in [t_from_s, t_to_s] count. 0.0 if it never leaves the band; None
    if it is outside at the last sample of the window (not settled) or the window is
    empty. The entry into the band is interpolated linearly between samples.
    """
    if not band > 0.0:
        raise ValueError(f'settling band must be positive, got {band}')
    idx = _window(t_s, t_from_s, t_to_s)
    if idx.size == 0:
        return None
    t = np.asarray(t_s, dtype=float)[idx]
    mag = np.abs(np.asarray(error, dtype=float)[idx])
    if not np.all(np.isfinite(mag)):
        return None
    outside = np.nonzero(mag > band)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == idx.size - 1:
        return None
    e0, e1 = mag[last], mag[last + 1]
    frac = (e0 - band) / (e0 - e1) if e0 > e1 else 1.0
    t_in = t[last] + frac * (t[last + 1] - t[last])
    return float(t_in - t_from_s)


def overshoot_pct(t_s, position, from_rad, to_rad, t_from_s, t_to_s=None, dead_band=0.0):
    """
    Return the peak excursion beyond to_rad in the move's direction, % of the move.

    With a `dead_band` the excursion counts from that far beyond the target.
    """
    size = to_rad - from_rad
    if size == 0.0:
        raise ValueError('overshoot of a zero-size move is undefined')
    idx = _window(t_s, t_from_s, t_to_s)
    if idx.size == 0:
        return None
    beyond = (np.asarray(position, dtype=float)[idx] - to_rad) * math.copysign(1.0, size)
    peak = float(np.max(beyond)) - dead_band
    return max(peak, 0.0) / abs(size) * 100.0


def rms(values):
    """Return the RMS of an array (nan if it is empty)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan
    return float(np.sqrt(np.mean(values * values)))


def _rms_of_recorded(estimate_rad, truth_rad):
    # A graph recording can lose a best-effort estimate (nan there); the score is over
    # the samples it has, so that lost messages are not counted as estimator error.
    err = np.asarray(estimate_rad, dtype=float) - truth_rad
    return rms(err[np.isfinite(err)])


def recovery_time_s(t_s, theta_rad, wheel_rate_rad_s, t_push_s,
                    tilt_band_rad=RECOVERY_TILT_BAND_RAD,
                    rate_band_rad_s=RECOVERY_RATE_BAND_RAD_S):
    """
    Return the time after t_push_s until tilt and wheel rate stay in their bands.

    None if either is still outside at the end of the run.
    """
    idx = _window(t_s, t_push_s, None)
    if idx.size == 0:
        return None
    t = np.asarray(t_s, dtype=float)[idx]
    theta = np.abs(np.asarray(theta_rad, dtype=float)[idx])
    rate = np.abs(np.asarray(wheel_rate_rad_s, dtype=float)[idx])
    outside = np.nonzero(~((theta <= tilt_band_rad) & (rate <= rate_band_rad_s)))[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == idx.size - 1:
        return None
    return float(t[last + 1] - t_push_s)


def _delta_from(t, cumulative, t_from):
    """Increase of a cumulative column from t_from to the end (0 if unavailable)."""
    ok = np.isfinite(cumulative)
    if not np.any(ok):
        return None
    t = t[ok]
    cumulative = cumulative[ok]
    start = float(np.interp(t_from, t, cumulative)) if t_from > t[0] else float(cumulative[0])
    return float(cumulative[-1] - start)


def _arrays(log):
    return log.arrays() if hasattr(log, 'arrays') else log


def compute_metrics(log, scenario, controller, sensors, seed, supervisor_tripped=False,
                    max_impulse_ns=None):
    """
    Return the metrics dict (the METRIC_KEYS of doc/scenarios.md, then extras) for a run.

    `log` is a `RunLog` (or its `arrays()` dict), `scenario` the `Scenario` it ran.
    `max_impulse_ns` is the push search's result; without it a push run scores its
    own impulse when it survived.
    """
    if sensors not in SENSOR_KINDS:
        raise ValueError(f'sensors must be one of {SENSOR_KINDS}, got {sensors!r}')
    cols = _arrays(log)
    t = np.asarray(cols['t_s'], dtype=float)
    if t.size == 0:
        raise ValueError('cannot score an empty run log')
    true_w = np.column_stack([cols['true_left_rad'], cols['true_right_rad']])
    ref_w = np.column_stack([cols['ref_left_rad'], cols['ref_right_rad']])
    theta = np.asarray(cols['true_theta_rad'], dtype=float)
    state_ok = bool(np.all(np.isfinite(true_w)) and np.all(np.isfinite(theta)))

    out = dict.fromkeys(METRIC_KEYS + MODE_METRIC_KEYS)
    out.update(scenario=scenario.name, controller=controller, sensors=sensors,
               seed=seed, duration_s=float(scenario.duration_s))

    on_roller = np.asarray(cols['on_roller'], dtype=float)
    after_start = t >= scenario.startup_s
    roller_s = _delta_from(t, np.asarray(cols['roller_contact_s'], dtype=float),
                           scenario.startup_s)
    if roller_s is None:
        dt = np.diff(t, append=t[-1])
        roller_s = float(np.sum(np.where(after_start & (on_roller > 0.5), dt, 0.0)))
    touched = roller_s > 0.0 or bool(np.any(after_start & (on_roller > 0.5)))
    out['fell'] = bool(touched or supervisor_tripped or not state_ok)
    out['roller_contact_s'] = roller_s

    track = t >= TRACKING_SKIP_S
    per_wheel = [rms((true_w[:, i] - ref_w[:, i])[track]) for i in range(2)]
    out['tracking_rms_deg'] = math.degrees(0.5 * (per_wheel[0] + per_wheel[1]))
    out['tracking_rms_left_deg'] = math.degrees(per_wheel[0])
    out['tracking_rms_right_deg'] = math.degrees(per_wheel[1])
    err_w = (true_w - ref_w)[track]
    out['common_rms_deg'] = math.degrees(rms(0.5 * (err_w[:, 0] + err_w[:, 1])))
    diff_rms = rms(0.5 * (err_w[:, 1] - err_w[:, 0]))
    out['diff_rms_deg'] = math.degrees(diff_rms)
    if scenario.heading_per_diff is not None:
        out['heading_rms_deg'] = math.degrees(scenario.heading_per_diff * diff_rms)
    out['max_tilt_deg'] = math.degrees(float(np.max(np.abs(theta))))
    out['rms_tilt_deg'] = math.degrees(rms(theta))
    out['estimator_rms_deg'] = math.degrees(_rms_of_recorded(cols['est_theta_rad'], theta))
    out['naive_tilt_rms_deg'] = math.degrees(_rms_of_recorded(cols['naive_theta_rad'], theta))
    q_err = np.abs(np.asarray(cols['payload_target_m']) - np.asarray(cols['true_payload_m']))
    out['payload_max_error_mm'] = 1e3 * float(np.max(q_err))
    lost = _delta_from(t, np.asarray(cols['lost_steps'], dtype=float), t[0])
    out['lost_steps'] = None if lost is None else int(round(lost))
    out['energy_j'] = _delta_from(t, np.asarray(cols['energy_j'], dtype=float), t[0])

    _score_moves(out, t, true_w, scenario, sensors)
    _score_heading_moves(out, t, true_w, scenario, sensors)
    _score_push(out, t, theta, cols, scenario, max_impulse_ns)

    for key in METRIC_KEYS[6:] + MODE_METRIC_KEYS:
        if not scenario.applies(key):
            out[key] = None
    if not scenario.applies('settling_time_s'):
        out['settled'] = None
    return out


def _score_moves(out, t, true_w, scenario, sensors):
    settle = []
    overshoot = []
    settled = True
    for move in scenario.moves:
        for wheel, sign in ((0, 1.0), (1, -1.0)):
            start = sign * move.from_rad
            target = sign * move.to_rad
            band = settling_band_rad(move.size_rad, sensors, scenario.encoder_count_rad)
            err = true_w[:, wheel] - target
            ts = settling_time_s(t, err, band, move.end_s, move.hold_end_s)
            if ts is None:
                settled = False
            else:
                settle.append(ts)
            ov = overshoot_pct(t, true_w[:, wheel], start, target, move.start_s,
                               move.hold_end_s)
            if ov is not None:
                overshoot.append(ov)
    out['settled'] = settled if scenario.moves else None
    out['settling_time_s'] = max(settle) if (settle and settled) else None
    out['overshoot_pct'] = max(overshoot) if overshoot else None


def _score_heading_moves(out, t, true_w, scenario, sensors):
    """Settling and overshoot of the differential part (dR - dL) / 2 of each move."""
    diff = 0.5 * (true_w[:, 1] - true_w[:, 0])
    settle = []
    overshoot = []
    settled = True
    for move in scenario.moves:
        # The right wheel mirrors the left, so the differential move is the left's negated.
        start = -move.from_rad
        target = -move.to_rad
        band = settling_band_rad(move.size_rad, sensors, scenario.encoder_count_rad,
                                 HEADING_BAND_FRACTION)
        ts = settling_time_s(t, diff - target, band, move.end_s, move.hold_end_s)
        if ts is None:
            settled = False
        else:
            settle.append(ts)
        ov = overshoot_pct(t, diff, start, target, move.start_s, move.hold_end_s, band)
        if ov is not None:
            overshoot.append(ov)
    out['heading_settling_time_s'] = max(settle) if (settle and settled) else None
    out['heading_overshoot_pct'] = max(overshoot) if overshoot else None


def _score_push(out, t, theta, cols, scenario, max_impulse_ns):
    if not scenario.disturbances:
        return
    push = scenario.disturbances[0]
    wheel_rate = 0.5 * (np.asarray(cols['true_left_rate_rad_s']) +
                        np.asarray(cols['true_right_rate_rad_s']))
    before = (t >= scenario.startup_s) & (t < push.start_s)
    tilt_band = RECOVERY_TILT_BAND_RAD
    rate_band = RECOVERY_RATE_BAND_RAD_S
    if np.any(before):
        tilt_band = max(tilt_band, float(np.max(np.abs(theta[before]))))
        rate_band = max(rate_band, float(np.max(np.abs(wheel_rate[before]))))
    out['recovery_tilt_band_deg'] = math.degrees(tilt_band)
    out['recovery_rate_band_rad_s'] = rate_band
    out['recovery_time_s'] = (None if out['fell'] else
                              recovery_time_s(t, theta, wheel_rate, push.start_s,
                                              tilt_band, rate_band))
    if max_impulse_ns is not None:
        out['max_impulse_ns'] = float(max_impulse_ns)
    elif not out['fell']:
        out['max_impulse_ns'] = float(push.impulse_ns)


def _json_value(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def metrics_for_json(metrics):
    """Return a copy with numpy scalars made plain and non-finite numbers null."""
    missing = [key for key in METRIC_KEYS if key not in metrics]
    if missing:
        raise ValueError(f'metrics lack the required keys {missing}')
    return {key: _json_value(value) for key, value in metrics.items()}


def write_metrics_json(path, metrics):
    """Write metrics.json: the required keys first in doc/scenarios.md order, then extras."""
    clean = metrics_for_json(metrics)
    ordered = {key: clean[key] for key in METRIC_KEYS}
    ordered.update({k: v for k, v in clean.items() if k not in ordered})
    with open(os.fspath(path), 'w', encoding='utf-8') as stream:
        json.dump(ordered, stream, indent=2, allow_nan=False)
        stream.write('\n')
