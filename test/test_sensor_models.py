"""
Tests of the sensor and output-stage models and of the seeded simulator around them.

Encoders (relative angle, 360 counts/rev), the SCA3000 (specific force, low-pass,
noise, 13-bit quantisation, saturation), the MD25 stage as the simulator uses it
(ramp time, byte quantisation, battery), and bit-for-bit repeatability.
"""

import math

import numpy as np
import pytest

from twowheel_ros.control.control_loop import measurement_from_counts
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.devices.sca3000.variants import VARIANTS
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.sensor_models import AccelerometerModel
from twowheel_ros.sim.sensor_models import EncoderModel
from twowheel_ros.sim.sensor_models import specific_force_xz
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

G = 9.81


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_encoder_counts_of_the_relative_angle():
    enc = EncoderModel(360)
    assert enc.counts(2 * math.pi) == 360
    assert enc.counts(2 * math.pi * 10.5) == 3780
    assert enc.counts(math.radians(0.99)) == 0
    assert enc.counts(math.radians(1.01)) == 1
    assert enc.counts(-1e-6) == -1  # an edge passed backwards
    assert isinstance(enc.counts(1.0), int)
    ideal = EncoderModel(360, quantise=False)
    assert ideal.counts(math.radians(1.5)) == pytest.approx(1.5)
    assert enc.angle_rad(360) == pytest.approx(2 * math.pi)
    with pytest.raises(ValueError, match='counts_per_rev'):
        EncoderModel(0)


def test_specific_force_at_rest_reads_gravity_tilted():
    # At rest at tilt theta: f = g (-sin theta, cos theta) in (x, z), whatever the height.
    for th in np.linspace(-1.2, 1.2, 13):
        fx, fz = specific_force_xz(0.0, th, 0.0, 0.0, 0.1, G)
        assert fx == pytest.approx(-G * math.sin(th), abs=1e-12)
        assert fz == pytest.approx(G * math.cos(th), abs=1e-12)


def test_specific_force_under_known_cart_acceleration():
    # Body held at tilt th while the axle accelerates at a: the sensor feels
    # a cos th - g sin th along x and a sin th + g cos th along z.
    a, th = 2.5, 0.2
    fx, fz = specific_force_xz(a, th, 0.0, 0.0, 0.1, G)
    assert fx == pytest.approx(a * math.cos(th) - G * math.sin(th), rel=1e-12)
    assert fz == pytest.approx(a * math.sin(th) + G * math.cos(th), rel=1e-12)
    # Upright, spinning at w with no angular acceleration: centripetal r w^2 toward the
    # axle reduces f_z by exactly that.
    fx, fz = specific_force_xz(0.0, 0.0, 3.0, 0.0, 0.1, G)
    assert (fx, fz) == pytest.approx((0.0, G - 0.1 * 9.0))
    # Upright, angular acceleration alpha: tangential r alpha along x.
    fx, fz = specific_force_xz(0.0, 0.0, 0.0, 4.0, 0.1, G)
    assert (fx, fz) == pytest.approx((0.4, G))


def test_plant_specific_force_follows_its_own_motion(params):
    # Drive the ideal plant hard and check its accelerometer input against the formula
    # fed with accelerations differenced from its true velocities.
    sim = Simulator(params, SimConfig(ideal=True, plant=PlantConfig(motor_coulomb=False)))
    dt = sim.dt_s
    rw = params.wheel_radius
    worst = 0.0
    for k in range(600):
        v = 8.0 * math.sin(0.02 * k)
        sim.set_motor_volts(v, v)
        before = sim.true_state()
        sim.step()
        after = sim.true_state()
        sdd = rw * 0.5 * ((after.qd[0] - before.qd[0]) + (after.qd[1] - before.qd[1])) / dt
        thdd = (after.qd[2] - before.qd[2]) / dt
        fx, fz = specific_force_xz(sdd, after.q[2], after.qd[2], thdd, 0.1, params.gravity)
        got = sim.plant.specific_force_body(0.1)
        assert got[0] == pytest.approx(fx, abs=1e-9)
        assert got[2] == pytest.approx(fz, abs=1e-9)
        # What the simulator's accelerometer is fed at its height (0.1 m here).
        assert sim.plant.sensor_force == pytest.approx(got, abs=1e-12)
        worst = max(worst, abs(sdd))
    assert worst > 1.0  # a few m/s^2 of cart acceleration, as when balancing


def test_accelerometer_at_rest_on_the_roller_in_counts(params):
    sim = Simulator(params, SimConfig(ideal=True, plant=PlantConfig(initial_theta_rad=0.3)))
    sim.advance(1.5)
    th = sim.true_state().q[2]
    cpg = VARIANTS['d01'].counts_per_g
    counts = sim.accel_counts()
    assert counts == pytest.approx((-cpg * math.sin(th), 0.0, cpg * math.cos(th)), abs=1e-6)


def test_lowpass_step_response_is_first_order_at_the_bandwidth():
    acc = AccelerometerModel('d01', 0.0, None, noise=False, quantise=False)
    acc.reset((0.0, 0.0, 0.0))
    dt = 1e-3
    for n in range(1, 31):
        acc.lowpass_step((G, 0.0, 0.0), dt)
        expect = G * (1.0 - math.exp(-2 * math.pi * 45.0 * n * dt))
        assert acc.filtered_mps2[0] == pytest.approx(expect, rel=1e-12)
    # After one time constant (3.54 ms) a step is at 63 %: the 45 Hz corner.
    acc.reset((0.0, 0.0, 0.0))
    tau = 1.0 / (2 * math.pi * 45.0)
    acc.lowpass_step((G, 0.0, 0.0), tau)
    assert acc.filtered_mps2[0] / G == pytest.approx(1 - math.exp(-1))


def test_noise_quantisation_and_saturation():
    rng = np.random.default_rng(7)
    acc = AccelerometerModel('d01', 3.0, rng)
    acc.reset((0.0, 0.0, G))
    samples = np.array([acc.sample() for _ in range(4000)])
    assert samples.dtype.kind == 'i'
    assert np.std(samples[:, 0]) == pytest.approx(3.0, rel=0.1)
    assert np.mean(samples[:, 2]) == pytest.approx(1333.0, abs=0.3)
    # 13-bit codes: +-3.07 g on the D01, so 5 g saturates at 4095 / -4096.
    acc = AccelerometerModel('d01', 0.0, None)
    acc.reset((5 * G, -5 * G, 0.3 * G))
    assert acc.sample() == (4095, -4096, 400)
    # Each realism can be switched off: no saturation gives the true 6665 counts.
    acc = AccelerometerModel('d01', 0.0, None, saturate=False)
    acc.reset((5 * G, 0.0, 0.0))
    assert acc.sample()[0] == 6665
    acc = AccelerometerModel('e05', 3.0, np.random.default_rng(1), ideal=True)
    acc.reset((0.1, 0.2, G))
    assert acc.sample() == pytest.approx((0.1 / G * 160, 0.2 / G * 160, 160.0))
    with pytest.raises(ValueError, match='variant'):
        AccelerometerModel('x99', 1.0, rng)
    with pytest.raises(ValueError, match='Generator'):
        AccelerometerModel('d01', 1.0, None)


def _run(seed, params):
    sim = Simulator(params, SimConfig(seed=seed, plant=PlantConfig(initial_theta_rad=0.03)))
    out = []
    for k in range(300):
        sim.set_motor_speeds(int(40 * math.sin(0.05 * k)), 10)
        sim.advance(0.005)
        out.append((sim.accel_counts(), sim.encoder_counts(), sim.true_state().q))
    return out


def test_same_seed_same_run_bit_for_bit(params):
    a = _run(42, params)
    b = _run(42, params)
    assert a == b
    c = _run(43, params)
    assert [x[0] for x in a] != [x[0] for x in c]  # the noise differs
    assert a[-1][2] == c[-1][2]  # the physics does not depend on the seed


def test_md25_ramp_takes_the_documented_time(params):
    # Acceleration 10: 10 units per 25 ms tick = 400 units/s. 0 -> 127 takes
    # ceil(127 / 10) = 13 ticks = 0.325 s; -127 -> 127 takes 26 ticks = 0.650 s
    # (doc/hardware.md: "full range in about 0.64 s").
    sim = Simulator(params, SimConfig(plant=PlantConfig(initial_theta_rad=0.3)))
    sim.set_motor_speeds(127, 127)
    t_full = None
    for _ in range(1000):
        sim.step()
        if sim.md25_outputs[0] == 127 and t_full is None:
            t_full = sim.t_s
    assert t_full == pytest.approx(0.325, abs=1e-9)
    assert sim.applied_volts[0] == pytest.approx(params.motor_battery_voltage)
    sim.set_motor_speeds(-127, -127)
    t0 = sim.t_s
    while sim.md25_outputs[0] != -127:
        sim.step()
    assert sim.t_s - t0 == pytest.approx(0.65, abs=1e-9)
    # Setting 5: half the rate.
    sim.set_md25_accel(5)
    sim.set_motor_speeds(-27, -27)
    t0 = sim.t_s
    while sim.md25_outputs[0] != -27:
        sim.step()
    assert sim.t_s - t0 == pytest.approx(0.5, abs=1e-9)


def test_md25_bytes_battery_and_the_ideal_path(params):
    sim = Simulator(params, SimConfig(md25_ramp=False, battery_v=11.0))
    sim.set_motor_speeds(50.4, -20.6)
    sim.step()
    assert sim.applied_volts == pytest.approx((11.0 * 50 / 127, -11.0 * 21 / 127))
    sim.set_battery_v(12.5)
    sim.step()
    assert sim.applied_volts[0] == pytest.approx(12.5 * 50 / 127)
    ideal = Simulator(params, SimConfig(ideal=True))
    ideal.set_motor_speeds(50.4, 0)
    ideal.step()
    assert ideal.applied_volts[0] == pytest.approx(12.0 * 50.4 / 127)
    # The volts path bypasses the MD25 but not the battery.
    ideal.set_motor_volts(20.0, -3.0)
    ideal.step()
    assert ideal.applied_volts == (12.0, -3.0)
    with pytest.raises(ValueError, match='whole number'):
        ideal.advance(0.0015)
    with pytest.raises(ValueError, match='seed'):
        SimConfig(seed=-1)


def test_simulator_encoders_and_odometry(params):
    sim = Simulator(params, SimConfig(plant=PlantConfig(initial_theta_rad=0.02)))
    sim.set_motor_volts(3.0, 2.0)
    sim.advance(1.0)
    truth = sim.true_state()
    al, ar = truth.relative_wheel_rad
    assert al == pytest.approx(truth.q[0] - truth.q[2])
    assert sim.encoder_counts() == (math.floor(al * 360 / (2 * math.pi)),
                                    math.floor(ar * 360 / (2 * math.pi)))
    x, y, phi = sim.odometry()
    assert phi == pytest.approx(params.wheel_radius * (truth.q[1] - truth.q[0])
                                / params.wheel_track)
    assert x > 0.05 and phi < 0.0


def test_simulator_set_state_keeps_the_clock(params):
    sim = Simulator(params, SimConfig(ideal=True))
    sim.advance(0.1)
    sim.set_state([1.0, 1.0, 0.2, 0.01], [0.0, 0.0, 0.0, 0.0])
    assert sim.t_s == pytest.approx(0.1)
    assert sim.true_state().q[2] == 0.2
    assert sim.true_state().payload_steps == round(0.01 / params.step_length_m)
    assert sim.odometry() == (0.0, 0.0, 0.0)
    cpg = VARIANTS['d01'].counts_per_g
    assert sim.accel_counts() == pytest.approx((-cpg * math.sin(0.2), 0.0,
                                                cpg * math.cos(0.2)))


def test_encoder_resolution_comes_from_the_vehicle_file(params):
    # The simulator, the estimator and the loop's count conversion follow the file.
    fine = params.replace(wheel_encoder_counts_per_rev=1440)
    assert Simulator(fine, SimConfig()).encoder.counts_per_rev == 1440
    assert Simulator(params, SimConfig(encoder_counts_per_rev=90)).encoder.counts_per_rev == 90
    coarse_noise = TiltEstimator(params, 0.005).config.encoder_noise_rad
    assert TiltEstimator(fine, 0.005).config.encoder_noise_rad == pytest.approx(
        coarse_noise / 4.0)
    m = measurement_from_counts((1440, -720), None, None, fine)
    assert m.wheel_rel_rad == pytest.approx((2.0 * math.pi, -math.pi))
