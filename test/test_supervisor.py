"""Tests of the safety supervisor: each trigger trips, the trip latches until reset."""

import math

import pytest

from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import Measurement
from twowheel_ros.control.estimator import TiltEstimate
from twowheel_ros.control.supervisor import Supervisor
from twowheel_ros.control.supervisor import SupervisorConfig
from twowheel_ros.model.vehicle import default_vehicle_params


def _est(theta=0.0, var=1e-6, sigma=0.0, ok=True, rate=0.0):
    return TiltEstimate(theta_rad=theta, rate_rad_s=rate, theta_var=var, rate_var=1e-6, ok=ok,
                        innovation_sigma=sigma)


FRESH = {'encoders': 1.0, 'accelerometer': 1.0}


def test_healthy_sample_passes():
    sup = Supervisor()
    assert sup.check(1.0, _est(), FRESH, {'volts': (1.0, 2.0)})
    assert not sup.tripped


@pytest.mark.parametrize('kwargs, reason', [
    ({'estimate': _est(theta=math.radians(20.0))}, 'tilt'),
    ({'estimate': _est(theta=math.radians(-20.0))}, 'tilt'),
    ({'stamps': {'encoders': 1.0, 'accelerometer': 0.5}}, 'stale'),
    ({'stamps': {'encoders': None}}, 'stale'),
    ({'values': {'accel': (0.0, float('nan'))}}, 'non-finite'),
    ({'values': {'volts': float('inf')}}, 'non-finite'),
    ({'estimate': _est(rate=float('nan'))}, 'non-finite'),
    ({'estimate': _est(var=1.0)}, 'variance'),
    ({'estimate': _est(ok=False)}, 'not ok'),
])
def test_each_trigger_trips_and_latches(kwargs, reason):
    sup = Supervisor()
    args = {'estimate': _est(), 'stamps': FRESH, 'values': {}}
    args.update(kwargs)
    assert not sup.check(1.0, **args)
    assert sup.tripped and reason in sup.reason
    # Latched: a healthy sample does not clear it.
    assert not sup.check(1.01, _est(), {'encoders': 1.01, 'accelerometer': 1.01})
    sup.reset()
    assert sup.check(1.02, _est(), {'encoders': 1.02, 'accelerometer': 1.02})


def test_a_trip_is_reported_once_and_again_after_a_reset():
    sup = Supervisor()
    assert sup.new_trip() is None
    sup.check(1.0, _est(theta=math.radians(20.0)), FRESH)
    assert 'tilt' in sup.new_trip()
    sup.check(1.1, _est(theta=math.radians(20.0)), FRESH)
    assert sup.new_trip() is None
    sup.reset()
    sup.trip(2.0, 'stale sensor data')
    assert sup.new_trip() == 'stale sensor data'
    assert sup.new_trip() is None


def test_innovation_trips_only_when_persistent():
    sup = Supervisor(SupervisorConfig(innovation_trip_samples=5))
    for i in range(4):
        assert sup.check(i * 0.005, _est(sigma=20.0))
    assert sup.check(0.02, _est(sigma=0.5))
    for i in range(4):
        assert sup.check(0.03 + i * 0.005, _est(sigma=20.0))
    assert not sup.check(0.06, _est(sigma=-20.0))
    assert 'innovation' in sup.reason


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match='max_tilt_rad'):
        Supervisor(SupervisorConfig(max_tilt_rad=2.0))
    with pytest.raises(ValueError, match='sensor_timeout_s'):
        Supervisor(SupervisorConfig(sensor_timeout_s=0.0))


def _upright_measurement(t, g=9.81, **kw):
    base = {'wheel_rel_rad': (0.0, 0.0), 'accel_mps2': (0.0, 0.0, g), 'payload_q_m': 0.0}
    base.update(kw)
    return Measurement(**base)


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_loop_stops_motors_on_stale_encoders_and_stays_stopped(params):
    loop = BalanceLoop(params)
    loop.enable(True)
    t = 0.0
    for _ in range(10):
        out = loop.step(t, _upright_measurement(t))
        t += 0.005
    assert not out.status['tripped']
    # Encoders stop arriving: after the timeout the loop trips.
    for _ in range(30):
        out = loop.step(t, _upright_measurement(t, wheel_rel_rad=None))
        t += 0.005
    assert out.status['tripped'] and 'encoders' in out.status['trip_reason']
    assert (out.volts_l, out.volts_r) == (0.0, 0.0)
    out = loop.step(t, _upright_measurement(t))
    assert out.status['tripped'] and (out.volts_l, out.volts_r) == (0.0, 0.0)
    loop.enable(True)
    out = loop.step(t + 0.005, _upright_measurement(t + 0.005))
    assert not out.status['tripped']


def test_loop_trips_on_nan_measurement(params):
    loop = BalanceLoop(params)
    loop.enable(True)
    loop.step(0.0, _upright_measurement(0.0))
    out = loop.step(0.005, _upright_measurement(0.005, payload_q_m=float('nan')))
    assert out.status['tripped'] and 'non-finite' in out.status['trip_reason']
    assert (out.volts_l, out.volts_r) == (0.0, 0.0)


def test_loop_trips_on_large_tilt(params):
    loop = BalanceLoop(params)
    loop.enable(True)
    th = math.radians(25.0)
    out = None
    for k in range(5):
        out = loop.step(k * 0.005, _upright_measurement(
            k * 0.005, accel_mps2=(-9.81 * math.sin(th), 0.0, 9.81 * math.cos(th))))
    assert out.status['tripped'] and 'tilt' in out.status['trip_reason']
    assert (out.volts_l, out.volts_r) == (0.0, 0.0)


def test_the_default_variance_limit_is_what_the_filter_reaches_after_the_hold_gap():
    from twowheel_ros.control import supervisor
    from twowheel_ros.control.control_loop import default_params
    from twowheel_ros.control.estimator import TiltEstimator
    vehicle = default_vehicle_params()
    limit = default_params(vehicle)['max_tilt_var_rad2']
    assert limit == supervisor.tilt_var_after_accel_gap(vehicle, 0.005)
    # A filter that loses the accelerometer stays under the limit for a 200 ms gap
    # and passes it before 1.5 times the hold time, at either end of the stroke.
    for q_m in (0.0, vehicle.actuator_stroke):
        est = TiltEstimator(vehicle, 0.005)
        est.reset(0.0, (0.0, 0.0))
        for _ in range(400):
            est.update((0.0, vehicle.gravity), (0.0, 0.0), (0.0, 0.0), q_m)
        vars_by_ms = {}
        for k in range(1, 91):
            vars_by_ms[5 * k] = est.update(None, (0.0, 0.0), (0.0, 0.0), q_m).theta_var
        assert vars_by_ms[200] < limit < vars_by_ms[450]
