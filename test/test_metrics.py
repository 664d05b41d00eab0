"""Tests of the scores on synthetic runs with known answers, and of the run log CSV."""

import json
import math

import numpy as np
import pytest

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import METRIC_KEYS
from twowheel_ros.scenarios.metrics import compute_metrics
from twowheel_ros.scenarios.metrics import overshoot_pct
from twowheel_ros.scenarios.metrics import recovery_time_s
from twowheel_ros.scenarios.metrics import settling_band_rad
from twowheel_ros.scenarios.metrics import settling_time_s
from twowheel_ros.scenarios.metrics import write_metrics_json
from twowheel_ros.scenarios.run_log import read_run_log_csv
from twowheel_ros.scenarios.run_log import RUN_LOG_COLUMNS
from twowheel_ros.scenarios.run_log import RunLog

PARAMS = default_vehicle_params()
DT = 5e-3


def _log(duration_s, left, right=None, theta=None, **extra):
    """Build a RunLog whose true wheels follow left(t), right(t) (default -left)."""
    t = np.arange(int(round(duration_s / DT)) + 1) * DT
    true_l = left(t)
    true_r = -true_l if right is None else right(t)
    zeros = np.zeros_like(t)
    th = zeros if theta is None else theta(t)
    cols = {'t_s': t, 'true_left_rad': true_l, 'true_right_rad': true_r,
            'true_theta_rad': th, 'est_theta_rad': th, 'naive_theta_rad': th,
            'true_payload_m': zeros, 'payload_target_m': zeros, 'on_roller': zeros,
            'roller_contact_s': zeros, 'energy_j': zeros, 'lost_steps': zeros,
            'true_left_rate_rad_s': zeros, 'true_right_rate_rad_s': zeros}
    cols.update({k: (v(t) if callable(v) else v) for k, v in extra.items()})
    return cols


def _with_reference(cols, scenario):
    pos, rate = scenario.wheel_reference.sample_many(cols['t_s'])
    cols.update(ref_left_rad=pos[:, 0], ref_right_rad=pos[:, 1])
    return cols


def test_settling_time_of_an_exponential_is_tau_ln_50():
    tau = 0.3
    t = np.arange(0.0, 5.0, 1e-3)
    err = np.where(t >= 1.0, np.exp(-(t - 1.0) / tau), 1.0)
    ts = settling_time_s(t, err, 0.02, 1.0)
    assert ts == pytest.approx(tau * math.log(50.0), abs=2e-4)
    assert settling_time_s(t, 0.01 * err, 0.02, 1.0) == 0.0
    assert settling_time_s(t, np.ones_like(t), 0.02, 1.0) is None
    assert settling_time_s(t, err, 0.02, 9.0) is None
    with pytest.raises(ValueError):
        settling_time_s(t, err, 0.0, 1.0)


def test_settling_counts_the_last_exit_not_the_first_entry():
    t = np.arange(0.0, 4.0, 1e-3)
    err = np.where(t < 1.0, 1.0, 0.0)
    err[(t > 2.0) & (t < 2.5)] = 0.5
    assert settling_time_s(t, err, 0.1, 0.0) == pytest.approx(2.5, abs=2e-3)


def test_overshoot_of_second_order_step_matches_formula():
    zeta, wn, a = 0.5, 8.0, 0.2
    wd = wn * math.sqrt(1 - zeta ** 2)
    t = np.arange(0.0, 6.0, 1e-4)
    shape = np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t)
    y = a * (1 - np.exp(-zeta * wn * t) * shape)
    expect = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert overshoot_pct(t, y, 0.0, a, 0.0) == pytest.approx(expect, rel=1e-4)
    # Mirrored move (the right wheel): the same overshoot.
    assert overshoot_pct(t, -y, 0.0, -a, 0.0) == pytest.approx(expect, rel=1e-4)
    # A monotone approach never passes the target.
    assert overshoot_pct(t, a * (1 - np.exp(-t)), 0.0, a, 0.0) == 0.0
    with pytest.raises(ValueError):
        overshoot_pct(t, y, a, a, 0.0)


def test_band_rule_ideal_and_realistic():
    step = math.radians(5.0)
    count_rad = 2.0 * math.pi / 360
    assert settling_band_rad(step, 'ideal', count_rad) == pytest.approx(0.02 * step)
    assert settling_band_rad(step, 'realistic', count_rad) == pytest.approx(count_rad)
    assert settling_band_rad(3.0, 'realistic', count_rad) == pytest.approx(0.06)
    with pytest.raises(ValueError, match='sensors'):
        settling_band_rad(step, 'perfect', count_rad)
    with pytest.raises(ValueError, match='encoder count'):
        settling_band_rad(step, 'realistic', None)


def test_scenario_carries_the_vehicle_encoder_count():
    # The realistic band's floor is one count of the vehicle file's encoder.
    assert build_scenario('step', PARAMS).encoder_count_rad == PARAMS.encoder_count_rad
    fine = PARAMS.replace(wheel_encoder_counts_per_rev=3600)
    assert build_scenario('step', fine).encoder_count_rad == pytest.approx(
        2.0 * math.pi / 3600)


def test_step_scenario_scores_known_response_both_sensor_kinds():
    sc = build_scenario('step', PARAMS)
    a = math.radians(5.0)
    tau = 0.25

    def left(t):
        return np.where(t >= 1.0, a * (1 - np.exp(-(t - 1.0) / tau)), 0.0)

    cols = _with_reference(_log(sc.duration_s, left), sc)
    ideal = compute_metrics(cols, sc, 'lqr', 'ideal', 3)
    assert ideal['settling_time_s'] == pytest.approx(tau * math.log(50.0), abs=2e-3)
    assert ideal['settled'] is True
    assert ideal['overshoot_pct'] == 0.0
    real = compute_metrics(cols, sc, 'lqr', 'realistic', 3)
    # Band = one count = 1 deg = a / 5.
    assert real['settling_time_s'] == pytest.approx(tau * math.log(5.0), abs=2e-3)
    assert ideal['fell'] is False and ideal['seed'] == 3 and ideal['controller'] == 'lqr'
    assert ideal['payload_max_error_mm'] is None and ideal['max_impulse_ns'] is None
    # Tracking after the first second: error a exp(-(t-1)/tau) over 19 s.
    expect_rms = a * math.sqrt(tau / 2.0 / 19.0)
    assert ideal['tracking_rms_deg'] == pytest.approx(math.degrees(expect_rms), rel=2e-2)


def test_unsettled_step_reports_null_settling_and_the_overshoot():
    sc = build_scenario('step', PARAMS, duration_s=5.0)
    a = math.radians(5.0)

    def left(t):
        return np.where(t >= 1.0, 1.3 * a + 0.2 * a * np.sin(20 * t), 0.0)

    cols = _with_reference(_log(sc.duration_s, left), sc)
    m = compute_metrics(cols, sc, 'paper_pd', 'ideal', 0)
    assert m['settled'] is False and m['settling_time_s'] is None
    assert m['overshoot_pct'] == pytest.approx(50.0, abs=0.1)


def test_staged_overshoot_is_worst_stage_in_percent_of_stage():
    sc = build_scenario('staged', PARAMS)

    def left(t):
        ref = sc.wheel_reference.sample_many(t)[0][:, 0]
        bump = np.where((t > 50.0) & (t < 52.0), 0.09 * np.sin(np.pi * (t - 50.0) / 2), 0.0)
        return ref + bump

    cols = _with_reference(_log(sc.duration_s, left), sc)
    m = compute_metrics(cols, sc, 'lqr', 'ideal', 0)
    assert m['overshoot_pct'] == pytest.approx(9.0, abs=0.01)
    # Stage 3 settles when the bump falls back below the band, 2 % of 1 rad.
    expect = 2.0 - 2.0 / np.pi * math.asin(0.02 / 0.09)
    assert m['settling_time_s'] == pytest.approx(expect, abs=1e-2)


def test_sine_tracking_tilt_estimator_energy_known_values():
    sc = build_scenario('sine', PARAMS, duration_s=21.0)
    amp = math.radians(0.4)
    tilt_amp = math.radians(2.0)

    def left(t):
        return sc.wheel_reference.sample_many(t)[0][:, 0] + amp * np.sin(2 * np.pi * t)

    cols = _with_reference(_log(sc.duration_s, left,
                                theta=lambda t: tilt_amp * np.sin(2 * np.pi * 0.5 * t),
                                energy_j=lambda t: 2.0 + 3.0 * t), sc)
    cols['est_theta_rad'] = cols['true_theta_rad'] + math.radians(0.25)
    m = compute_metrics(cols, sc, 'lqr', 'realistic', 1)
    assert m['tracking_rms_deg'] == pytest.approx(0.4 / math.sqrt(2), rel=1e-3)
    assert m['max_tilt_deg'] == pytest.approx(2.0, rel=1e-6)
    assert m['rms_tilt_deg'] == pytest.approx(2.0 / math.sqrt(2), rel=1e-2)
    assert m['estimator_rms_deg'] == pytest.approx(0.25, rel=1e-9)
    assert m['naive_tilt_rms_deg'] == pytest.approx(0.0, abs=1e-12)
    assert m['energy_j'] == pytest.approx(63.0)
    assert m['settling_time_s'] is None and m['overshoot_pct'] is None


def test_estimator_score_leaves_out_the_estimates_a_recording_lost():
    # A graph recording can lose best-effort imu/data samples: they are nan in the log
    # and must not count as estimator error (a held-over estimate would).
    sc = build_scenario('sine', PARAMS, duration_s=21.0)

    def left(t):
        return sc.wheel_reference.sample_many(t)[0][:, 0]

    cols = _with_reference(_log(sc.duration_s, left,
                                theta=lambda t: math.radians(2.0) * np.sin(np.pi * t)), sc)
    est = np.asarray(cols['true_theta_rad'], dtype=float) + math.radians(0.25)
    est[::3] = math.nan
    cols['est_theta_rad'] = est
    m = compute_metrics(cols, sc, 'lqr', 'realistic', 1)
    assert m['estimator_rms_deg'] == pytest.approx(0.25, rel=1e-9)


def test_mode_split_separates_driving_from_turning_and_scores_heading():
    sc = build_scenario('sine', PARAMS, duration_s=21.0)
    common = math.radians(3.0)
    diff = math.radians(0.4)

    def wheels(t):
        ref = sc.wheel_reference.sample_many(t)[0]
        c = common * np.sin(2 * np.pi * 0.3 * t)
        d = diff * np.sin(2 * np.pi * 1.0 * t)
        return ref[:, 0] + c - d, ref[:, 1] + c + d

    cols = _with_reference(_log(sc.duration_s, lambda t: wheels(t)[0],
                                right=lambda t: wheels(t)[1]), sc)
    m = compute_metrics(cols, sc, 'lqr', 'realistic', 0)
    assert m['common_rms_deg'] == pytest.approx(3.0 / math.sqrt(2), rel=2e-3)
    assert m['diff_rms_deg'] == pytest.approx(0.4 / math.sqrt(2), rel=2e-3)
    yaw_per_diff = 2.0 * PARAMS.wheel_radius / PARAMS.wheel_track
    assert m['heading_rms_deg'] == pytest.approx(yaw_per_diff * 0.4 / math.sqrt(2), rel=2e-3)
    # Each wheel carries both errors: the per-wheel score cannot tell them apart.
    assert m['tracking_rms_deg'] == pytest.approx(math.hypot(3.0, 0.4) / math.sqrt(2),
                                                  rel=2e-3)
    assert m['heading_settling_time_s'] is None and m['heading_overshoot_pct'] is None


def test_heading_scores_ignore_common_mode_wander_on_a_step():
    sc = build_scenario('step', PARAMS)
    a = math.radians(5.0)
    tau = 0.25
    wander = math.radians(4.0)

    def turn(t):
        return np.where(t >= 1.0, a * (1 - np.exp(-(t - 1.0) / tau)), 0.0)

    def drift(t):
        return wander * np.sin(2 * np.pi * 0.2 * t)

    cols = _with_reference(_log(sc.duration_s, lambda t: turn(t) + drift(t),
                                right=lambda t: -turn(t) + drift(t)), sc)
    ideal = compute_metrics(cols, sc, 'lqr', 'ideal', 0)
    # The per-wheel scores see the wander; the differential part does not.
    assert ideal['settling_time_s'] > 15.0 and ideal['overshoot_pct'] > 50.0
    assert ideal['heading_settling_time_s'] == pytest.approx(tau * math.log(20.0), abs=2e-3)
    assert ideal['heading_overshoot_pct'] == 0.0
    real = compute_metrics(cols, sc, 'lqr', 'realistic', 0)
    # Band = max(5 % of 5 deg, one count of 1 deg) = 1 deg = a / 5.
    assert real['heading_settling_time_s'] == pytest.approx(tau * math.log(5.0), abs=2e-3)


def test_heading_overshoot_counts_from_the_band():
    sc = build_scenario('step', PARAMS)
    a = math.radians(5.0)
    zeta, wn = 0.5, 8.0
    wd = wn * math.sqrt(1 - zeta ** 2)

    def turn(t):
        tau = np.maximum(t - 1.0, 0.0)
        shape = np.cos(wd * tau) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * tau)
        return np.where(t >= 1.0, a * (1 - np.exp(-zeta * wn * tau) * shape), 0.0)

    cols = _with_reference(_log(sc.duration_s, turn), sc)
    peak_pct = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    ideal = compute_metrics(cols, sc, 'lqr', 'ideal', 0)
    assert ideal['overshoot_pct'] == pytest.approx(peak_pct, rel=1e-2)
    assert ideal['heading_overshoot_pct'] == pytest.approx(peak_pct - 5.0, rel=1e-2)
    # Realistic: the band is one count, 20 % of the step, beyond the 16 % peak.
    real = compute_metrics(cols, sc, 'lqr', 'realistic', 0)
    assert real['heading_overshoot_pct'] == 0.0


def test_roller_contact_only_after_startup_counts_and_means_fell():
    sc = build_scenario('sine', PARAMS, duration_s=5.0)

    def contact(t):
        return np.clip(t - 0.5, 0.0, 0.2) + np.clip(t - 3.0, 0.0, 0.1)

    cols = _with_reference(_log(5.0, lambda t: sc.wheel_reference.sample_many(t)[0][:, 0],
                                roller_contact_s=contact), sc)
    m = compute_metrics(cols, sc, 'lqr', 'ideal', 0)
    assert m['roller_contact_s'] == pytest.approx(0.1)
    assert m['fell'] is True
    early = _with_reference(_log(5.0, lambda t: sc.wheel_reference.sample_many(t)[0][:, 0],
                                 roller_contact_s=lambda t: np.clip(t - 0.5, 0.0, 0.2)), sc)
    m2 = compute_metrics(early, sc, 'lqr', 'ideal', 0)
    assert m2['roller_contact_s'] == pytest.approx(0.0) and m2['fell'] is False
    assert compute_metrics(early, sc, 'lqr', 'ideal', 0, supervisor_tripped=True)['fell']


def test_payload_error_and_lost_steps():
    sc = build_scenario('payload', PARAMS)
    cols = _with_reference(_log(sc.duration_s, lambda t: 0.0 * t,
                                payload_target_m=lambda t: 0.01 * np.minimum(t, 2.0),
                                true_payload_m=lambda t: 0.01 * np.minimum(t, 2.0) - 0.0015 *
                                np.exp(-(t - 5.0) ** 2),
                                lost_steps=lambda t: np.where(t > 7.0, 4.0, 0.0)), sc)
    m = compute_metrics(cols, sc, 'lqr', 'realistic', 0)
    assert m['payload_max_error_mm'] == pytest.approx(1.5, rel=1e-6)
    assert m['lost_steps'] == 4
    assert m['settling_time_s'] is None and m['max_impulse_ns'] is None


def test_push_recovery_and_impulse():
    sc = build_scenario('push', PARAMS, impulse_ns=0.6)
    push_t = sc.disturbances[0].start_s

    def theta(t):
        return np.where(t >= push_t, math.radians(4.0) * np.exp(-(t - push_t) / 0.5), 0.0)

    cols = _with_reference(_log(sc.duration_s, lambda t: 0.0 * t, theta=theta), sc)
    m = compute_metrics(cols, sc, 'lqr', 'ideal', 0)
    assert m['recovery_time_s'] == pytest.approx(0.5 * math.log(4.0), abs=DT)
    assert m['max_impulse_ns'] == pytest.approx(0.6)
    assert compute_metrics(cols, sc, 'lqr', 'ideal', 0, max_impulse_ns=1.25)[
        'max_impulse_ns'] == 1.25
    fell = compute_metrics(cols, sc, 'lqr', 'ideal', 0, supervisor_tripped=True)
    assert fell['max_impulse_ns'] is None and fell['recovery_time_s'] is None
    assert m['recovery_tilt_band_deg'] == pytest.approx(1.0)
    t = cols['t_s']
    rate = np.where((t > push_t) & (t < push_t + 2.0), 1.0, 0.0)
    assert recovery_time_s(t, theta(t), rate, push_t) == pytest.approx(2.0, abs=DT)


def test_push_recovery_band_is_the_envelope_kept_before_the_push():
    sc = build_scenario('push', PARAMS, impulse_ns=0.6)
    push_t = sc.disturbances[0].start_s
    wobble = math.radians(2.0)

    def theta(t):
        after = 0.5 * wobble * np.sin(7.0 * t) + math.radians(6.0) * np.exp(-(t - push_t) / 0.5)
        return np.where(t >= push_t, after, wobble * np.sin(7.0 * t))

    cols = _with_reference(_log(sc.duration_s, lambda t: 0.0 * t, theta=theta), sc)
    m = compute_metrics(cols, sc, 'lqr', 'realistic', 0)
    # The band is the 2 deg wobble kept before the push, not the 1 deg floor.
    assert m['recovery_tilt_band_deg'] == pytest.approx(2.0, rel=1e-3)
    assert m['recovery_rate_band_rad_s'] == pytest.approx(0.5)
    # 1 + 6 exp(-tau / 0.5) < 2 deg for tau > 0.5 ln 6; 6 exp(-tau / 0.5) - 1 > 2 deg
    # for tau < 0.5 ln 2: the last exit lies between.
    assert 0.5 * math.log(2.0) < m['recovery_time_s'] <= 0.5 * math.log(6.0) + DT


def test_metrics_json_has_exactly_the_keys_first_and_nulls(tmp_path):
    sc = build_scenario('step', PARAMS, duration_s=3.0)
    cols = _with_reference(_log(3.0, lambda t: 0.0 * t), sc)
    cols['est_theta_rad'] = np.full_like(cols['t_s'], math.nan)
    m = compute_metrics(cols, sc, 'lqr', 'ideal', 7)
    path = tmp_path / 'metrics.json'
    write_metrics_json(path, m)
    data = json.loads(path.read_text())
    assert list(data)[:len(METRIC_KEYS)] == list(METRIC_KEYS)
    assert data['estimator_rms_deg'] is None
    assert data['payload_max_error_mm'] is None and data['recovery_time_s'] is None
    assert data['sensors'] == 'ideal' and data['seed'] == 7 and data['duration_s'] == 3.0
    assert isinstance(data['fell'], bool)
    with pytest.raises(ValueError, match='required keys'):
        write_metrics_json(path, {'scenario': 'step'})


def test_run_log_csv_round_trip_is_bit_exact(tmp_path):
    log = RunLog()
    rng = np.random.default_rng(5)
    for k in range(50):
        log.append(t_s=k * DT, true_theta_rad=float(rng.normal()) * 1e-3,
                   true_left_rad=float(rng.normal()), volts_left=1.0 / 3.0, on_roller=False,
                   status='ok' if k < 40 else 'tripped: tilt')
    path = tmp_path / 'run.csv'
    log.write_csv(path)
    back = read_run_log_csv(path)
    assert len(back) == 50
    for name in RUN_LOG_COLUMNS:
        a, b = log.column(name), back.column(name)
        if name == 'status':
            assert a == b
        else:
            np.testing.assert_array_equal(a, b)
    assert math.isnan(back.column('est_theta_rad')[0])
    assert path.read_text().splitlines()[0] == ','.join(RUN_LOG_COLUMNS)


def test_run_log_refuses_unknown_columns_and_malformed_files(tmp_path):
    log = RunLog()
    with pytest.raises(ValueError, match='unknown column'):
        log.append(t_s=0.0, tilt=1.0)
    with pytest.raises(ValueError, match='t_s'):
        log.append(volts_left=1.0)
    bad = tmp_path / 'bad.csv'
    bad.write_text('t_s,volts\n0,1\n')
    with pytest.raises(ValueError, match='bad.csv:1: header'):
        read_run_log_csv(bad)
    log.append(t_s=0.0)
    log.write_csv(bad)
    text = bad.read_text().splitlines()
    bad.write_text(text[0] + '\n' + text[1].replace('nan', 'x', 1) + '\n')
    with pytest.raises(ValueError, match='bad.csv:2: '):
        read_run_log_csv(bad)
