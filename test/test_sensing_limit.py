"""Tests of the LQG sensing floor: its covariance against a simulation of the same loop."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from twowheel_ros.control import controllers
from twowheel_ros.control import gain_design
from twowheel_ros.control import sensing_limit
from twowheel_ros.control.gain_design import main as gains_main
from twowheel_ros.model.vehicle import default_vehicle_params


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def _kalman_gain(phi, g_noise, c_meas, rv, input_var):
    """Return the steady-state Kalman gain the floors use, computed here on its own."""
    qw = g_noise @ g_noise.T * input_var + 1e-14 * np.eye(phi.shape[0])
    p = scipy.linalg.solve_discrete_are(phi.T, c_meas.T, qw, rv)
    return p @ c_meas.T @ np.linalg.inv(c_meas @ p @ c_meas.T + rv)


def _noise_draws(seed, steps, input_var, rv):
    """Return the input noise (V) and the two measurement noises of each step."""
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, math.sqrt(input_var), steps)
    v = rng.normal(size=(steps, 2)) * np.sqrt(np.diag(rv))
    return w, v


def test_covariance_matches_a_simulation_of_the_same_loop(params):
    phi, gam, g_noise, c_meas, counts_per_g = sensing_limit._pitch_plant(params, 0.024, 5e-3)
    setting = sensing_limit.vehicle_setting(params)
    rv, input_var = sensing_limit._noises(params, setting, counts_per_g)
    qmat = np.diag([1 / 0.02 ** 2, 1 / 0.05 ** 2, 4.0, 4.0, 0.0, 1 / 36.0])
    rmat = np.array([[1 / 38.0 ** 2]])
    cov, rate_var = sensing_limit.lqg_covariance(phi, gam, g_noise, c_meas, rv, input_var,
                                                 qmat, rmat)
    # The same filter and law, stepped with drawn noise.
    n = phi.shape[0]
    gain_l = _kalman_gain(phi, g_noise, c_meas, rv, input_var)
    s = scipy.linalg.solve_discrete_are(phi, gam, qmat, rmat)
    gain_k = np.linalg.solve(rmat + gam.T @ s @ gam, gam.T @ s @ phi)
    steps = 60000
    w, v = _noise_draws(3, steps, input_var, rv)
    x = np.zeros(n)
    x_hat = np.zeros(n)
    c_sq = tilt_sq = rate_sq = 0.0
    for k in range(steps):
        r = -(gain_k @ x_hat)
        x = phi @ x + gam[:, 0] * r[0] + g_noise[:, 0] * w[k]
        pred = phi @ x_hat + gam[:, 0] * r[0]
        x_hat = pred + gain_l @ (c_meas @ x + v[k] - c_meas @ pred)
        if k >= 2000:
            c_sq += x[0] ** 2
            tilt_sq += x[1] ** 2
            rate_sq += r[0] ** 2
    count = steps - 2000
    assert math.sqrt(c_sq / count) == pytest.approx(math.sqrt(cov[0, 0]), rel=0.1)
    assert math.sqrt(tilt_sq / count) == pytest.approx(math.sqrt(cov[1, 1]), rel=0.1)
    assert math.sqrt(rate_sq / count) == pytest.approx(math.sqrt(rate_var), rel=0.1)


def test_quieter_sensors_lower_the_floor_and_the_ramp_is_kept(params):
    base = sensing_limit.vehicle_setting(params)
    floor = sensing_limit.sensing_floor(params, 0.024, base)
    quiet = sensing_limit.sensing_floor(
        params, 0.024, dataclasses.replace(base, accel_noise_counts=1.0))
    noisy = sensing_limit.sensing_floor(
        params, 0.024, dataclasses.replace(base, input_noise_v=0.3))
    assert quiet.common_rms_deg < floor.common_rms_deg < noisy.common_rms_deg
    assert quiet.tilt_rms_deg < floor.tilt_rms_deg
    for f in (floor, quiet, noisy):
        assert sensing_limit.RAMP_SIGMA * f.volts_rate_rms_v_s <= f.ramp_v_per_s
    # Nothing to disturb the loop and nothing to mislead it: the floor all but vanishes.
    none = dataclasses.replace(base, accel_noise_counts=0.0, accel_quantise=False,
                               encoder_quantise=False, md25=False)
    assert sensing_limit.sensing_floor(params, 0.024, none).common_rms_deg < 0.01


def test_gains_limit_prints_the_floor_table(capsys):
    assert gains_main(['--limit', '--payload', '0.048']) == 0
    out = capsys.readouterr().out
    assert 'Q = 48.0 mm' in out and 'vehicle file sensors' in out
    assert 'all of them' in out and 'MD25 stage alone' in out
    assert 'law_common' in out
    with pytest.raises(SystemExit):
        gains_main(['--payload', '0.048'])


def test_tick_covariance_matches_a_simulation_of_the_same_loop(params):
    phi, gam, c_meas, counts_per_g = sensing_limit._filtered_plant(params, 0.024, 5e-3)
    setting = sensing_limit.vehicle_setting(params)
    rv, input_var = sensing_limit._noises(params, setting, counts_per_g)
    ticks = 5
    qmat = ticks * np.diag([1 / 0.03 ** 2, 1 / 0.05 ** 2, 4.0, 4.0, 0.0, 1 / 36.0])
    rmat = np.array([[1 / (38.0 * 0.025) ** 2]])
    cov, step_var = sensing_limit.tick_lqg_covariance(phi, gam, c_meas, rv, input_var,
                                                      ticks, qmat, rmat)
    # The same filter (every period) and law (the volts step of each tick), stepped.
    n = phi.shape[0]
    gain_l = _kalman_gain(phi, gam, c_meas, rv, input_var)
    g_tick = sum(np.linalg.matrix_power(phi, i) @ gam for i in range(ticks))
    a_lift = np.block([[np.linalg.matrix_power(phi, ticks), g_tick],
                       [np.zeros((1, n)), np.ones((1, 1))]])
    b_lift = np.vstack([g_tick, np.ones((1, 1))])
    s = scipy.linalg.solve_discrete_are(a_lift, b_lift, qmat, rmat)
    gain_k = np.linalg.solve(rmat + b_lift.T @ s @ b_lift, b_lift.T @ s @ a_lift)[0]
    steps = 60000
    w, v = _noise_draws(3, steps, input_var, rv)
    x = np.zeros(n)
    x_prior = np.zeros(n)
    volts = 0.0
    pending = 0.0
    c_sq = tilt_sq = step_sq = 0.0
    count = step_count = 0
    for k in range(steps):
        if k % ticks == 0:
            volts = pending
        x_post = x_prior + gain_l @ (c_meas @ x + v[k] - c_meas @ x_prior)
        if k % ticks == ticks - 1:
            # The board takes this period's command at the tick that ends it.
            at_tick = phi @ x_post + gam[:, 0] * volts
            step = -(gain_k @ np.concatenate([at_tick, [volts]]))
            pending = volts + step
            if k >= 2000:
                step_sq += step ** 2
                step_count += 1
        x_prior = phi @ x_post + gam[:, 0] * volts
        x = phi @ x + gam[:, 0] * (volts + w[k])
        if k >= 2000:
            c_sq += x[0] ** 2
            tilt_sq += x[1] ** 2
            count += 1
    assert math.sqrt(c_sq / count) == pytest.approx(math.sqrt(cov[0, 0]), rel=0.1)
    assert math.sqrt(tilt_sq / count) == pytest.approx(math.sqrt(cov[1, 1]), rel=0.1)
    assert math.sqrt(step_sq / step_count) == pytest.approx(math.sqrt(step_var), rel=0.1)


def test_the_ticks_cost_little_in_a_design_that_knows_them(params):
    base = sensing_limit.vehicle_setting(params)
    ticks = sensing_limit.sensing_floor(params, 0.0, base)
    every_period = sensing_limit.sensing_floor(params, 0.0,
                                               dataclasses.replace(base, md25_ticks=False))
    assert every_period.common_rms_deg < ticks.common_rms_deg < 1.2 * every_period.common_rms_deg
    assert sensing_limit.RAMP_SIGMA * ticks.volts_rate_rms_v_s <= ticks.ramp_v_per_s


@pytest.mark.parametrize('ticks', [1, 5])
def test_law_covariance_matches_the_loops_law_in_a_simulation(params, ticks):
    phi, gam, c_meas, counts_per_g = sensing_limit._filtered_plant(params, 0.024, 5e-3)
    setting = sensing_limit.vehicle_setting(params)
    rv, input_var = sensing_limit._noises(params, setting, counts_per_g)
    g = gain_design.design_gains(params, 0.024)[0]
    cov = sensing_limit.law_covariance(phi, gam, c_meas, rv, input_var,
                                       np.array(g.common_row() + [0.0]), g.common_alpha,
                                       ticks)
    # The loop's own law (its output stage, no slew or voltage limit, no friction) fed
    # the Kalman filter's estimate, the board taking the command of the period before
    # each of its ticks.
    law = controllers.PaperPd(g, 5e-3, controllers.ControllerLimits(
        max_volts=1e3, ramp_v_per_s=1e9))
    n = phi.shape[0]
    gain_l = _kalman_gain(phi, gam, c_meas, rv, input_var)
    steps = 40000
    w, v = _noise_draws(5, steps, input_var, rv)
    x = np.zeros(n)
    x_prior = np.zeros(n)
    volts = pending = 0.0
    c_sq = tilt_sq = 0.0
    for k in range(steps):
        if k % ticks == 0:
            volts = pending
        x_post = x_prior + gain_l @ (c_meas @ x + v[k] - c_meas @ x_prior)
        c, theta, c_rate, theta_rate = (float(value) for value in x_post[:4])
        out_l, out_r = law.compute(controllers.ControlInput(
            ref_l_rad=0.0, ref_r_rad=0.0, ref_l_rate=0.0, ref_r_rate=0.0,
            wheel_l_rad=c, wheel_r_rad=c, wheel_l_rate=c_rate, wheel_r_rate=c_rate,
            tilt_rad=theta, tilt_rate=theta_rate), 0.024)
        if k % ticks == ticks - 1:
            pending = 0.5 * (out_l + out_r)
        x_prior = phi @ x_post + gam[:, 0] * volts
        x = phi @ x + gam[:, 0] * (volts + w[k])
        if k >= 2000:
            c_sq += x[0] ** 2
            tilt_sq += x[1] ** 2
    count = steps - 2000
    assert math.sqrt(c_sq / count) == pytest.approx(math.sqrt(cov[0, 0]), rel=0.1)
    assert math.sqrt(tilt_sq / count) == pytest.approx(math.sqrt(cov[1, 1]), rel=0.1)


def test_the_loops_own_law_sits_above_the_floor(params):
    base = sensing_limit.vehicle_setting(params)
    floor = sensing_limit.sensing_floor(params, 0.0, base)
    g = gain_design.design_gains(params, 0.0)[0]
    common_deg, tilt_deg = sensing_limit.law_floor(params, 0.0, base, g)
    assert floor.common_rms_deg < common_deg < 2.0 * floor.common_rms_deg
    assert tilt_deg > 0.5 * floor.tilt_rms_deg


def test_tick_law_radius_is_the_designed_loops_without_delay(params):
    phi, gam, _, _ = sensing_limit._filtered_plant(params, 0.0, 5e-3)
    ticks = 5
    qmat = ticks * sensing_limit._state_weights(0.03)
    rmat = np.array([[1 / (38.0 * 0.025) ** 2]])
    gain_k = sensing_limit.tick_law_gain(phi, gam, ticks, qmat, rmat)
    a_lift, b_lift = sensing_limit._tick_lift(phi, gam, ticks)
    designed = max(abs(np.linalg.eigvals(a_lift - b_lift @ gain_k)))
    assert sensing_limit.tick_law_radius(phi, gam, gain_k, ticks, 0) == \
        pytest.approx(designed, abs=1e-9)
    # The floor's law of this weight, told nothing of a 35 ms delay, does not keep it.
    assert sensing_limit.tick_law_radius(phi, gam, gain_k, ticks, 7) > 1.0


def test_every_realism_row_gets_the_laws_figure(params):
    # With the encoders alone the filter barely corrects (a mode at radius 0.99996):
    # the periodic steady state must still be found, not given up on.
    g = gain_design.design_gains(params, 0.0)[0]
    rows = {label: law for label, _, _, law in sensing_limit.floor_table(params, 0.0, gains=g)}
    assert all(law is not None for law in rows.values())
    assert rows['encoder counts alone'][0] < 0.01
    assert rows['all of them'][0] == pytest.approx(rows['vehicle file sensors'][0])
