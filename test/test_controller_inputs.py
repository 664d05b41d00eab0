"""
Tests of the balance controller's ROS-free pieces.

Sample pairing, trajectory intake and bounds, input rate limits, loop timing and
the odometry tracker. No ROS here: work is counted (points read, messages
accepted), never timed.
"""

import math

import numpy as np
import pytest

from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.estimator import TiltEstimate
from twowheel_ros.control.input_rate import InputRateLimit
from twowheel_ros.control.loop_timing import LoopTiming
from twowheel_ros.control.sample_pairing import SamplePairing
from twowheel_ros.control.trajectory_intake import check_bounds
from twowheel_ros.control.trajectory_intake import convert_all
from twowheel_ros.control.trajectory_intake import TrajectoryConversion
from twowheel_ros.control.trajectory_intake import TrajectoryIntake
from twowheel_ros.control.trajectory_intake import TrajectoryLimits
from twowheel_ros.model.odometry_tracker import OdometryTracker
from twowheel_ros.model.vehicle import default_vehicle_params

JOINTS = ['left_wheel_joint', 'right_wheel_joint']
TILT = TiltEstimate(0.01, 0.0, 1e-6, 1e-6, True)


class ListSource:
    """A point source over lists; counts the points read."""

    def __init__(self, times, positions, velocities=None, names=JOINTS, stamp_ns=0,
                 count=None):
        self.stamp_ns = stamp_ns
        self.joint_names = list(names)
        self.point_count = len(times) if count is None else count
        self._points = iter(zip(times, positions, velocities or [()] * len(times)))
        self.read = 0

    def next_point(self):
        self.read += 1
        return next(self._points)


def _ramp(n, step_rad=0.001):
    return ListSource([0.01 * k for k in range(n)],
                      [(step_rad * k, -step_rad * k) for k in range(n)])


# -- sample pairing -------------------------------------------------------------------

def test_pairing_steps_once_per_matching_sample_and_answers_a_resend():
    pairing = SamplePairing()
    pairing.put_wheels((0.1, 0.2), 5_000_000)
    assert pairing.decide().action == 'wait'
    pairing.put_tilt(TILT, (0.0, 0.0, 9.81), 5_000_000)
    decision = pairing.decide()
    assert (decision.action, decision.stamp_ns) == ('step', 5_000_000)
    pairing.computed(5_000_000)
    # The sim re-offers the same sample: the same command again, no new step.
    pairing.put_wheels((0.1, 0.2), 5_000_000)
    pairing.put_tilt(TILT, (0.0, 0.0, 9.81), 5_000_000)
    assert pairing.decide().action == 'resend' and pairing.resends == 1
    # An older sample arriving late is ignored.
    pairing.put_wheels((0.1, 0.2), 0)
    pairing.put_tilt(TILT, None, 0)
    assert pairing.decide().action == 'wait'


def test_pairing_tells_a_restarted_sensor_side_from_a_stray_sample():
    pairing = SamplePairing()
    for stamp_ns in (10_000, 15_000):
        pairing.put_wheels((0.0, 0.0), stamp_ns)
        pairing.put_tilt(TILT, None, stamp_ns)
        assert pairing.decide().action == 'step'
        pairing.computed(stamp_ns)
    # Its clock began again: samples from 0 on, older than the last one computed.
    actions = []
    for stamp_ns in (0, 5, 10):
        pairing.put_wheels((0.0, 0.0), stamp_ns)
        pairing.put_tilt(TILT, None, stamp_ns)
        actions.append(pairing.decide().action)
    assert actions == ['wait', 'wait', 'restart'] and pairing.restarts == 1
    pairing.computed(10)
    pairing.put_wheels((0.0, 0.0), 15)
    pairing.put_tilt(TILT, None, 15)
    assert pairing.decide().action == 'step'


def test_pairing_keeps_the_lone_half_of_a_lost_sample_for_the_estimator():
    pairing = SamplePairing(keep_lone=True)
    pairing.put_wheels((0.0, 0.0), 10)
    pairing.put_tilt(TILT, (0.1, 0.0, 9.8), 10)
    assert pairing.decide().action == 'step'
    pairing.computed(10)
    pairing.put_wheels((0.1, 0.1), 15)          # its imu/data is lost
    pairing.put_tilt(TILT, (0.2, 0.0, 9.8), 20)  # its joint_states is lost
    pairing.decide()
    pairing.put_wheels((0.3, 0.3), 25)
    pairing.put_tilt(TILT, (0.3, 0.0, 9.8), 25)
    assert pairing.decide().stamp_ns == 25
    assert pairing.lone_halves(10, 25) == {15: {'wheels': (0.1, 0.1)},
                                           20: {'accel': (0.2, 0.0, 9.8)}}
    assert pairing.lone_halves(10, 25) == {}
    # Without keep_lone (stepping on the timer) nothing is kept.
    timer = SamplePairing()
    timer.put_wheels((0.0, 0.0), 5)
    timer.put_wheels((0.0, 0.0), 10)
    assert timer.lone_halves(0, 20) == {}


def test_pairing_keeps_the_newer_half_of_a_mismatch():
    pairing = SamplePairing()
    pairing.put_wheels((0.0, 0.0), 10)
    pairing.put_tilt(TILT, None, 5)
    assert pairing.decide().action == 'wait' and pairing.mismatches == 1
    pairing.put_tilt(TILT, None, 10)  # the partner of the newer wheels
    assert pairing.decide().stamp_ns == 10


def test_a_sample_is_handed_to_the_loop_once():
    pairing = SamplePairing()
    pairing.put_wheels((0.1, 0.2), 1_000_000_000)
    pairing.put_tilt(TILT, (0.5, 0.0, 9.8), 1_000_000_000)
    pairing.put_payload(0.01, 1_000_000_000)
    first = pairing.measurement(use_imu_tilt=False)
    assert first.wheel_rel_rad == (0.1, 0.2) and first.accel_mps2 == (0.5, 0.0, 9.8)
    assert first.tilt is None and first.wheel_stamp_s == 1.0 and first.payload_q_m == 0.01
    again = pairing.measurement(use_imu_tilt=True)
    # Nothing new: the estimator predicts instead of fusing the same sample twice.
    assert again.wheel_rel_rad is None and again.accel_mps2 is None
    assert again.tilt is TILT
    pairing.put_tilt(TILT, None, 2_000_000_000)
    no_force = pairing.measurement(use_imu_tilt=False)
    assert no_force.tilt is TILT and no_force.wheel_rel_rad is None


# -- trajectory conversion and intake --------------------------------------------------

def test_conversion_reads_at_most_the_budget_per_call():
    source = _ramp(1000)
    conversion = TrajectoryConversion(source, max_points=5000)
    calls = 0
    while not conversion.finished:
        assert conversion.advance(128) <= 128
        calls += 1
    assert calls == math.ceil(1000 / 128) and source.read == 1000
    result = conversion.result()
    assert result.positions_rad.shape == (1000, 2) and result.rates_rad_s is None
    assert result.positions_rad[999, 1] == pytest.approx(-0.999)


def test_a_100000_point_trajectory_is_refused_before_a_point_is_read():
    source = _ramp(10, 0.0)
    source.point_count = 100_000
    with pytest.raises(ValueError, match='100000 points, more than trajectory_max_points '
                                         '50000: refused unread'):
        TrajectoryConversion(source, max_points=50_000)
    assert source.read == 0


@pytest.mark.parametrize('source, reason', [
    (ListSource([0.0], [(0.0,)], names=['left_wheel_joint']), 'right_wheel_joint'),
    (ListSource([], []), 'no points'),
    (ListSource([0.0], [(0.0,)]), 'point 0 has 1 positions for 2 joints'),
    (ListSource([1.0, 0.5], [(0.0, 0.0)] * 2), 'before the previous'),
    (ListSource([0.0, 1.0], [(0.0, 0.0)] * 2, [(0.0, 0.0), ()]), 'velocities'),
    (ListSource([0.0], [(math.nan, 0.0)]), 'not finite'),
    (ListSource([0.0], [(0.0, 0.0)], names=['j'] * 65), 'more than 64'),
])
def test_malformed_trajectories_are_refused_with_the_reason(source, reason):
    with pytest.raises(ValueError, match=reason):
        convert_all(source)


def test_joint_order_and_extra_joints_are_mapped():
    names = ['payload_joint', 'right_wheel_joint', 'left_wheel_joint']
    out = convert_all(ListSource([0.0, 1.0], [(9.0, 2.0, 1.0), (9.0, 4.0, 3.0)],
                                 [(0.0, 0.2, 0.1), (0.0, 0.4, 0.3)], names=names))
    assert out.positions_rad.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert out.rates_rad_s.tolist() == [[0.1, 0.2], [0.3, 0.4]]


def test_intake_recognises_a_resend_and_counts_refusals_and_superseded():
    intake = TrajectoryIntake()
    intake.offer(_ramp(3), 'a', received_s=0.0)
    converted = intake.advance(max_points=100)
    assert converted.fingerprint == 'a'
    intake.in_force('a', end_s=2.0)
    intake.offer(_ramp(3), 'a', received_s=1.0)
    assert intake.advance(max_points=100) is None and intake.duplicates == 1
    # After its end the same trajectory is a restart.
    intake.offer(_ramp(3), 'a', received_s=3.0)
    assert intake.advance(max_points=100) is not None
    # A newer offer replaces one half read.
    intake.offer(_ramp(500), 'b', received_s=4.0)
    assert intake.advance(max_points=1000, budget=100) is None and intake.busy
    intake.offer(_ramp(4), 'c', received_s=4.1)
    assert intake.superseded == 1
    assert intake.advance(max_points=1000, budget=100).fingerprint == 'c'
    intake.offer(_ramp(2000), 'd', received_s=5.0)
    with pytest.raises(ValueError, match='more than trajectory_max_points'):
        intake.advance(max_points=1000)
    assert intake.refused == 1 and 'trajectory_max_points' in intake.last_refusal
    assert not intake.busy


LIMITS = TrajectoryLimits(max_points=100, max_duration_s=60.0, max_position_rad=1e3,
                          max_rate_rad_s=50.0, max_jump_rad=2.0)


@pytest.mark.parametrize('times, pos, rates, reason', [
    ([0.0, 1.0], [[0.0, 0.0], [1e30, 0.0]], None,
     r'point 1 has a position of \[1e\+30, 0.0\] rad, beyond trajectory_max_position_rad'),
    ([0.0, 1.0], [[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, -1e9]],
     'beyond trajectory_max_rate_rad_s 50'),
    ([0.0, 1e5], [[0.0, 0.0], [0.0, 0.0]], None, 'longer than trajectory_max_duration_s'),
    (np.arange(101.0) * 0.1, np.zeros((101, 2)), None, '101 points'),
    ([0.0, 1.0], [[3.0, 3.0], [3.0, 3.0]], None, '3 rad from the reference in force'),
])
def test_bounds_name_what_is_broken(times, pos, rates, reason):
    with pytest.raises(ValueError, match=reason):
        check_bounds(times, pos, rates, LIMITS, (0.0, 0.0))
    check_bounds([0.0, 1.0], [[0.5, 0.5], [1.0, 1.0]], None, LIMITS, (0.0, 0.0))


def test_the_loop_refuses_absurd_positions_and_keeps_its_trajectory():
    loop = BalanceLoop(default_vehicle_params())
    loop.set_trajectory([0.0, 1.0], [[0.0, 0.0], [0.1, 0.1]])
    with pytest.raises(ValueError, match='trajectory_max_position_rad'):
        loop.set_trajectory([0.0, 1.0], [[0.0, 0.0], [1e30, 1e30]])
    assert loop.trajectory.sample(1.0)[0] == pytest.approx(0.1)
    loop.set_param('trajectory_max_jump_rad', 0.5)
    with pytest.raises(ValueError, match='from the reference in force'):
        loop.set_trajectory([0.0, 1.0], [[1.0, 1.0], [1.0, 1.0]])


# -- rate limits and timing --------------------------------------------------------------

def test_a_10khz_flood_is_cut_to_the_rate_with_counted_drops():
    limit = InputRateLimit(rate_hz=200.0, burst=10)
    passed = sum(limit.allow(k * 1e-4) for k in range(20_000))  # 2 s at 10 kHz
    assert passed == limit.accepted
    assert limit.dropped == 20_000 - passed
    assert 400 <= passed <= 400 + 10 + 1


def test_rate_limit_passes_a_normal_stream_and_survives_time_going_back():
    limit = InputRateLimit(rate_hz=200.0, burst=10)
    assert all(limit.allow(k * 0.02) for k in range(500))  # 50 Hz
    # The clock restarted: no tokens granted for the step back, what was left passes.
    assert sum(limit.allow(0.0) for _ in range(20)) == 9
    assert limit.allow(0.005)
    with pytest.raises(ValueError, match='positive'):
        limit.configure(0.0, 1)


def test_deadline_misses_are_counted():
    timing = LoopTiming(period_s=0.005, tolerance=0.5)
    t = 0.0
    for k in range(100):
        late = 0.02 if k in (10, 50) else 0.0
        t += 0.005 + late
        compute = 0.006 if k == 70 else 0.001
        timing.step(t, t + compute)
    report = timing.report()
    assert (report['steps'], report['deadline_misses']) == (100, 3)
    assert report['window_deadline_misses'] == 3
    assert report['period_max_ms'] == pytest.approx(25.0)
    assert report['compute_max_ms'] == pytest.approx(6.0)
    assert timing.report()['window_deadline_misses'] == 0
    paced = LoopTiming(period_s=0.005, paced_by_samples=True)
    paced.step(0.0, 0.001)
    paced.step(1.0, 1.001)  # the sim took its time: not the loop's miss
    assert paced.misses == 0


def test_odometry_tracker_speed_and_yaw_rate():
    params = default_vehicle_params()
    odo = OdometryTracker(params)
    odo.update(0.0, 0.0, 0.0, 0.0)
    odo.update(1.0, 1.0, 1.0, 0.0)
    assert odo.v_m_s == pytest.approx(params.wheel_radius)
    assert odo.pose[0] == pytest.approx(params.wheel_radius) and odo.yaw_rate_rad_s == 0.0
    odo.update(2.0, 0.0, 2.0, 0.0)
    assert odo.yaw_rate_rad_s < 0.0 or odo.yaw_rate_rad_s > 0.0
