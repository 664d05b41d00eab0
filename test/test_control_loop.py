"""Tests of BalanceLoop: parameters, enable/estop, and closed loops on the simulator."""

import math

import numpy as np
import pytest

from twowheel_ros.control import controllers
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import default_params
from twowheel_ros.control.control_loop import LoopOutput
from twowheel_ros.control.control_loop import Measurement
from twowheel_ros.control.control_loop import measurement_from_counts
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

PERIOD = 5e-3


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def _still(t, **kw):
    base = {'wheel_rel_rad': (0.0, 0.0), 'accel_mps2': (0.0, 0.0, 9.81), 'payload_q_m': 0.0}
    base.update(kw)
    return Measurement(**base)


def test_params_hold_every_tunable_with_defaults(params):
    loop = BalanceLoop(params)
    p = loop.params
    for name in ('controller', 'pd_wheel_kp', 'pd_tilt_kd', 'pd_yaw_kp', 'max_volts',
                 'ramp_v_per_s', 'max_tilt_rad', 'sensor_timeout_s', 'payload_max_speed_m_s',
                 'gain_schedule_q_m', 'lqr_tilt_kp', 'friction_ff_fraction'):
        assert name in p
    assert p == default_params(params)
    assert p['ramp_v_per_s'] == pytest.approx(400.0 / 127.0 * 12.0)


@pytest.mark.parametrize('name, value, match', [
    ('controller', 'pid', "'controller': 'pid' is not one of paper_pd, lqr"),
    ('max_volts', -1.0, r"'max_volts': -1.0 is below the minimum 0.1 \(allowed: \[0.1, 12\] V\)"),
    ('max_volts', 20.0, r"'max_volts': 20.0 is above the maximum 12 \(allowed: \[0.1, 12\] V\)"),
    ('pd_tilt_kp', float('nan'), r"'pd_tilt_kp': nan is not finite \(allowed: .* V/rad\)"),
    ('pd_tilt_kp', 'high', "'pd_tilt_kp': 'high' is not of type float"),
    ('pd_tilt_kp', 1e30, r'above the maximum 1000 \(allowed: \[-1000, 1000\] V/rad\)'),
    ('no_such_gain', 1.0, 'unknown parameter'),
    ('lqr_tilt_kp', [1.0], 'entries'),
    ('lqr_tilt_kp', [1.0, float('inf')], r"'lqr_tilt_kp': item 1 = inf is not finite"),
    ('max_tilt_rad', 2.0, r'above the maximum 1.5 \(allowed: \[0.01, 1.5\] rad\)'),
    ('diff_integral_limit_v', 0.0, 'below the minimum 0.01'),
    ('diff_integral_deadband_rad', 0.2, r'\[0, 0.1\] rad'),
    ('lqr_wheel_diff_ki', [1.0], 'entries'),
    ('recovery_engage_tilt_rad', 0.01, 'recovery_release_tilt_rad .* must be below'),
    ('recovery_engage_tilt_rad', 0.3, 'below max_tilt_rad'),
    ('recovery_release_tilt_rad', 0.0, r'below the minimum 0.001 \(allowed: \[0.001, 1.5\] rad'),
    ('recovery_release_s', 0.0, 'below the minimum'),
    ('recovery_gains', 1, 'is not of type bool'),
    ('lqr_recovery_tilt_kp', [1.0], 'recovery gain schedule refused'),
    ('trajectory_max_points', 0.5, 'is not of type int'),
])
def test_invalid_parameters_are_refused_with_a_reason(params, name, value, match):
    loop = BalanceLoop(params)
    before = loop.params
    with pytest.raises(ValueError, match=match):
        loop.set_param(name, value)
    assert loop.params == before


def test_recovery_lists_are_checked_while_the_mode_is_off(params):
    loop = BalanceLoop(params, {'recovery_gains': False})
    assert loop.controller.recovery is None
    with pytest.raises(ValueError, match='recovery gain schedule refused.*twowheel_gains'):
        loop.set_param('lqr_recovery_tilt_kp', [1.0])


def test_set_params_is_atomic(params):
    loop = BalanceLoop(params)
    before = loop.params
    with pytest.raises(ValueError):
        loop.set_params({'pd_tilt_kp': 50.0, 'max_volts': -3.0})
    assert loop.params == before
    loop.set_params({'pd_tilt_kp': 50.0, 'controller': 'paper_pd'})
    assert loop.controller.gains_at(0.0).tilt_kp == 50.0


def test_disabled_and_estopped_loops_output_zero(params):
    loop = BalanceLoop(params)
    out = loop.step(0.0, _still(0.0, accel_mps2=(-0.5, 0.0, 9.8)))
    assert isinstance(out, LoopOutput)
    assert (out.volts_l, out.volts_r) == (0.0, 0.0) and not out.status['enabled']
    loop.enable(True)
    out = loop.step(0.005, _still(0.005, accel_mps2=(-0.5, 0.0, 9.8)))
    assert out.volts_l != 0.0
    loop.estop()
    for k in range(3):
        out = loop.step(0.01 + k * PERIOD, _still(0.0))
        assert (out.volts_l, out.volts_r) == (0.0, 0.0) and out.status['estopped']
    loop.enable(True)
    assert loop.enabled


def test_payload_setpoint_outside_stroke_is_refused(params):
    loop = BalanceLoop(params)
    with pytest.raises(ValueError, match='outside the stroke'):
        loop.set_payload_setpoint(0.06)


def test_measurement_from_counts_scales(params):
    m = measurement_from_counts((90, -180), (0, 0, 1333), 0.01, params)
    assert m.wheel_rel_rad == pytest.approx((math.pi / 2, -math.pi))
    assert m.accel_mps2 == pytest.approx((0.0, 0.0, params.gravity))
    assert m.payload_q_m == 0.01


def test_status_reports_references_errors_and_gains(params):
    loop = BalanceLoop(params)
    loop.set_trajectory([0.0, 1.0], [[0.0, 0.0], [0.1, -0.1]], start_time_s=0.0)
    loop.enable(True)
    # The reference starts at rest and has joined the trajectory well before 0.5 s.
    for k in range(101):
        out = loop.step(k * PERIOD, _still(k * PERIOD))
    for key in ('ref_l_rad', 'ref_r_rad', 'ref_l_rate', 'error_l_rad', 'error_r_rad',
                'tilt_rad', 'tilt_var', 'gains', 'payload_setpoint_m'):
        assert key in out.status
    assert out.status['ref_l_rad'] == pytest.approx(0.05)
    assert out.status['ref_r_rate'] == pytest.approx(-0.1)
    assert out.status['gains']['tilt_kp'] == loop.controller.gains_at(0.0).tilt_kp


def test_a_second_trajectory_or_cmd_vel_never_steps_the_reference(params):
    loop = BalanceLoop(params)
    loop.set_trajectory([0.0, 10.0], [[0.0, 0.0], [5.0, 5.0]], start_time_s=0.0)
    loop.enable(True)
    refs = []
    for k in range(1200):
        t = k * PERIOD
        if k == 400:
            # A second publisher: hold still far away, from now on.
            loop.set_trajectory([0.0], [[-1.0, 1.0]])
        if 800 <= k < 1000:
            loop.set_cmd_vel(0.0, 1.0, t)
        if k == 1000:
            loop.set_trajectory([0.0, 1.0], [[0.0, 0.0], [0.5, 0.5]], start_time_s=t)
        out = loop.step(t, _still(t))
        refs.append((out.status['ref_l_rad'], out.status['ref_r_rad']))
    refs = np.array(refs)
    acc = np.diff(refs, n=2, axis=0) / PERIOD ** 2
    c_lim, d_lim = loop.cmd_vel.wheel_acc_limits()
    # Each wheel's acceleration is bounded by both modes' limits (plus the sources' own).
    assert np.max(np.abs(acc)) < 1.05 * (c_lim + d_lim)
    assert np.max(np.abs(np.diff(refs, axis=0))) < 0.6 * PERIOD * 10.0


def test_accel_feedforward_leans_for_the_reference_acceleration(params):
    from twowheel_ros.control import gain_design
    from twowheel_ros.model import linear_model
    # 0.5 rad/s^2 on both wheels from t = 0, as given rates.
    times = np.arange(0.0, 2.0, 0.01)
    pos = 0.25 * times[:, None] ** 2 * np.ones((1, 2))
    rates = 0.5 * times[:, None] * np.ones((1, 2))
    tilt_per, volts_per = gain_design.accel_feedforward_common(
        linear_model.upright_model(params, 0.0).common)
    outs = {}
    for fraction in (0.0, 1.0):
        loop = BalanceLoop(params, {'accel_ff_fraction': fraction})
        loop.set_trajectory(times, pos, rates, start_time_s=0.0)
        loop.enable(True)
        for k in range(200):
            out = loop.step(k * PERIOD, _still(k * PERIOD))
        outs[fraction] = out.status
    assert outs[0.0]['accel_ff_tilt_rad'] == 0.0 and outs[0.0]['accel_ff_v'] == 0.0
    assert outs[1.0]['accel_ff_tilt_rad'] == pytest.approx(0.5 * tilt_per, rel=1e-6)
    # Beyond the acceleration's own volts: the lead of the rate's volts (positive while
    # speeding up) and the friction share the law leaves, at 1 rad/s forward.
    extra = outs[1.0]['accel_ff_v'] - 0.5 * volts_per
    friction_left = 0.2 * loop.controller.limits.friction_volts
    assert friction_left < extra < friction_left + 0.05
    # Forward acceleration needs a forward lean.
    assert tilt_per > 0.0


def test_accel_feedforward_holds_the_linear_model_still_in_tilt(params):
    from twowheel_ros.control import gain_design
    from twowheel_ros.model import linear_model
    mode = linear_model.upright_model(params, 0.03).common
    tilt, volts = gain_design.accel_feedforward_common(mode)
    acc = mode.a @ np.array([0.0, tilt, 0.0, 0.0]) + mode.b[:, 0] * volts
    assert acc[2] == pytest.approx(1.0) and acc[3] == pytest.approx(0.0, abs=1e-9)


def _closed_loop(params, duration_s, setup=None, each=None, seed=7, controller='lqr'):
    sim = Simulator(params, SimConfig(seed=seed))
    loop = BalanceLoop(params, {'controller': controller})
    if setup is not None:
        setup(loop)
    loop.enable(True)
    vb = sim.battery_v
    rows = []
    for k in range(int(round(duration_s / PERIOD))):
        t = k * PERIOD
        if each is not None:
            each(loop, t)
        truth = sim.true_state()
        out = loop.step(t, measurement_from_counts(sim.encoder_counts(), sim.accel_counts(),
                                                   truth.q[3], params))
        rows.append((t, truth.q[0], truth.q[1], truth.q[2], truth.q[3], out.payload_target_m,
                     truth.on_roller, out.status['tripped'], truth.lost_steps))
        sim.set_motor_speeds(volts_to_speed(out.volts_l, vb), volts_to_speed(out.volts_r, vb))
        sim.set_payload_step_command(int(round(out.payload_target_m / params.step_length_m)))
        sim.advance(PERIOD)
    return np.array(rows, dtype=float)


@pytest.mark.parametrize('controller', ['lqr', 'paper_pd'])
def test_full_stroke_payload_move_keeps_balance(params, controller):
    rows = _closed_loop(params, 6.0, setup=lambda loop: loop.set_payload_setpoint(0.048),
                        controller=controller)
    assert not rows[:, 6].any() and not rows[:, 7].any(), 'fell or tripped'
    top = params.stroke_steps * params.step_length_m
    assert rows[-1, 5] == pytest.approx(top)
    assert rows[-1, 4] == pytest.approx(top, abs=params.step_length_m)
    assert rows[-1, 8] == 0
    # Target 2 deg; generous bound for a test.
    assert np.max(np.abs(rows[:, 3])) < math.radians(4.0)


def test_cmd_vel_drives_forward_and_turns(params):
    def each(loop, t):
        if t < 2.0:
            loop.set_cmd_vel(0.1, 0.5, t)
    rows = _closed_loop(params, 4.0, each=each)
    assert not rows[:, 6].any() and not rows[:, 7].any(), 'fell or tripped'
    rw = params.wheel_radius
    travel = rw * 0.5 * (rows[-1, 1] + rows[-1, 2])
    yaw = rw * (rows[-1, 2] - rows[-1, 1]) / params.wheel_track
    # About 0.1 m/s for 2 s (plus the braking ramps) and 0.5 rad/s for 2 s.
    assert 0.1 < travel < 0.4
    assert 0.5 < yaw < 1.5


@pytest.mark.parametrize('tilt_deg', [2.0, -4.0])
def test_step_from_a_tilted_start_survives(params, tilt_deg):
    scenario = build_scenario('step', params, duration_s=4.0)
    result = run_scenario(scenario, params, controller='lqr', io='direct', seed=0,
                          initial_tilt_rad=math.radians(tilt_deg), stop_on_fall=True)
    assert result.metrics['fell'] is False
    truth0 = result.log.column('true_theta_rad')[0]
    assert truth0 == pytest.approx(math.radians(tilt_deg))


@pytest.mark.parametrize('tilt_deg', [5.0, -6.0])
def test_lqr_recovery_mode_recovers_from_a_large_tilt_on_the_rig(params, tilt_deg):
    # doc/model.md: the structure holds from at least 5 deg. The tracking gains alone fall
    # there (the slew-limited output reverses too late); the recovery mode does not.
    scenario = build_scenario('step', params, duration_s=4.0)
    results = {}
    for recovery in (True, False):
        results[recovery] = run_scenario(
            scenario, params, controller='lqr', io='rig', seed=1,
            loop_config={'recovery_gains': recovery},
            initial_tilt_rad=math.radians(tilt_deg), stop_on_fall=True).metrics
    assert results[False]['fell'] is True
    assert results[True]['fell'] is False
    # Its swings from these tilts: doc/decisions/recovery-mode.md.
    assert results[True]['max_tilt_deg'] < 11.0


@pytest.mark.parametrize('seed', [0, 3, 4])
def test_lqr_keeps_balance_through_the_step_on_the_rig(params, seed):
    # The first release's lqr weights fell here at these seeds: a pitch oscillation
    # after the 5 deg turning step (doc/decisions/lqr-weights.md).
    scenario = build_scenario('step', params, duration_s=6.0)
    result = run_scenario(scenario, params, controller='lqr', io='rig', seed=seed,
                          stop_on_fall=True)
    assert result.metrics['fell'] is False
    # The control target for the tracking scenarios (doc/control.md).
    assert result.metrics['max_tilt_deg'] < 3.0


def test_lqr_tracks_the_ideal_sine_and_settles_the_ideal_step(params):
    # The yaw integral removes the friction error of the turning mode; without it the
    # ideal step stays short and never settles (doc/decisions/yaw-integral.md).
    sine = run_scenario(build_scenario('sine', params, duration_s=30.0), params,
                        controller='lqr', io='ideal', seed=0)
    assert sine.metrics['tracking_rms_deg'] < 0.8
    step = run_scenario(build_scenario('step', params, duration_s=6.0), params,
                        controller='lqr', io='ideal', seed=0)
    assert step.metrics['overshoot_pct'] < 5.0
    assert step.metrics['settling_time_s'] is not None and step.metrics['settling_time_s'] < 3.0


@pytest.mark.parametrize('seed', [5, 6])
def test_lqr_step_heading_does_not_overshoot_while_the_pitch_mode_rocks(params, seed):
    # At these seeds the pitch mode's rocking breaks one wheel free before the other
    # right after the heading step; an integral left pushing toward the passed target
    # drove the heading beyond its band (doc/decisions/yaw-integral.md).
    step = run_scenario(build_scenario('step', params, duration_s=6.0), params,
                        controller='lqr', io='rig', seed=seed)
    assert step.metrics['heading_overshoot_pct'] < 5.0
    assert step.metrics['heading_settling_time_s'] is not None
    assert step.metrics['heading_settling_time_s'] < 2.0


def _holding_a_turned_heading(params):
    """Return (loop, run): lqr enabled on a heading 0.1 rad away, run(n) steps n times."""
    loop = BalanceLoop(params)
    # The yaw integral builds up once the slew limit lets the output follow.
    loop.set_trajectory([0.0, 10.0], [[-0.1, 0.1], [-0.1, 0.1]], [[0.0, 0.0], [0.0, 0.0]],
                        start_time_s=0.0)
    loop.enable(True)
    clock = {'t': 0.0}

    def run(n):
        for _ in range(n):
            loop.step(clock['t'], _still(clock['t']))
            clock['t'] += PERIOD

    return loop, run


def test_yaw_integral_is_cleared_when_the_motors_stop(params):
    loop, run = _holding_a_turned_heading(params)
    run(100)
    assert loop.controller.diff_integral_v > 0.0
    # A parameter change keeps it (bumpless), within the new bound.
    loop.set_param('diff_integral_limit_v', 0.05)
    assert loop.controller.diff_integral_v == pytest.approx(0.05)
    loop.estop()
    run(1)
    assert loop.controller.diff_integral_v == 0.0
    loop.enable(True)
    run(100)
    assert loop.controller.diff_integral_v > 0.0
    loop.enable(False)
    assert loop.controller.diff_integral_v == 0.0


def test_lqr_pitch_mode_rocks_less_in_the_sine(params):
    # The turning sine commands no pitch motion, so the common (pitch) wheel error is
    # the rocking. The former friction feed-forward (0.6 of it, mode 'state') with the
    # encoders read as white noise of one count / sqrt(12) rocked above this bound
    # (doc/decisions/encoder-noise.md).
    scenario = build_scenario('sine', params, duration_s=20.0)
    result = run_scenario(scenario, params, controller='lqr', io='direct', seed=0)
    log = result.log
    after = log.column('t_s') > 1.0
    common = 0.5 * (log.column('true_left_rad') + log.column('true_right_rad')
                    - log.column('ref_left_rad') - log.column('ref_right_rad'))
    assert result.metrics['fell'] is False
    assert math.degrees(float(np.sqrt(np.mean(common[after] ** 2)))) < 5.5


def test_lqr_drive_starts_backward_without_a_tilt_spike(params):
    # To start the backward leg the wheels first roll forward so that the body leans
    # back. A pitch friction feed-forward that followed the reference's sign held them
    # stuck against that and the body fell back beyond the bound at this seed
    # (doc/decisions/friction-feedforward.md).
    result = run_scenario(build_scenario('drive', params), params, controller='lqr',
                          io='rig', seed=5)
    assert result.metrics['fell'] is False
    assert result.metrics['max_tilt_deg'] < 3.0


def test_yaw_integral_is_dropped_for_a_law_without_one(params):
    # Switching a running loop from lqr (yaw integral) to paper_pd (none): the carried
    # volts would stay added to the yaw output forever, since nothing integrates them.
    loop, run = _holding_a_turned_heading(params)
    run(100)
    assert loop.controller.diff_integral_v > 0.0
    loop.set_param('controller', 'paper_pd')
    assert loop.controller.diff_integral_v == 0.0
    run(1)
    assert loop.controller.diff_integral_v == 0.0


def test_a_parameter_change_keeps_the_recovery_mode_engaged(params):
    loop = BalanceLoop(params)
    tilted = controllers.ControlInput(
        ref_l_rad=0.0, ref_r_rad=0.0, ref_l_rate=0.0, ref_r_rate=0.0, wheel_l_rad=0.0,
        wheel_r_rad=0.0, wheel_l_rate=0.0, wheel_r_rate=0.0, tilt_rad=math.radians(4.0),
        tilt_rate=0.0, input_offset_v=0.0)
    loop.controller.compute(tilted, 0.0)
    assert loop.controller.recovery_fraction == 1.0
    loop.set_param('cmd_vel_max_linear_m_s', 0.2)
    assert loop.controller.recovery_fraction == 1.0
    loop.set_param('recovery_gains', False)
    assert loop.controller.recovery_fraction == 0.0
    loop.set_param('recovery_gains', True)
    # Stopping the motors or enabling again starts on the tracking gains.
    for stop in (loop.estop, lambda: loop.enable(True), lambda: loop.enable(False)):
        loop.controller.compute(tilted, 0.0)
        assert loop.controller.recovery_fraction == 1.0
        stop()
        assert loop.controller.recovery_fraction == 0.0


def test_estimator_input_model_is_a_checked_choice():
    loop = BalanceLoop(default_vehicle_params())
    loop.set_param('estimator_input_model', 'md25_ticks')
    with pytest.raises(ValueError, match='estimator_input_model'):
        loop.set_param('estimator_input_model', 'guess')
    assert loop.params['estimator_input_model'] == 'md25_ticks'


def test_push_survived_when_the_accelerometer_leaves_rate_and_offset_alone(params):
    # 0.035 N s at the payload's height: read by the full update as an offset torque
    # that tilts the body back, so the law drives the wheels from under it.
    scenario = build_scenario('push', params, impulse_ns=0.035)
    results = {corrects: run_scenario(scenario, params, 'lqr', 'rig', 0,
                                      {'estimator_accel_corrects_rate_offset': corrects},
                                      stop_on_fall=True).metrics
               for corrects in (True, False)}
    assert not results[False]['fell']
    assert results[False]['max_tilt_deg'] < results[True]['max_tilt_deg']


@pytest.mark.parametrize('name, value', [('estimator_input_spread_scale', 2.0),
                                         ('estimator_accel_corrects_rate_offset', False),
                                         ('estimator_input_model', 'md25_ticks')])
def test_a_changed_filter_setting_rebuilds_the_filter_and_an_unchanged_one_does_not(
        params, name, value):
    loop = BalanceLoop(params)
    built = loop.estimator
    loop.set_params({name: default_params(params)[name]})
    assert loop.estimator is built
    loop.set_params({name: value})
    assert loop.estimator is not built
    assert loop.estimator.config == BalanceLoop(params, {name: value}).estimator.config
