"""
PublishSchedule: a stream at its own rate out of samples at another, jitter or not.

And every decoupled stream of the graph has its rate parameter, in Hz, with a range.
"""

import random

import pytest

from twowheel_ros.ros.balance_controller_node import NODE_PARAMS
from twowheel_ros.ros.device_io.imu_io import IMU_IO_PARAMS
from twowheel_ros.ros.infra.publish_rate import PublishSchedule
from twowheel_ros.ros.md25_driver_node import MD25_NODE_PARAMS


def _count(rate_hz, sample_hz, seconds, jitter_s=0.0, seed=0):
    rng = random.Random(seed)
    schedule = PublishSchedule()
    times = []
    for k in range(int(seconds * sample_hz)):
        t_s = k / sample_hz + rng.uniform(-jitter_s, jitter_s)
        if schedule.due(t_s, rate_hz):
            times.append(t_s)
    return times


@pytest.mark.parametrize('rate_hz, sample_hz, expected', [
    (50.0, 200.0, 500), (200.0, 200.0, 2000), (400.0, 200.0, 2000), (30.0, 200.0, 300),
    (1.0, 200.0, 10)])
@pytest.mark.parametrize('jitter_s', [0.0, 0.001])
def test_rate_holds_from_jittered_samples(rate_hz, sample_hz, expected, jitter_s):
    times = _count(rate_hz, sample_hz, 10.0, jitter_s)
    assert abs(len(times) - expected) <= 1


def test_every_fourth_sample_at_a_quarter_rate():
    times = _count(50.0, 200.0, 1.0)
    assert [round(t * 200.0) for t in times[:5]] == [0, 4, 8, 12, 16]


def test_a_pause_restarts_the_grid_instead_of_a_burst():
    schedule = PublishSchedule()
    assert schedule.due(0.0, 50.0)
    assert not schedule.due(0.005, 50.0)
    # 3 s without samples: the next one goes out, the one after waits a full interval.
    assert schedule.due(3.0, 50.0)
    assert not schedule.due(3.005, 50.0)
    assert schedule.due(3.02, 50.0)


def test_a_rate_change_applies_at_once():
    schedule = PublishSchedule()
    sent = [schedule.due(k * 0.005, 200.0) for k in range(8)]
    sent += [schedule.due(k * 0.005, 50.0) for k in range(8, 40)]
    assert all(sent[:8]) and sum(sent[8:]) in (8, 9)


@pytest.mark.parametrize('specs, name', [
    (MD25_NODE_PARAMS, 'joint_states_rate'), (IMU_IO_PARAMS, 'imu_raw_rate'),
    (NODE_PARAMS, 'odom_rate'), (NODE_PARAMS, 'state_rate')])
def test_stream_rates_are_parameters_in_hz(specs, name):
    spec = next(s for s in specs if s.name == name)
    assert spec.unit == 'Hz' and 0.0 < spec.low < spec.high
    with pytest.raises(ValueError):
        spec.validate(0.0)
