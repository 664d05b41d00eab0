"""Tests of the scenario reference generators (doc/scenarios.md)."""

import math

import numpy as np
import pytest

from twowheel_ros.model import kinematics
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import cmd_vel_script_reference
from twowheel_ros.scenarios.catalogue import METRIC_KEYS
from twowheel_ros.scenarios.catalogue import payload_top_speed_m_s
from twowheel_ros.scenarios.catalogue import PiecewiseLinear
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES

PARAMS = default_vehicle_params()


def test_every_scenario_builds_with_opposite_wheels_and_known_metrics():
    for name in SCENARIO_NAMES:
        sc = build_scenario(name, PARAMS)
        assert sc.name == name
        assert sc.duration_s > 0.0
        assert sc.metrics <= set(METRIC_KEYS)
        t = np.linspace(0.0, sc.duration_s, 777)
        pos, rate = sc.wheel_reference.sample_many(t)
        assert pos.shape == (777, 2) and rate.shape == (777, 2)
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(rate))
        if name != 'drive':
            np.testing.assert_allclose(pos[:, 1], -pos[:, 0], atol=1e-15)
            np.testing.assert_allclose(rate[:, 1], -rate[:, 0], atol=1e-15)


def test_unknown_scenario_and_bad_duration_are_refused():
    with pytest.raises(ValueError, match='unknown scenario'):
        build_scenario('wobble', PARAMS)
    with pytest.raises(ValueError, match='duration'):
        build_scenario('step', PARAMS, duration_s=0.0)
    with pytest.raises(ValueError, match='duration'):
        build_scenario('step', PARAMS, duration_s=math.inf)


def test_step_is_five_degrees_at_one_second_right_continuous():
    sc = build_scenario('step', PARAMS)
    assert sc.duration_s == 20.0
    assert sc.wheel_setpoint(0.999).left_rad == 0.0
    s = sc.wheel_setpoint(1.0)
    assert s.left_rad == pytest.approx(0.08727, abs=1e-5)
    assert s.right_rad == -s.left_rad
    assert s.left_rate_rad_s == 0.0
    assert sc.wheel_setpoint(19.0).left_rad == pytest.approx(math.radians(5.0))
    assert len(sc.moves) == 1 and sc.moves[0].end_s == 1.0
    assert 'settling_time_s' in sc.metrics and 'max_impulse_ns' not in sc.metrics


def test_staged_follows_the_paper_timeline():
    sc = build_scenario('staged', PARAMS)
    expect = {5.0: 0.5, 10.0: 1.0, 15.0: 1.0, 25.0: 1.5, 35.0: 2.0, 45.0: 2.5, 60.0: 3.0,
              75.0: 1.5, 90.0: 0.0, 100.0: 0.0}
    for t, left in expect.items():
        s = sc.wheel_setpoint(t)
        assert s.left_rad == pytest.approx(left, abs=1e-12), t
        assert s.right_rad == pytest.approx(-left, abs=1e-12)
    assert sc.wheel_setpoint(5.0).left_rate_rad_s == pytest.approx(0.1)
    assert sc.wheel_setpoint(75.0).left_rate_rad_s == pytest.approx(-0.3)
    assert sc.wheel_setpoint(15.0).left_rate_rad_s == 0.0
    assert [m.size_rad for m in sc.moves] == [1.0, 1.0, 1.0, -3.0]


def test_sine_amplitude_period_and_rate_are_consistent():
    sc = build_scenario('sine', PARAMS)
    assert sc.duration_s == 100.0
    assert sc.wheel_setpoint(2.5).left_rad == pytest.approx(math.radians(10.0))
    assert sc.wheel_setpoint(10.0).left_rad == pytest.approx(0.0, abs=1e-12)
    t = np.linspace(0.0, 20.0, 20001)
    pos, rate = sc.wheel_reference.sample_many(t)
    numeric = np.gradient(pos[:, 0], t)
    np.testing.assert_allclose(rate[1:-1, 0], numeric[1:-1], atol=1e-5)
    assert 'settling_time_s' not in sc.metrics


def test_payload_moves_full_stroke_three_times_at_top_speed():
    sc = build_scenario('payload', PARAMS)
    stroke = PARAMS.stroke_steps * PARAMS.step_length_m
    top = payload_top_speed_m_s(PARAMS)
    assert top == pytest.approx(500 * 1.2192e-3 / 48)
    t = np.arange(0.0, sc.duration_s, 1e-3)
    q = np.array([sc.payload_setpoint_m(x) for x in t[::10]])
    assert q.max() == pytest.approx(stroke)
    assert q.min() == 0.0
    assert np.max(np.abs(np.diff(q))) <= top * 1e-2 * (1 + 1e-9)
    tops = np.diff((q >= stroke - 1e-12).astype(int))
    assert np.count_nonzero(tops == 1) == 3
    assert sc.wheel_setpoint(10.0).left_rad == 0.0
    assert 'payload_max_error_mm' in sc.metrics


def test_push_impulse_is_force_times_hold():
    sc = build_scenario('push', PARAMS, impulse_ns=0.8)
    (push,) = sc.disturbances
    assert push.duration_s == pytest.approx(0.1)
    assert push.force_n == pytest.approx(8.0)
    assert push.impulse_ns == pytest.approx(0.8)
    assert sc.disturbance_at(push.start_s) is push
    assert sc.disturbance_at(push.start_s + 0.1001) is None
    assert sc.disturbance_at(push.start_s - 1e-6) is None
    assert 'max_impulse_ns' in sc.metrics and 'recovery_time_s' in sc.metrics
    with pytest.raises(ValueError, match='ends before the push'):
        build_scenario('push', PARAMS, duration_s=2.05)


def test_drive_script_forward_turn_back_with_payload_at_top():
    sc = build_scenario('drive', PARAMS)
    forward, turn, back = sc.cmd_vel_script
    assert forward.linear_m_s == 0.2 and forward.end_s - forward.start_s == pytest.approx(5.0)
    assert turn.angular_rad_s * (turn.end_s - turn.start_s) == pytest.approx(math.pi / 2)
    assert back.linear_m_s == -0.2
    stroke = PARAMS.stroke_steps * PARAMS.step_length_m
    assert sc.payload_setpoint_m(forward.start_s) == pytest.approx(stroke)
    assert sc.cmd_vel(forward.start_s + 1.0) == (0.2, 0.0)
    assert sc.cmd_vel(back.end_s + 0.5) == (0.0, 0.0)
    assert build_scenario('sine', PARAMS).cmd_vel(3.0) is None
    # The unshaped reference: 1 m forward, 90 deg yaw, 1 m back.
    end = sc.wheel_setpoint(sc.duration_s)
    rw, track = PARAMS.wheel_radius, PARAMS.wheel_track
    travel = rw * (end.left_rad + end.right_rad) / 2.0
    yaw = rw * (end.right_rad - end.left_rad) / track
    assert travel == pytest.approx(0.0, abs=1e-12)
    assert yaw == pytest.approx(math.pi / 2)


def test_cmd_vel_to_wheel_rates_inverts_the_kinematics():
    left, right = kinematics.wheel_rates(0.3, -0.7, PARAMS)
    rw, track = PARAMS.wheel_radius, PARAMS.wheel_track
    assert rw * (left + right) / 2.0 == pytest.approx(0.3)
    assert rw * (right - left) / track == pytest.approx(-0.7)
    ref = cmd_vel_script_reference((), PARAMS, 5.0)
    assert ref.sample(4.0).left_rad == 0.0


def test_combined_is_sine_plus_payload_cycles():
    sc = build_scenario('combined', PARAMS)
    sine = build_scenario('sine', PARAMS)
    pay = build_scenario('payload', PARAMS)
    for t in (0.3, 3.7, 12.2, 40.0):
        assert sc.wheel_setpoint(t) == sine.wheel_setpoint(t)
        assert sc.payload_setpoint_m(t) == pay.payload_setpoint_m(t)


def test_short_duration_truncates_scored_moves():
    sc = build_scenario('staged', PARAMS, duration_s=25.0)
    assert [m.start_s for m in sc.moves] == [0.0, 20.0]
    assert sc.moves[-1].hold_end_s == 25.0
    assert build_scenario('step', PARAMS, duration_s=0.5).moves == ()


def test_piecewise_linear_jumps_holds_and_given_rates():
    f = PiecewiseLinear([0.0, 1.0, 1.0, 3.0], [0.0, 1.0, 5.0, 7.0])
    vals, rates = f.sample([-1.0, 0.5, 1.0, 2.0, 3.0, 9.0])
    np.testing.assert_allclose(vals[:, 0], [0.0, 0.5, 5.0, 6.0, 7.0, 7.0])
    np.testing.assert_allclose(rates[:, 0], [0.0, 1.0, 1.0, 1.0, 0.0, 0.0])
    g = PiecewiseLinear([0.0, 2.0], [0.0, 2.0], rates=[0.0, 4.0])
    assert g.sample(1.0)[1][0, 0] == pytest.approx(2.0)
    with pytest.raises(ValueError, match='must not decrease'):
        PiecewiseLinear([0.0, 2.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match='finite'):
        PiecewiseLinear([0.0, 1.0], [0.0, math.nan])


def test_points_sample_at_the_period():
    sc = build_scenario('sine', PARAMS, duration_s=2.0)
    times, pos, rate = sc.wheel_reference.points(0.005)
    assert times.size == 401 and times[-1] == pytest.approx(2.0)
    assert pos.shape == (401, 2)
    with pytest.raises(ValueError, match='period'):
        sc.wheel_reference.points(0.0)
