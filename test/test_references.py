"""Tests of trajectory following, cmd_vel shaping and the payload position loop."""

import math

import numpy as np
import pytest

from twowheel_ros.control.references import CmdVelShaper
from twowheel_ros.control.references import PayloadLimiter
from twowheel_ros.control.references import ReferenceBlend
from twowheel_ros.control.references import TrajectoryFollower
from twowheel_ros.model.vehicle import default_vehicle_params


def test_trajectory_interpolates_positions_and_slope_rates():
    traj = TrajectoryFollower()
    assert traj.sample(0.0) is None
    traj.load([0.0, 2.0], [[0.0, 0.0], [1.0, -2.0]], start_time_s=10.0)
    left, right, lr, rr = traj.sample(11.0)
    assert (left, right) == pytest.approx((0.5, -1.0))
    assert (lr, rr) == pytest.approx((0.5, -1.0))
    assert traj.sample(9.0) == (0.0, 0.0, 0.0, 0.0)
    assert traj.sample(20.0)[:2] == pytest.approx((1.0, -2.0))
    assert traj.sample(20.0)[2:] == (0.0, 0.0)
    assert traj.end_time_s == 12.0


def test_trajectory_uses_given_rates_as_feedforward():
    traj = TrajectoryFollower()
    traj.load([0.0, 1.0], [[0.0, 0.0], [0.0, 0.0]], [[3.0, 4.0], [5.0, 6.0]])
    assert traj.sample(0.5)[2:] == pytest.approx((4.0, 5.0))


def test_repeated_knot_is_a_right_continuous_step():
    traj = TrajectoryFollower()
    traj.load([0.0, 1.0, 1.0, 5.0], [[0, 0], [0, 0], [0.1, -0.1], [0.1, -0.1]])
    assert traj.sample(0.999)[0] == pytest.approx(0.0)
    assert traj.sample(1.0)[0] == pytest.approx(0.1)
    assert traj.sample(1.0)[2] == 0.0


@pytest.mark.parametrize('times, pos, match', [
    ([0.0, 1.0, 0.5], [[0, 0]] * 3, 'knot 2'),
    ([0.0, float('nan')], [[0, 0]] * 2, 'knot 1'),
    ([0.0, 1.0], [[0, 0], [0, float('inf')]], 'knot 1'),
    ([0.0, 1.0], [[0, 0, 0]] * 2, 'shape'),
    ([], np.zeros((0, 2)), 'at least one'),
])
def test_bad_trajectory_is_refused_with_the_knot(times, pos, match):
    with pytest.raises(ValueError, match=match):
        TrajectoryFollower().load(times, pos)


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_cmd_vel_respects_acceleration_limit_and_kinematics(params):
    shaper = CmdVelShaper(params, max_linear_m_s=0.5, max_angular_rad_s=2.0,
                          max_linear_acc=0.5, max_angular_acc=1.0, timeout_s=1.0)
    shaper.set_command(0.2, 0.5, 0.0)
    speeds = []
    for k in range(200):
        shaper.step(k * 0.005, 0.005)
        speeds.append(shaper.linear)
    assert np.max(np.diff(speeds)) <= 0.5 * 0.005 + 1e-12
    assert shaper.linear == pytest.approx(0.2)
    _, _, rate_l, rate_r = shaper.step(1.0, 0.005)
    rw = params.wheel_radius
    half = 0.5 * params.wheel_track * shaper.angular
    assert rate_l == pytest.approx((0.2 - half) / rw)
    assert rate_r == pytest.approx((0.2 + half) / rw)
    assert rate_r > rate_l


def test_cmd_vel_jerk_bound_is_set_with_the_limits(params):
    def second_differences(jerk_per_s):
        shaper = CmdVelShaper(params, max_linear_acc=1.0, timeout_s=1.0)
        shaper.set_limits(0.5, 2.0, 1.0, 2.0, 1.0, jerk_per_s=jerk_per_s)
        shaper.set_command(0.3, 0.0, 0.0)
        speeds = []
        for k in range(30):
            shaper.step(k * 0.005, 0.005)
            speeds.append(shaper.linear)
        return np.diff(speeds, 2)
    # The acceleration changes by at most jerk * dt per period (0.15 s: before the
    # speed lands on its command).
    for jerk_per_s in (3.0, 12.0):
        assert np.max(np.abs(second_differences(jerk_per_s))) <= (
            jerk_per_s * 1.0 * 0.005 * 0.005 + 1e-12)
    assert np.max(second_differences(12.0)) > 3.0 * 0.005 * 0.005
    with pytest.raises(ValueError):
        CmdVelShaper(params).set_limits(0.5, 2.0, 1.0, 2.0, 1.0, jerk_per_s=-1.0)


def test_cmd_vel_times_out_to_a_stop(params):
    shaper = CmdVelShaper(params, max_linear_acc=1.0, timeout_s=0.2)
    for k in range(100):
        # Commands keep arriving (every 5 ms) for the first 0.5 s.
        shaper.set_command(0.3, 0.0, k * 0.005)
        shaper.step(k * 0.005, 0.005)
    assert shaper.linear > 0.2
    for k in range(100, 400):
        shaper.step(k * 0.005, 0.005)
    assert shaper.linear == 0.0 and not shaper.moving


def test_cmd_vel_clamps_speed_and_refuses_nan(params):
    shaper = CmdVelShaper(params, max_linear_m_s=0.3)
    for k in range(1000):
        shaper.set_command(5.0, 0.0, k * 0.005)
        shaper.step(k * 0.005, 0.005)
    assert shaper.linear == pytest.approx(0.3)
    with pytest.raises(ValueError, match='linear'):
        shaper.set_command(float('nan'), 0.0, 0.0)


def test_payload_limiter_speed_accel_and_exact_arrival():
    lim = PayloadLimiter(0.048, max_speed_m_s=0.0127, max_accel_m_s2=0.05)
    lim.set_setpoint(0.048)
    targets = [lim.step(0.005) for _ in range(1200)]
    speeds = np.diff([0.0] + targets) / 0.005
    assert np.max(speeds) <= 0.0127 + 1e-12
    accels = np.abs(np.diff(speeds)) / 0.005
    arrive = next(i for i, t in enumerate(targets) if t >= 0.048)
    assert np.max(accels[:arrive - 1]) <= 0.05 + 1e-6
    # The arrival step snaps the last fraction of a step to rest (discretisation).
    assert np.max(accels) <= 0.06
    assert targets[-1] == 0.048
    # 48 mm at 12.7 mm/s takes at least 3.78 s.
    first = arrive * 0.005
    assert first >= 0.048 / 0.0127


def test_payload_setpoint_outside_stroke_is_refused():
    lim = PayloadLimiter(0.048, 0.01, 0.05)
    with pytest.raises(ValueError, match='outside the stroke'):
        lim.set_setpoint(0.05)
    with pytest.raises(ValueError, match='finite'):
        lim.set_setpoint(math.nan)


def _run_blend(blend, source, steps, dt=5e-3, acc=(1.0, 2.0)):
    """Step the blend over `source(t)` and return the outputs (steps, 4)."""
    return np.array([blend.step(source(k * dt), dt, acc) for k in range(steps)])


def _modes_of(out):
    common = 0.5 * (out[:, 0] + out[:, 1])
    diff = 0.5 * (out[:, 1] - out[:, 0])
    return common, diff


def test_blend_joins_a_distant_new_reference_within_the_acceleration_limits():
    dt = 5e-3
    blend = ReferenceBlend()
    # The old source: both wheels forward at 2 rad/s, turning at 0.5 rad/s.
    before = _run_blend(blend, lambda t: (2.0 * t - 0.5 * t, 2.0 * t + 0.5 * t, 1.5, 2.5), 200)
    assert before[-1] == pytest.approx((1.5 * 0.995, 2.5 * 0.995, 1.5, 2.5))
    blend.restart()
    # The new one: hold 30 deg back on both wheels.
    hold = math.radians(-30.0)
    after = _run_blend(blend, lambda t: (hold, hold, 0.0, 0.0), 2000)
    out = np.vstack([before, after])
    common, diff = _modes_of(out)
    # No step in angle or rate at the switch; the rates are the angles' derivative.
    for series, limit in ((common, 1.0), (diff, 2.0)):
        rate = np.diff(series) / dt
        acc = np.diff(rate) / dt
        assert np.max(np.abs(acc)) <= limit * (1.0 + 1e-9)
    np.testing.assert_allclose(np.diff(out[:, 0]) / dt, out[1:, 2], atol=2.0 * dt)
    # ... and it arrives, exactly, and stays.
    assert not blend.blending
    assert out[-1] == pytest.approx((hold, hold, 0.0, 0.0), abs=1e-12)


def test_blend_passes_the_reference_through_when_nothing_changed():
    blend = ReferenceBlend()
    blend.restart()
    step = [(0.0, 0.0, 0.0, 0.0)] * 10 + [(0.1, -0.1, 0.0, 0.0)] * 10

    out = _run_blend(blend, lambda t: step[int(round(t / 5e-3))], 20)
    # A step inside one source is the source's own: the blend adds no gap to it.
    np.testing.assert_allclose(out, np.array(step), atol=0.0)
    assert not blend.blending


def test_blend_restarts_from_a_moving_reference_keep_its_rate():
    dt = 5e-3
    blend = ReferenceBlend()
    _run_blend(blend, lambda t: (t, t, 1.0, 1.0), 100)
    blend.restart()
    first = blend.step((0.0, 0.0, 0.0, 0.0), dt, (1.0, 1.0))
    # Carried on one period at 1 rad/s, still at 1 rad/s.
    assert first == pytest.approx((0.5, 0.5, 1.0, 1.0))


def test_cmd_vel_taking_over_starts_at_the_present_speed(params):
    shaper = CmdVelShaper(params, max_linear_acc=0.5, timeout_s=1.0)
    rate = 0.1 / params.wheel_radius
    shaper.reset(1.0, 2.0, rate, rate)
    assert shaper.linear == pytest.approx(0.1) and shaper.angular == pytest.approx(0.0)
    left, right, lr, rr = shaper.step(0.0, 0.01)
    # No command yet: it brakes from 0.1 m/s, not from a standstill, its deceleration
    # growing at the jerk limit.
    jerk = shaper.jerk_per_s * 0.5
    assert lr == pytest.approx((0.1 - jerk * 0.01 * 0.01) / params.wheel_radius)
    assert left == pytest.approx(1.0 + lr * 0.01)
    common, diff = shaper.wheel_acc_limits()
    assert common == pytest.approx(0.5 / params.wheel_radius)


def test_cmd_vel_speed_is_jerk_limited_and_lands_on_the_command(params):
    shaper = CmdVelShaper(params, max_linear_m_s=0.3, max_linear_acc=0.05, timeout_s=100.0)
    dt = 0.005
    speeds = []
    for k in range(2600):
        shaper.set_command(0.2 if k * dt < 6.0 else -0.1, 0.0, k * dt)
        shaper.step(k * dt, dt)
        speeds.append(shaper.linear)
    speeds = np.array(speeds)
    acc = np.diff(speeds) / dt
    jerk = np.diff(acc) / dt
    assert np.max(np.abs(acc)) <= 0.05 + 1e-9
    # Within the limit but where the approach lands on the command (one period).
    assert np.sum(np.abs(jerk) > shaper.jerk_per_s * 0.05 + 1e-6) <= 4
    assert np.max(np.abs(jerk)) < 1.2 * shaper.jerk_per_s * 0.05
    assert np.max(speeds) == 0.2 and np.min(speeds) == -0.1 and speeds[-1] == -0.1
    # The jerk ramps cost about a sixth of a second over the bare acceleration limit.
    reached = np.argmax(speeds >= 0.2) * dt
    assert 4.0 < reached < 4.0 + 2.0 / shaper.jerk_per_s
