"""Tests of the tilt estimator against the simulator's ground truth and the naive tilt."""

import copy
import math

import numpy as np
import pytest

from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import measurement_from_counts
from twowheel_ros.control.estimator import EstimatorConfig
from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

PERIOD = 5e-3


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_naive_tilt_signs():
    g = 9.81
    assert naive_tilt(0.0, g) == 0.0
    th = math.radians(3.0)
    # Leaning forward at rest: f = R^T (-g_vec) has f_x = -g sin(theta).
    assert naive_tilt(-g * math.sin(th), g * math.cos(th)) == pytest.approx(th)


def _record(params, duration_s, drive_common=False, seed=5):
    """Balance on the realistic simulator; return the per-sample log for replays."""
    sim = Simulator(params, SimConfig(seed=seed, plant=PlantConfig()))
    loop = BalanceLoop(params)
    if drive_common:
        # Rock forward and back: the cart acceleration that fools atan2.
        t = np.arange(0.0, duration_s + 0.01, 0.01)
        amp = 0.5
        w = 2.0 * math.pi * 0.5
        pos = amp * np.sin(w * t)
        rate = amp * w * np.cos(w * t)
        loop.set_trajectory(t, np.c_[pos, pos], np.c_[rate, rate], start_time_s=0.0)
    loop.enable(True)
    vb = sim.battery_v
    rows = []
    for k in range(int(round(duration_s / PERIOD))):
        t = k * PERIOD
        truth = sim.true_state()
        counts = sim.accel_counts()
        meas = measurement_from_counts(sim.encoder_counts(), counts, truth.q[3], params)
        applied = loop._applied_volts(meas)
        out = loop.step(t, meas)
        rows.append({'t': t, 'theta': truth.q[2], 'est': out.status['tilt_rad'],
                     'var': out.status['tilt_var'], 'accel': meas.accel_mps2,
                     'wheel': meas.wheel_rel_rad, 'volts': applied, 'q': truth.q[3],
                     'fell': truth.on_roller or out.status['tripped']})
        sim.set_motor_speeds(volts_to_speed(out.volts_l, vb), volts_to_speed(out.volts_r, vb))
        sim.advance(PERIOD)
    return rows


@pytest.fixture(scope='module')
def rocking(params):
    return _record(params, 6.0, drive_common=True)


def _rms_deg(values):
    return math.degrees(math.sqrt(np.mean(np.square(values))))


def test_estimator_beats_naive_tilt_under_cart_acceleration(rocking):
    assert not any(r['fell'] for r in rocking)
    after = [r for r in rocking if r['t'] > 1.0]
    est_err = [r['est'] - r['theta'] for r in after]
    naive_err = [naive_tilt(r['accel'][0], r['accel'][2]) - r['theta'] for r in after]
    est_rms = _rms_deg(est_err)
    naive_rms = _rms_deg(naive_err)
    # Target 0.3 deg rms (measured ~0.1); naive atan2 is several times worse here.
    assert est_rms < 0.5
    assert est_rms < naive_rms / 3.0, (est_rms, naive_rms)


def _replay(params, rows, config=None, mutate=None):
    est = TiltEstimator(params, PERIOD, config)
    first = rows[0]
    est.reset(naive_tilt(first['accel'][0], first['accel'][2]), first['wheel'])
    out = []
    for i, r in enumerate(rows):
        accel = (r['accel'][0], r['accel'][2])
        wheel = r['wheel']
        if mutate is not None:
            accel, wheel = mutate(i, accel, wheel)
        out.append(est.update(accel, wheel, r['volts'], r['q']))
    return out


def test_replay_reproduces_the_loop_estimate(params, rocking):
    out = _replay(params, rocking)
    assert out[-1].theta_rad == pytest.approx(rocking[-1]['est'], abs=1e-9)


def test_dropped_accelerometer_samples(params, rocking):
    def drop_every_third(i, accel, wheel):
        return (None if i % 3 == 0 else accel), wheel
    out = _replay(params, rocking, mutate=drop_every_third)
    err = [o.theta_rad - r['theta'] for o, r in zip(out, rocking) if r['t'] > 1.0]
    assert _rms_deg(err) < 0.5


def test_variance_grows_while_accelerometer_is_missing(params, rocking):
    def gap(i, accel, wheel):
        return (None if 400 <= i < 440 else accel), wheel
    out = _replay(params, rocking, mutate=gap)
    assert out[439].theta_var > 1.5 * out[399].theta_var
    assert not out[420].accel_used
    # Recovers after the gap.
    assert out[600].theta_var < out[439].theta_var


def test_saturated_sample_is_ignored(params, rocking):
    def spike(i, accel, wheel):
        return ((40.0, accel[1]) if i == 500 else accel), wheel
    clean = _replay(params, rocking)
    hit = _replay(params, rocking, mutate=spike)
    assert not hit[500].accel_used
    assert abs(hit[500].theta_rad - clean[500].theta_rad) < math.radians(0.2)


def test_one_count_encoder_step_moves_tilt_little(params, rocking):
    count = 2.0 * math.pi / 360.0

    def step(i, accel, wheel):
        if i >= 500:
            wheel = (wheel[0] + count, wheel[1] + count)
        return accel, wheel
    clean = _replay(params, rocking)
    hit = _replay(params, rocking, mutate=step)
    worst = max(abs(h.theta_rad - c.theta_rad) for h, c in zip(hit[500:560], clean[500:560]))
    assert worst < math.radians(0.5)


def test_dropped_encoder_sample_is_survived(params, rocking):
    def drop(i, accel, wheel):
        return accel, (None if i % 10 == 0 else wheel)
    out = _replay(params, rocking, mutate=drop)
    err = [o.theta_rad - r['theta'] for o, r in zip(out, rocking) if r['t'] > 1.0]
    assert _rms_deg(err) < 0.5
    assert all(o.ok for o in out)


def test_bad_config_is_refused(params):
    with pytest.raises(ValueError, match='offset_walk_v'):
        TiltEstimator(params, PERIOD, EstimatorConfig(offset_walk_v=-1.0))
    with pytest.raises(ValueError, match='period_s'):
        TiltEstimator(params, 0.0)


def test_input_noise_widens_the_filter_and_is_checked(params):
    quiet = TiltEstimator(params, 0.005, EstimatorConfig(wheel_accel_noise=0.01,
                                                         offset_walk_v=0.01))
    unsure = TiltEstimator(params, 0.005, EstimatorConfig(wheel_accel_noise=0.01,
                                                          offset_walk_v=0.01,
                                                          input_noise_v=0.5))
    for est in (quiet, unsure):
        est.reset(0.0, (0.0, 0.0))
        for _ in range(400):
            last = est.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)
        est.last = last
    assert unsure.last.theta_var > 2.0 * quiet.last.theta_var
    with pytest.raises(ValueError, match='input_noise_v'):
        TiltEstimator(params, 0.005, EstimatorConfig(input_noise_v=-0.1))


@pytest.mark.parametrize('period_s', [0.005, 0.01])
def test_md25_model_is_unsure_of_its_volts_only_while_they_move(params, period_s):
    cfg = {'input_model': 'md25_ticks', 'wheel_accel_noise': 0.01, 'offset_walk_v': 0.01,
           'friction_feedforward': False}
    steady = TiltEstimator(params, period_s, EstimatorConfig(**cfg))
    stepped = TiltEstimator(params, period_s, EstimatorConfig(**cfg))
    for est in (steady, stepped):
        est.reset(0.0, (0.0, 0.0))
    for _ in range(200):
        steady.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)
        stepped.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)

    def wheel_rate_var_ratio():
        # The common filter's wheel rate variance, the state the volts drive first.
        return stepped._kc.p[2, 2] / steady._kc.p[2, 2]

    assert wheel_rate_var_ratio() == pytest.approx(1.0)
    ratios = []
    for _ in range(40):
        steady.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)
        stepped.update((0.0, 9.81), (0.0, 0.0), (0.5, 0.5), 0.0)
        ratios.append(wheel_rate_var_ratio())
    # While the tick phases disagree on how much of the step arrived, the filter is
    # less sure; once every phase applies it, the spread is gone and so is the doubt.
    assert max(ratios[:3]) > 1.5
    assert ratios[-1] == pytest.approx(1.0, abs=0.05)


def _replay_estimator(params, rows, config):
    est = TiltEstimator(params, PERIOD, config)
    first = rows[0]
    est.reset(naive_tilt(first['accel'][0], first['accel'][2]), first['wheel'])
    for r in rows:
        est.update((r['accel'][0], r['accel'][2]), r['wheel'], r['volts'], r['q'])
    return est


@pytest.mark.parametrize('corrects', [True, False])
def test_accel_update_without_rate_offset_gain_leaves_them_to_the_model(params, rocking,
                                                                        corrects):
    est = _replay_estimator(params, rocking[:300],
                            EstimatorConfig(accel_corrects_rate_offset=corrects))
    row = rocking[300]
    without = copy.deepcopy(est)
    without.update(None, row['wheel'], row['volts'], row['q'])
    # A sample 0.2 m/s^2 off what the filter predicts: an unexplained body acceleration.
    est.update((row['accel'][0] + 0.2, row['accel'][2]), row['wheel'], row['volts'], row['q'])
    moved = np.abs(est._kc.x - without._kc.x)
    assert moved[1] > 1e-5
    if corrects:
        assert moved[3] > 1e-4 and moved[4] > 1e-3
    else:
        assert moved[3] == 0.0 and moved[4] == 0.0
    p = est._kc.p
    assert np.allclose(p, p.T) and np.linalg.eigvalsh(p).min() > 0.0


def test_the_spread_scale_sizes_the_doubt_and_is_checked(params):
    cfg = {'input_model': 'md25_ticks', 'wheel_accel_noise': 0.01, 'offset_walk_v': 0.01,
           'friction_feedforward': False}
    filters = [TiltEstimator(params, 0.005, EstimatorConfig(input_spread_scale=scale, **cfg))
               for scale in (0.0, 1.0, 2.0)]
    for est in filters:
        est.reset(0.0, (0.0, 0.0))
        for _ in range(200):
            est.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)
        for _ in range(3):
            est.update((0.0, 9.81), (0.0, 0.0), (0.5, 0.5), 0.0)
    # While the phases disagree on the step: no doubt at 0, more at twice the rms.
    none, own, twice = (est._kc.p[2, 2] for est in filters)
    steady = TiltEstimator(params, 0.005, EstimatorConfig(**cfg))
    steady.reset(0.0, (0.0, 0.0))
    for _ in range(203):
        steady.update((0.0, 9.81), (0.0, 0.0), (0.0, 0.0), 0.0)
    assert none == pytest.approx(steady._kc.p[2, 2])
    assert own > 1.5 * none and twice > own
    with pytest.raises(ValueError, match='input_spread_scale'):
        TiltEstimator(params, 0.005, EstimatorConfig(input_spread_scale=-1.0))
