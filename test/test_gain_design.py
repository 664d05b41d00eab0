"""Tests of the linear model, the LQR gain design and the twowheel_gains command."""

import math

import numpy as np
import pytest
import yaml

from twowheel_ros.control import controllers  # noqa: I100
from twowheel_ros.control import gain_design
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.model import linear_model
from twowheel_ros.model.vehicle import default_vehicle_params


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


@pytest.mark.parametrize('q', [0.0, 0.024, 0.048])
def test_analytic_and_finite_difference_models_agree(params, q):
    analytic = linear_model.upright_model(params, q)
    numeric = linear_model.upright_model_fd(params, q)
    for a, b in ((analytic.common.a, numeric.common.a), (analytic.common.b, numeric.common.b),
                 (analytic.differential.a, numeric.differential.a),
                 (analytic.differential.b, numeric.differential.b)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_upright_is_unstable_and_modes_have_expected_shape(params):
    model = linear_model.upright_model(params, 0.0)
    poles = model.open_loop_poles()
    assert np.max(poles.real) > 3.0
    assert model.common.a.shape == (4, 4)
    assert model.differential.a.shape == (2, 2)
    # A positive common voltage accelerates the wheels forward and the body backward.
    assert model.common.b[2, 0] > 0.0 > model.common.b[3, 0]


def test_model_rejects_stroke_outside_travel(params):
    with pytest.raises(ValueError, match='stroke'):
        linear_model.upright_model(params, 0.06)


def test_discretise_matches_double_integrator():
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    phi, gam = linear_model.discretise(a, b, 0.1)
    np.testing.assert_allclose(phi, [[1.0, 0.1], [0.0, 1.0]])
    np.testing.assert_allclose(gam[:, 0], [0.005, 0.1])


def test_friction_volts_is_coulomb_torque_through_the_motor(params):
    expected = params.motor_coulomb_friction * params.motor_resistance \
        / params.motor_torque_constant
    assert linear_model.friction_volts(params) == pytest.approx(expected)


@pytest.mark.parametrize('mass_scale', [0.5, 1.0, 1.5])
def test_lqr_closed_loop_stable_over_stroke_and_payload_mass(params, mass_scale):
    schedule = gain_design.design_schedule(params)
    plant = params.replace(payload_mass=params.payload_mass * mass_scale)
    for q in np.linspace(0.0, params.actuator_stroke, 9):
        gains = schedule.at(q)
        # With the MD25's 25 ms ticks (the board applies the byte it took at its last
        # tick), and with up to 35 ms of pure output delay as a margin beyond them.
        common, diff = gain_design.md25_tick_radius(plant, q, gains)
        assert common < 1.0 and diff < 1.0, (q, mass_scale, common, diff)
        for delay in range(gain_design.DELAY_MARGIN_STEPS + 1):
            common, diff = gain_design.closed_loop_matrices(plant, q, gains, delay_steps=delay)
            assert gain_design.spectral_radius(common) < 1.0, (q, mass_scale, delay)
            assert gain_design.spectral_radius(diff) < 1.0, (q, mass_scale, delay)


def test_md25_tick_model_reduces_to_the_plain_loop_when_the_board_keeps_pace(params):
    gains, _, _ = gain_design.design_gains(params, 0.0)
    plain = [gain_design.spectral_radius(m)
             for m in gain_design.closed_loop_matrices(params, 0.0, gains)]
    # A tick every control period, latched at the update itself: no extra delay
    # (the worst phase latches up to 4 ms late, hence the tolerance).
    ticked = gain_design.md25_tick_radius(params, 0.0, gains, tick_s=0.005)
    assert ticked == pytest.approx(plain, abs=2e-3)
    assert ticked[0] >= plain[0] - 1e-9
    with pytest.raises(ValueError, match='nanoseconds'):
        gain_design.md25_tick_radius(params, 0.0, gains, tick_s=0.0123456789012)


def test_tick_lift_steps_divide_period_and_tick():
    assert gain_design.tick_lift_steps(0.005) == pytest.approx((1e-3, 5, 25))
    assert gain_design.tick_lift_steps(0.01) == pytest.approx((1e-3, 10, 25))
    substep, steps, per_tick = gain_design.tick_lift_steps(0.0125)
    assert (steps, per_tick) == (13, 26)
    assert steps * substep == pytest.approx(0.0125) and per_tick * substep == pytest.approx(0.025)


@pytest.mark.parametrize('period_s', [0.01, 0.0125])
def test_tick_model_at_a_period_that_does_not_divide_the_tick(params, period_s):
    # 10 ms: ticks land on a period boundary and mid-period in turn; the lift spans
    # 50 ms. The radius converges with the substep and lies above the tick-free loop,
    # whose command reaches the motors at once.
    gains, _, _ = gain_design.design_gains(params, 0.0, period_s=period_s)
    coarse = gain_design.md25_tick_radius(params, 0.0, gains, period_s=period_s)
    fine = gain_design.md25_tick_radius(params, 0.0, gains, period_s=period_s,
                                        max_substep_s=2.5e-4)
    assert coarse == pytest.approx(fine, abs=5e-3)
    plain = [gain_design.spectral_radius(m) for m in
             gain_design.closed_loop_matrices(params, 0.0, gains, period_s)]
    assert coarse[0] > plain[0]
    assert max(coarse) < 1.0


def test_tick_model_reduces_to_the_plain_loop_at_100_hz(params):
    # A tick every period (at the worst phase up to a substep short of a period late).
    period_s = 0.01
    gains, _, _ = gain_design.design_gains(params, 0.0, period_s=period_s)
    plain = [gain_design.spectral_radius(m) for m in
             gain_design.closed_loop_matrices(params, 0.0, gains, period_s)]
    ticked = gain_design.md25_tick_radius(params, 0.0, gains, period_s=period_s,
                                          tick_s=period_s)
    assert ticked == pytest.approx(plain, abs=5e-3)


def test_delay_margin_is_a_time():
    assert gain_design.delay_margin_steps(0.005) == 7
    assert gain_design.delay_margin_steps(0.01) == 4
    assert gain_design.delay_margin_steps(0.0125) == 3


def test_paper_pd_defaults_stable_over_stroke_and_payload_mass(params):
    loop = BalanceLoop(params, {'controller': 'paper_pd'})
    gains = loop.controller.gains_at(0.0)
    for mass_scale in (0.5, 1.0, 1.5):
        plant = params.replace(payload_mass=params.payload_mass * mass_scale)
        for q in (0.0, params.actuator_stroke):
            common, diff = gain_design.closed_loop_matrices(plant, q, gains, delay_steps=2)
            assert gain_design.spectral_radius(common) < 1.0
            assert gain_design.spectral_radius(diff) < 1.0


def test_torque_source_design_is_not_what_we_ship(params):
    # The shipped design includes back-EMF: the steady-state feedforward is the
    # back-EMF voltage per rad/s, which a torque-source design would not have.
    gains, _, _ = gain_design.design_gains(params, 0.0)
    kv, damping = linear_model.motor_gains(params)
    assert gains.common_ff_v_per_rad_s == pytest.approx(damping / kv, rel=1e-6)


def test_the_old_tight_weights_have_no_delay_margin(params):
    # The margin check above can fail: the first release's weights (tight yaw, brisk
    # output stage), which fell on the rig in the step scenario (doc/decisions/lqr-weights.md),
    # are stable without delay and with the MD25's ticks but not with 35 ms of delay.
    old = gain_design.DesignWeights(tilt_rad=0.01, tilt_rate=1.0, common_rate_v_per_s=30.0,
                                    yaw_wheel_rad=0.01, diff_rate_v_per_s=60.0)
    gains, _, _ = gain_design.design_gains(params, 0.0, old)
    _, diff = gain_design.closed_loop_matrices(params, 0.0, gains, delay_steps=0)
    assert gain_design.spectral_radius(diff) < 1.0
    assert max(gain_design.md25_tick_radius(params, 0.0, gains)) < 1.0
    _, diff = gain_design.closed_loop_matrices(
        params, 0.0, gains, delay_steps=gain_design.DELAY_MARGIN_STEPS)
    assert gain_design.spectral_radius(diff) > 1.0


@pytest.mark.parametrize('q', [0.0, 0.048])
def test_yaw_integral_in_the_paper_form_has_the_lqr_poles(params, q):
    # The differential design carries the integral of the yaw wheel error; its gain,
    # rewritten as ki = K_I / K_v like the PD gains, must give exactly the LQR poles.
    gains, poles_c, poles_d = gain_design.design_gains(params, q)
    assert gains.wheel_diff_ki > 0.0
    common, diff = gain_design.closed_loop_matrices(params, q, gains)
    assert diff.shape == (4, 4)
    assert np.sort_complex(np.linalg.eigvals(diff)) == pytest.approx(np.sort_complex(poles_d))
    assert np.sort_complex(np.linalg.eigvals(common)) == pytest.approx(np.sort_complex(poles_c))
    # Without the integral gain the yaw loop has a pole at 1: no integral action.
    _, plain = gain_design.closed_loop_matrices(params, q, gains.replace(wheel_diff_ki=0.0))
    assert plain.shape == (3, 3)


def test_a_faster_yaw_integral_has_no_delay_margin(params):
    # The margin check bounds the integral weight: 0.003 rad s (a 2.5x faster
    # integrator than the default) loses stability with 35 ms of delay.
    fast = gain_design.DesignWeights(yaw_integral_rad_s=0.003)
    gains, _, _ = gain_design.design_gains(params, 0.0, fast)
    _, diff = gain_design.closed_loop_matrices(params, 0.0, gains)
    assert gain_design.spectral_radius(diff) < 1.0
    _, diff = gain_design.closed_loop_matrices(
        params, 0.0, gains, delay_steps=gain_design.DELAY_MARGIN_STEPS)
    assert gain_design.spectral_radius(diff) > 1.0


def test_design_respects_voltage_rate_weight(params):
    gentle, _, _ = gain_design.design_gains(
        params, 0.0, gain_design.DesignWeights(common_rate_v_per_s=5.0))
    brisk, _, _ = gain_design.design_gains(
        params, 0.0, gain_design.DesignWeights(common_rate_v_per_s=80.0))
    # A heavier penalty on the voltage rate gives a slower output stage.
    assert gentle.common_alpha < brisk.common_alpha


def test_bad_weights_are_refused(params):
    with pytest.raises(ValueError, match='tilt_rad'):
        gain_design.design_gains(params, 0.0, gain_design.DesignWeights(tilt_rad=0.0))


def test_schedule_round_trips_through_parameters(params):
    schedule = gain_design.design_schedule(params, n_points=4)
    again = controllers.GainSchedule.from_param_dict(schedule.to_param_dict())
    assert again.q_points_m == schedule.q_points_m
    for a, b in zip(again.gains, schedule.gains):
        assert a.as_dict() == pytest.approx(b.as_dict())


def test_twowheel_gains_writes_a_parameter_file_the_loop_accepts(params, tmp_path, capsys):
    out = tmp_path / 'gains.yaml'
    assert gain_design.main(['--points', '3', '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'common poles' in printed and 'spectral radius' in printed
    doc = yaml.safe_load(out.read_text())
    values = doc['balance_controller']['ros__parameters']
    assert values['controller'] == 'lqr'
    assert len(values['gain_schedule_q_m']) == 3
    loop = BalanceLoop(params)
    loop.set_params(values)
    assert loop.params['gain_schedule_q_m'] == pytest.approx(values['gain_schedule_q_m'])
    assert math.isclose(loop.controller.gains_at(0.0).tilt_kp, values['lqr_tilt_kp'][0])
    # The recovery schedule comes with it, at the same stroke points.
    assert len(values['lqr_recovery_tilt_kp']) == 3
    assert math.isclose(loop.controller.recovery.schedule.at(0.0).tilt_kp,
                        values['lqr_recovery_tilt_kp'][0])


def test_twowheel_gains_reports_a_bad_vehicle_file(tmp_path, capsys):
    bad = tmp_path / 'vehicle.yaml'
    bad.write_text('wheel: {radius: 0.05}\n')
    assert gain_design.main(['--vehicle', str(bad)]) == 2
    assert 'missing required key' in capsys.readouterr().err


def test_worst_radius_keeps_the_margin_and_finds_a_design_without_one(params):
    radius, mode, what, scale, q = gain_design.worst_radius(
        params, gain_design.design_schedule(params))
    assert radius < 1.0 and mode in ('common', 'differential')
    assert 0.0 <= q <= params.actuator_stroke and scale in gain_design.MASS_SCALES
    # Twice the common voltage rate tracks the realistic sine better but loses the
    # delay margin at half the payload mass (doc/decisions/lqr-weights.md): the check
    # must see it.
    faster = gain_design.parse_weight_settings(['common_rate_v_per_s=30'])
    radius, mode, what, scale, _ = gain_design.worst_radius(
        params, gain_design.design_schedule(params, weights=faster))
    assert radius > 1.0
    assert (mode, what, scale) == ('common', gain_design.DELAY_MARGIN_STEPS, 0.5)


@pytest.mark.parametrize('item, reason', [
    ('tilt_rad', 'NAME=VALUE'), ('foo=1', 'unknown design weight'),
    ('tilt_rad=x', 'not a number'), ('tilt_rad=-0.1', 'must be positive'),
    ('tilt_rad=nan', 'must be positive')])
def test_weight_settings_refuse_bad_items_with_the_reason(item, reason):
    with pytest.raises(ValueError, match=reason):
        gain_design.parse_weight_settings([item])


def test_twowheel_gains_designs_with_changed_weights(params, tmp_path, capsys):
    out = tmp_path / 'gains.yaml'
    assert gain_design.main(['--points', '2', '--weight', 'tilt_rad=0.1',
                             '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert "{'tilt_rad': 0.1}" in printed and 'worst spectral radius' in printed
    assert 'tracking gains: common' in printed and 'recovery gains: common' in printed
    values = yaml.safe_load(out.read_text())['balance_controller']['ros__parameters']
    looser = gain_design.design_gains(params, 0.0, gain_design.DesignWeights(tilt_rad=0.1))[0]
    assert values['lqr_tilt_kp'][0] == pytest.approx(looser.tilt_kp)
    assert looser.tilt_kp != pytest.approx(gain_design.design_gains(params, 0.0)[0].tilt_kp)
    assert gain_design.main(['--weight', 'foo=1']) == 2
    assert 'unknown design weight' in capsys.readouterr().err


def test_every_blend_toward_the_recovery_gains_keeps_the_margin(params):
    tracking = gain_design.design_schedule(params)
    recovery = gain_design.design_recovery_schedule(params)
    # The recovery design differs in the pitch mode only.
    assert recovery.gains[0].tilt_kp != pytest.approx(tracking.gains[0].tilt_kp)
    assert recovery.gains[0].wheel_diff_kp == tracking.gains[0].wheel_diff_kp
    for f in gain_design.BLEND_FRACTIONS:
        blend = gain_design.blend_schedule(tracking, recovery, f)
        assert gain_design.worst_radius(params, blend)[0] < 1.0, f
