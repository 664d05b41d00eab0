"""Tests of the balance controllers: law structure, limits, and closed loops on the simulator."""

import math

import numpy as np
import pytest

from twowheel_ros.control import controllers
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import measurement_from_counts
from twowheel_ros.devices.md25 import output as md25_output
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

PERIOD = 5e-3


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def _inp(**kw):
    base = {'ref_l_rad': 0.0, 'ref_r_rad': 0.0, 'ref_l_rate': 0.0, 'ref_r_rate': 0.0,
            'wheel_l_rad': 0.0, 'wheel_r_rad': 0.0, 'wheel_l_rate': 0.0, 'wheel_r_rate': 0.0,
            'tilt_rad': 0.0, 'tilt_rate': 0.0}
    base.update(kw)
    return controllers.ControlInput(**base)


def _free_limits():
    return controllers.ControllerLimits(max_volts=1e3, ramp_v_per_s=1e9)


def test_gains_validation():
    with pytest.raises(ValueError, match='tilt_kp'):
        controllers.ControllerGains(1, 1, 1, 1, float('nan'), 1)
    with pytest.raises(ValueError, match='common_alpha'):
        controllers.ControllerGains(1, 1, 1, 1, 1, 1, common_alpha=2.5)
    with pytest.raises(ValueError, match='unknown gain'):
        controllers.ControllerGains.from_dict({'wheel_kp': 1.0})


def test_schedule_interpolates_and_clamps():
    a = controllers.ControllerGains(0, 0, 0, 0, 100, 10)
    b = controllers.ControllerGains(2, 2, 2, 2, 200, 20)
    sched = controllers.GainSchedule([0.0, 0.04], [a, b])
    assert sched.at(0.02).tilt_kp == pytest.approx(150.0)
    assert sched.at(-1.0).tilt_kp == 100.0
    assert sched.at(1.0).tilt_kd == 20.0
    with pytest.raises(ValueError, match='increase'):
        controllers.GainSchedule([0.0, 0.0], [a, b])


def test_paper_pd_is_wheel_pd_minus_tilt_pd_plus_yaw_pd():
    gains = controllers.ControllerGains(-5.0, -3.0, 0.0, 0.0, 80.0, 14.0)
    ctl = controllers.PaperPd(gains, PERIOD, _free_limits(), yaw_kp=90.0, yaw_kd=8.0,
                              yaw_lever=0.5)
    inp = _inp(ref_l_rad=0.1, ref_r_rad=-0.05, ref_l_rate=0.2, wheel_l_rad=0.02,
               wheel_r_rad=0.01, wheel_r_rate=0.3, tilt_rad=0.01, tilt_rate=-0.1)
    vl, vr = ctl.compute(inp, 0.0)
    e_l, e_r = 0.1 - 0.02, -0.05 - 0.01
    ed_l, ed_r = 0.2, -0.3
    # Yaw error e_phi = Rw (e_R - e_L) / H with Rw / H = 0.25 (lever 2 Rw / H = 0.5).
    e_yaw = 0.25 * (e_r - e_l)
    ed_yaw = 0.25 * (ed_r - ed_l)
    tilt = 80.0 * 0.01 + 14.0 * -0.1
    yaw = 90.0 * e_yaw + 8.0 * ed_yaw
    assert vl == pytest.approx(-5.0 * e_l - 3.0 * ed_l + tilt - yaw)
    assert vr == pytest.approx(-5.0 * e_r - 3.0 * ed_r + tilt + yaw)


def test_tilt_forward_drives_wheels_forward():
    ctl = controllers.PaperPd(controllers.ControllerGains(-5, -3, 0, 0, 80, 14), PERIOD,
                              _free_limits())
    vl, vr = ctl.compute(_inp(tilt_rad=0.02), 0.0)
    assert vl > 0.0 and vr > 0.0


def test_output_rate_limit_and_saturation_match_the_md25():
    limits = controllers.ControllerLimits(max_volts=12.0,
                                          ramp_v_per_s=md25_output.ramp_v_per_s(12.0))
    assert limits.ramp_v_per_s == pytest.approx(400.0 / 127.0 * 12.0)
    ctl = controllers.PaperPd(controllers.ControllerGains(0, 0, 0, 0, 1000, 0), PERIOD, limits)
    outs = [ctl.compute(_inp(tilt_rad=0.5), 0.0)[0] for _ in range(200)]
    steps = np.diff([0.0] + outs)
    assert np.max(np.abs(steps)) <= limits.ramp_v_per_s * PERIOD + 1e-12
    assert max(outs) == pytest.approx(12.0)


def test_output_stage_does_not_wind_up():
    gains = controllers.ControllerGains(0, 0, 0, 0, 1000, 0, common_alpha=0.3, diff_alpha=0.3)
    ctl = controllers.PaperPd(gains, PERIOD, controllers.ControllerLimits(max_volts=6.0))
    for _ in range(400):
        ctl.compute(_inp(tilt_rad=1.0), 0.0)
    # Demand reverses: the output must start down at once, not after unwinding.
    first = ctl.compute(_inp(tilt_rad=-1.0), 0.0)[0]
    assert first < 6.0


def test_friction_feedforward_modes():
    fv = 1.09
    limits = controllers.ControllerLimits(max_volts=1e3, ramp_v_per_s=1e9,
                                          friction_ff_fraction=1.0, friction_volts=fv,
                                          friction_ff_mode='state')
    ctl = controllers.PaperPd(controllers.ControllerGains(0, 0, 0, 0, 100, 0), PERIOD, limits)
    # Stuck wheel, law pushes forward: the whole friction voltage is added.
    assert ctl.compute(_inp(tilt_rad=0.01), 0.0)[0] == pytest.approx(1.0 + fv)
    ctl.reset()
    # Slipping backward: friction cancelled against the motion.
    assert ctl.compute(_inp(wheel_l_rate=-1.0, wheel_r_rate=-1.0), 0.0)[0] == \
        pytest.approx(-fv)
    with pytest.raises(ValueError, match='friction_ff_mode'):
        controllers.ControllerLimits(friction_ff_mode='magic').validate()


def test_drive_friction_feedforward_never_opposes_the_law():
    fv = 1.09

    def controller(mode):
        limits = controllers.ControllerLimits(
            max_volts=1e3, ramp_v_per_s=1e9, friction_ff_fraction=1.0,
            diff_friction_ff_fraction=0.6, friction_volts=fv, friction_ff_mode=mode)
        return controllers.PaperPd(controllers.ControllerGains(0, 0, 0, 0, 100, 0), PERIOD,
                                   limits)

    forward = {'wheel_l_rate': 1.0, 'wheel_r_rate': 1.0}
    # Stuck, or slipping the way the law pushes: the whole friction voltage is added.
    assert controller('drive').compute(_inp(tilt_rad=0.01), 0.0)[0] == pytest.approx(1.0 + fv)
    assert controller('drive').compute(_inp(tilt_rad=0.01, **forward), 0.0)[0] == \
        pytest.approx(1.0 + fv)
    # Slipping forward while the law brakes: 'state' pushes with the motion, against
    # the law; 'drive' adds nothing and leaves the braking to the friction.
    braking = _inp(tilt_rad=-0.01, **forward)
    assert controller('state').compute(braking, 0.0)[0] == pytest.approx(-1.0 + fv)
    assert controller('drive').compute(braking, 0.0)[0] == pytest.approx(-1.0)
    # A moving reference: 'state' feeds forward its sign, 'drive' still the law's (to
    # start backward a balancing robot first rolls forward).
    backward_ref = _inp(tilt_rad=0.01, ref_l_rate=-1.0, ref_r_rate=-1.0)
    assert controller('state').compute(backward_ref, 0.0)[0] < 1.0
    assert controller('drive').compute(backward_ref, 0.0)[0] > 1.0
    # The yaw share keeps the 'state' rule: wheels slipping apart, no law output.
    turning = _inp(wheel_l_rate=-1.0, wheel_r_rate=1.0)
    assert controller('drive').compute(turning, 0.0) == \
        pytest.approx(controller('state').compute(turning, 0.0))


def test_friction_feedforward_fractions_split_pitch_and_yaw():
    fv = 1.09
    gains = controllers.ControllerGains(0, 0, 0, 0, 0, 0)
    turning = _inp(wheel_l_rate=-1.0, wheel_r_rate=1.0)
    for common, diff in ((1.0, 0.0), (0.0, 0.8), (0.6, 0.8)):
        limits = controllers.ControllerLimits(
            max_volts=1e3, ramp_v_per_s=1e9, friction_ff_fraction=common,
            diff_friction_ff_fraction=diff, friction_volts=fv, friction_ff_mode='state')
        ctl = controllers.PaperPd(gains, PERIOD, limits)
        # Wheels slipping in opposite directions: friction is all differential.
        left, right = ctl.compute(turning, 0.0)
        assert (left, right) == (pytest.approx(-diff * fv), pytest.approx(diff * fv))
        ctl.reset()
        # Both slipping forward: all common.
        left, right = ctl.compute(_inp(wheel_l_rate=1.0, wheel_r_rate=1.0), 0.0)
        assert (left, right) == (pytest.approx(common * fv), pytest.approx(common * fv))
    with pytest.raises(ValueError, match='diff_friction_ff_fraction'):
        controllers.ControllerLimits(diff_friction_ff_fraction=2.0).validate()


def _yaw_integrator(ki=10.0, kp=0.0, **limits):
    gains = controllers.ControllerGains(0, 0, kp, 0, 0, 0, wheel_diff_ki=ki)
    base = {'max_volts': 1e3, 'ramp_v_per_s': 1e9}
    base.update(limits)
    return controllers.Lqr(controllers.GainSchedule([0.0], [gains]), PERIOD,
                           controllers.ControllerLimits(**base))


def _turned(err_w, rate_w=0.0):
    # Yaw error e_w = (e_R - e_L) / 2 = err_w, reference turning at rate_w.
    return _inp(ref_l_rad=-err_w, ref_r_rad=err_w, ref_l_rate=-rate_w, ref_r_rate=rate_w)


def test_yaw_integrator_sums_the_error_after_the_law_used_it():
    ctl = _yaw_integrator(ki=10.0)
    # The design's I_k: the first period sends nothing, each later one adds ki T e.
    outs = [ctl.compute(_turned(0.1), 0.0)[1] for _ in range(4)]
    assert outs == pytest.approx([0.0, 0.005, 0.010, 0.015])
    assert ctl.diff_integral_v == pytest.approx(0.02)
    left, right = ctl.compute(_turned(0.0), 0.0)
    assert (left, right) == (pytest.approx(-0.02), pytest.approx(0.02))
    ctl.reset()
    assert ctl.diff_integral_v == 0.0


def test_yaw_integrator_is_bounded():
    ctl = _yaw_integrator(ki=1000.0, diff_integral_limit_v=0.7)
    for _ in range(200):
        ctl.compute(_turned(0.2), 0.0)
    assert ctl.diff_integral_v == pytest.approx(0.7)
    for _ in range(200):
        ctl.compute(_turned(-0.2), 0.0)
    assert ctl.diff_integral_v == pytest.approx(-0.7)
    with pytest.raises(ValueError, match='diff_integral_limit_v'):
        controllers.ControllerLimits(diff_integral_limit_v=0.0).validate()


@pytest.mark.parametrize('limits', [{'ramp_v_per_s': 1.0}, {'max_volts': 1.0}])
def test_yaw_integrator_does_not_wind_up_while_the_output_is_limited(limits):
    # kp 100 V/rad on 0.1 rad wants 10 V: the slew limit (5 mV per period) or the
    # voltage limit (1 V) cuts it every period, so nothing is integrated that way.
    ctl = _yaw_integrator(ki=10.0, kp=100.0, **limits)
    for _ in range(100):
        ctl.compute(_turned(0.1), 0.0)
        assert ctl.last_terms['saturated']
    assert ctl.diff_integral_v == 0.0
    # Once the output has followed a reversed error, the integration resumes.
    for _ in range(300):
        ctl.compute(_turned(-1e-4), 0.0)
    assert not ctl.last_terms['saturated'] and ctl.diff_integral_v < 0.0


def test_yaw_integrator_dead_band_only_while_the_heading_is_held():
    ctl = _yaw_integrator(ki=10.0, diff_integral_deadband_rad=0.01)
    ctl.compute(_turned(0.008), 0.0)
    assert ctl.diff_integral_v == 0.0
    # Beyond the band only the excess is integrated.
    ctl.compute(_turned(0.018), 0.0)
    assert ctl.diff_integral_v == pytest.approx(10.0 * PERIOD * 0.008)
    ctl.reset()
    # While the reference turns every error counts.
    ctl.compute(_turned(0.008, rate_w=0.1), 0.0)
    assert ctl.diff_integral_v == pytest.approx(10.0 * PERIOD * 0.008)
    with pytest.raises(ValueError, match='diff_integral_deadband_rad'):
        controllers.ControllerLimits(diff_integral_deadband_rad=-1.0).validate()


def test_yaw_integral_is_cleared_once_a_held_heading_passes_its_target():
    ctl = _yaw_integrator(ki=10.0, diff_integral_deadband_rad=0.01)
    for _ in range(20):
        ctl.compute(_turned(-0.05), 0.0)
    grown = ctl.diff_integral_v
    assert grown < 0.0
    # Past the target but inside the dead band: kept (a count's wobble is no overshoot).
    ctl.compute(_turned(0.008), 0.0)
    assert ctl.diff_integral_v == pytest.approx(grown)
    # While the reference turns, a sign change is tracking, not an overshoot: kept.
    ctl.compute(_turned(0.02, rate_w=0.1), 0.0)
    kept = ctl.diff_integral_v
    assert kept == pytest.approx(grown + 10.0 * PERIOD * 0.02)
    # Held and beyond the band on the other side: cleared, then it integrates afresh.
    ctl.compute(_turned(0.02), 0.0)
    assert ctl.diff_integral_v == pytest.approx(10.0 * PERIOD * (0.02 - 0.01))
    # An error on the integral's own side never clears it.
    ctl.compute(_turned(0.05), 0.0)
    assert ctl.diff_integral_v > 10.0 * PERIOD * 0.01


def test_paper_pd_has_no_yaw_integral():
    gains = controllers.ControllerGains(-5.0, -3.0, 0.0, 0.0, 80.0, 14.0)
    ctl = controllers.PaperPd(gains, PERIOD, _free_limits(), yaw_kp=90.0, yaw_kd=8.0)
    for _ in range(50):
        ctl.compute(_turned(0.1), 0.0)
    assert ctl.gains_at(0.0).wheel_diff_ki == 0.0 and ctl.diff_integral_v == 0.0


def _closed_loop(params, controller, duration_s, trajectory=None, theta0=0.0, seed=3):
    sim = Simulator(params, SimConfig(seed=seed, plant=PlantConfig(initial_theta_rad=theta0)))
    loop = BalanceLoop(params, {'controller': controller})
    if trajectory is not None:
        loop.set_trajectory(*trajectory, start_time_s=0.0)
    loop.enable(True)
    vb = sim.battery_v
    rows = []
    for k in range(int(round(duration_s / PERIOD))):
        t = k * PERIOD
        truth = sim.true_state()
        out = loop.step(t, measurement_from_counts(sim.encoder_counts(), sim.accel_counts(),
                                                   truth.q[3], params))
        rows.append((t, truth.q[0], truth.q[1], truth.q[2], out.status['tilt_rad'],
                     truth.on_roller, out.status['tripped']))
        sim.set_motor_speeds(volts_to_speed(out.volts_l, vb), volts_to_speed(out.volts_r, vb))
        sim.set_payload_step_command(int(round(out.payload_target_m / params.step_length_m)))
        sim.advance(PERIOD)
    return np.array(rows, dtype=float)


STEP = ([0.0, 1.0, 1.0, 60.0], [[0.0, 0.0], [0.0, 0.0], [-0.08727, 0.08727],
                                [-0.08727, 0.08727]])


@pytest.mark.parametrize('controller', ['paper_pd', 'lqr'])
def test_step_closed_loop_on_realistic_simulator(params, controller):
    rows = _closed_loop(params, controller, 6.0, STEP)
    assert not rows[:, 5].any() and not rows[:, 6].any(), 'fell or tripped'
    assert np.max(np.abs(rows[:, 3])) < math.radians(5.0)
    # The differential (yaw) part of the step is followed: within 2 deg after 5 s.
    diff = 0.5 * (rows[:, 2] - rows[:, 1])
    late = rows[:, 0] > 3.0
    assert np.max(np.abs(diff[late] - 0.08727)) < math.radians(2.0)


def test_lqr_recovers_from_initial_tilt(params):
    rows = _closed_loop(params, 'lqr', 4.0, theta0=math.radians(2.0))
    assert not rows[:, 5].any() and not rows[:, 6].any(), 'fell or tripped'
    assert np.max(np.abs(rows[rows[:, 0] > 1.0, 3])) < math.radians(4.0)


def test_negative_yaw_integral_gain_is_refused():
    with pytest.raises(ValueError, match='wheel_diff_ki must be >= 0'):
        controllers.ControllerGains(0, 0, 0, 0, 0, 0, wheel_diff_ki=-1.0)


def _recovering_lqr(engage_deg=3.0, release_deg=1.0, release_s=0.02):
    # Tracking gains tilt_kp 10, recovery 30: the blend shows in the tilt's volts.
    track = controllers.GainSchedule([0.0], [controllers.ControllerGains(0, 0, 0, 0, 10, 0)])
    slow = controllers.GainSchedule([0.0], [controllers.ControllerGains(0, 0, 0, 0, 30, 0)])
    mode = controllers.RecoveryMode(slow, math.radians(engage_deg), math.radians(release_deg),
                                    release_s)
    limits = controllers.ControllerLimits(max_volts=1e3, ramp_v_per_s=1e9)
    return controllers.Lqr(track, PERIOD, limits, recovery=mode)


def test_lqr_recovery_engages_at_once_holds_and_hands_back_slowly():
    ctl = _recovering_lqr()
    tilt_kp = []
    for tilt_deg in (2.9, 3.0, 2.0, 1.1):
        ctl.compute(_inp(tilt_rad=math.radians(tilt_deg)), 0.0)
        tilt_kp.append(ctl.last_gains.tilt_kp)
    # Below engage: tracking; at engage: recovery at once, kept while above release.
    assert tilt_kp == [10.0, 30.0, 30.0, 30.0]
    # Below release it hands back over release_s (4 periods here), linearly.
    fractions = []
    for _ in range(5):
        ctl.compute(_inp(tilt_rad=math.radians(0.5)), 0.0)
        fractions.append(ctl.recovery_fraction)
    assert fractions == pytest.approx([0.75, 0.5, 0.25, 0.0, 0.0])
    assert ctl.last_gains.tilt_kp == 10.0
    assert ctl.last_terms['recovery_fraction'] == 0.0
    ctl.compute(_inp(tilt_rad=-math.radians(4.0)), 0.0)
    assert ctl.recovery_fraction == 1.0
    ctl.reset()
    assert ctl.recovery_fraction == 0.0


@pytest.mark.parametrize('engage, release, release_s, match', [
    (3.0, 3.0, 1.0, 'release_rad < engage_rad'), (100.0, 1.0, 1.0, 'pi/2'),
    (3.0, 0.0, 1.0, 'positive'), (3.0, 1.0, float('nan'), 'positive')])
def test_recovery_mode_refuses_bad_settings(engage, release, release_s, match):
    schedule = controllers.GainSchedule([0.0], [controllers.ControllerGains(0, 0, 0, 0, 0, 0)])
    with pytest.raises(ValueError, match=match):
        controllers.RecoveryMode(schedule, math.radians(engage), math.radians(release),
                                 release_s)
    with pytest.raises(ValueError, match='stroke points'):
        controllers.Lqr(schedule, PERIOD, recovery=controllers.RecoveryMode(
            controllers.GainSchedule([0.0, 1.0], [schedule.gains[0]] * 2), 0.05, 0.02, 1.0))
