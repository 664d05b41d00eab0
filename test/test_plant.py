"""
Tests of the plant (forces, integrator, contacts, stepper) and of the odometry.

The plant is checked against an independent high-accuracy integration of
dynamics + forces, and each force law against its physical meaning.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twowheel_ros.model import dynamics
from twowheel_ros.model import forces
from twowheel_ros.model import kinematics
from twowheel_ros.model.kinematics import wheel_angles_from_encoders
from twowheel_ros.model.odometry import Odometry
from twowheel_ros.model.plant import _solve_coulomb_pair
from twowheel_ros.model.plant import Plant
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_motor_stall_torque_and_no_load_speed_from_the_constants(params):
    kt, ra, ke = params.motor_torque_constant, params.motor_resistance, \
        params.motor_back_emf_constant
    b, tc = params.motor_viscous_friction, params.motor_coulomb_friction
    # Stall at 12 V: i = 12 / 7.1 = 1.690 A, Kt i = 0.486 * 1.690 = 0.8214 N m; the
    # Coulomb friction 0.0746 leaves 0.7468 N m to move anything.
    torque, current = forces.motor_torque(12.0, 0.0, params)
    assert current == pytest.approx(12.0 / 7.1, rel=1e-12)
    assert torque == pytest.approx(0.486 * 12.0 / 7.1, rel=1e-12)
    assert forces.motor_stall_torque_nm(12.0, params) == pytest.approx(0.486 * 12 / 7.1 - 0.0746)
    # No load: Kt (V - Ke w) / Ra = b w + tc -> w = (Kt V / Ra - tc) / (Kt Ke / Ra + b)
    # = (0.8214 - 0.0746) / (0.03327 + 0.000931) = 21.84 rad/s = 208.5 rpm; the EMG30
    # datasheet says 216 rpm, so the identified constants are within 4 %.
    w0 = forces.motor_no_load_speed_rad_s(12.0, params)
    assert w0 == pytest.approx((kt * 12 / ra - tc) / (kt * ke / ra + b), rel=1e-12)
    assert w0 * 60 / (2 * math.pi) == pytest.approx(216.0, rel=0.04)
    assert forces.motor_torque(12.0, w0, params)[0] == pytest.approx(0.0, abs=1e-12)
    assert forces.motor_torque(-12.0, -w0, params)[0] == pytest.approx(0.0, abs=1e-12)
    # Below breakaway the motor cannot turn at all.
    assert forces.motor_no_load_speed_rad_s(0.5, params) == 0.0
    # The linear design model drops only the Coulomb part.
    t_lin, _ = forces.motor_torque(3.0, 2.0, params, friction=False)
    assert t_lin == pytest.approx(kt * (3.0 - ke * 2.0) / ra - b * 2.0, rel=1e-12)


def test_force_laws_signs(params):
    # Scrub resists yaw: phi' > 0 (right wheel faster) pushes dR back, dL forward.
    f_l, f_r = forces.yaw_scrub_forces(0.0, 1.0, params)
    assert f_l > 0.0 > f_r and f_l == pytest.approx(-f_r)
    moment = forces.yaw_scrub_moment_nm(kinematics.yaw(0.0, 1.0, params), params)
    assert f_l == pytest.approx(moment * params.wheel_radius / params.wheel_track)
    # A forward push at 0.3 m: +F Rw/2 on each wheel, +F h cos(theta) on theta.
    assert forces.disturbance_forces(2.0, 0.3, 0.1, params) == pytest.approx(
        (0.05, 0.05, 0.6 * math.cos(0.1)))
    # Roller: nothing before theta_o, pushes back after, never pulls.
    th_o = forces.stand_up_angle_rad(params)
    assert forces.roller_contact_torque_nm(th_o - 1e-3, 0.0, params, 1e3, 8.0) == 0.0
    assert forces.roller_contact_torque_nm(th_o + 1e-3, 0.0, params, 1e3, 8.0) == \
        pytest.approx(-1.0)
    assert forces.roller_contact_torque_nm(-th_o - 1e-3, 0.0, params, 1e3, 8.0) == \
        pytest.approx(1.0)
    assert forces.roller_contact_torque_nm(th_o + 1e-3, -10.0, params, 1e3, 8.0) == 0.0


def _reference_rhs(p, payload, volts, push):
    """Frictionless-Coulomb model from dynamics + forces, Q fixed: for solve_ivp."""
    def rhs(_, x):
        q = [x[0], x[1], x[2], payload]
        qd = [x[3], x[4], x[5], 0.0]
        tau = np.zeros(3)
        for k in (0, 1):
            torque, _ = forces.motor_torque(volts[k], qd[k] - qd[2], p, friction=False)
            tau[k] += torque
            tau[2] -= torque
        f_l, f_r = forces.yaw_scrub_forces(qd[0], qd[1], p, coulomb=False)
        tau[0] += f_l
        tau[1] += f_r
        tau += forces.disturbance_forces(push[0], push[1], x[2], p)
        m = dynamics.mass_matrix(q, p)[:3, :3]
        qdd = np.linalg.solve(m, tau - dynamics.bias(q, qd, p)[:3])
        return np.concatenate((x[3:], qdd))
    return rhs


@pytest.mark.parametrize('dt_s, tol_rad', [(1e-4, 2e-3), (1e-3, 2e-2)])
def test_plant_matches_an_independent_integration(params, dt_s, tol_rad):
    # Viscous-only friction (tc = cc = 0) so that a smooth reference exists; voltages
    # and a push change every 0.1 s (zero-order hold in both). Roller off: the body
    # may swing anywhere. The plant is first order, so its error scales with dt.
    p = params.replace(motor_coulomb_friction=0.0, yaw_coulomb=0.0)
    payload = 30 * p.step_length_m
    plant = Plant(p, PlantConfig(dt_s=dt_s, roller_contact=False, initial_theta_rad=0.05,
                                 initial_payload_steps=30))
    schedule = [((6.0, 2.0), (0.0, 0.0)), ((-4.0, 5.0), (1.5, 0.3)),
                ((12.0, -12.0), (0.0, 0.0)), ((1.0, 1.0), (-2.0, 0.2)),
                ((0.0, 0.0), (0.0, 0.0))]
    x = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    per = int(round(0.1 / dt_s))
    for volts, push in schedule:
        sol = solve_ivp(_reference_rhs(p, payload, volts, push), (0.0, 0.1), x,
                        rtol=1e-10, atol=1e-12, method='DOP853')
        x = sol.y[:, -1]
        plant.set_disturbance(*push)
        for _ in range(per):
            plant.step(*volts)
        q = plant.q
        assert abs(q[2] - x[2]) < tol_rad
        assert abs(q[0] - x[0]) < 5 * tol_rad and abs(q[1] - x[1]) < 5 * tol_rad
    assert abs(x[2]) > 0.2  # the comparison covered large motion, not just upright


def test_coulomb_friction_holds_a_wheel_below_breakaway(params):
    # Body resting on its roller. Breakaway needs Kt V / Ra > tc, V > tc Ra / Kt =
    # 0.0746 * 7.1 / 0.486 = 1.090 V: at 0.9 V the shaft must not move at all.
    plant = Plant(params, PlantConfig(initial_theta_rad=0.3))
    for _ in range(1500):
        plant.step(0.0, 0.0)
    assert plant.on_roller
    alpha0 = plant.relative_wheel_angles()
    for _ in range(1000):
        plant.step(0.9, -0.9)
        assert plant.qd[0] - plant.qd[2] == 0.0
        assert plant.qd[1] - plant.qd[2] == 0.0
    assert plant.relative_wheel_angles() == alpha0
    # Stalled shaft: current V / Ra, energy V^2 / Ra t.
    assert plant.motor_currents_a == pytest.approx((0.9 / 7.1, -0.9 / 7.1))
    # Above breakaway it turns.
    for _ in range(200):
        plant.step(1.3, -1.3)
    alpha1 = plant.relative_wheel_angles()
    assert alpha1[0] - alpha0[0] > 0.01 and alpha1[1] - alpha0[1] < -0.01


def test_coulomb_pair_solver_meets_the_complementarity_conditions():
    rng = np.random.default_rng(5)
    for _ in range(2000):
        a = rng.normal(size=(2, 2))
        w = a @ a.T + 0.05 * np.eye(2)
        v = rng.normal(scale=2.0, size=2)
        mu = rng.uniform(0.1, 2.0)
        lam = np.array(_solve_coulomb_pair(v[0], v[1], w[0, 0], w[0, 1], w[1, 1], mu))
        vn = v + w @ lam
        for k in (0, 1):
            assert abs(lam[k]) <= mu + 1e-12
            if abs(lam[k]) < mu - 1e-9:
                assert abs(vn[k]) < 1e-9  # sticking
            else:
                assert vn[k] * lam[k] <= 1e-12  # slipping against the motion


def test_falls_onto_the_roller_and_rests_there_without_blowing_up(params):
    plant = Plant(params, PlantConfig(initial_theta_rad=0.05))
    th_o = plant.theta_o_rad
    worst = 0.0
    for _ in range(3000):
        plant.step(0.0, 0.0)
        worst = max(worst, plant.q[2] - th_o)
        assert all(math.isfinite(v) for v in plant.q + plant.qd)
    assert plant.on_roller and plant.roller_contact_s > 1.0
    # Resting: penetration of the order of the body's weight moment over the stiffness
    # (about 0.7 N m / 1000 N m/rad), and the impact overshoot stays small.
    pen = plant.q[2] - th_o
    assert 0.0 < pen < 2e-3
    assert worst < 1e-2  # the 3 rad/s impact overshoot
    assert abs(plant.qd[2]) < 1e-9
    # Falling backward lands on the rear roller, symmetric.
    back = Plant(params, PlantConfig(initial_theta_rad=-0.05))
    for _ in range(3000):
        back.step(0.0, 0.0)
    assert back.q[2] == pytest.approx(-plant.q[2], abs=1e-9)


def test_full_voltage_step_is_stable_at_1_khz(params):
    # The fast electrical/wheel mode: 12 V steps both ways on the roller and upright.
    plant = Plant(params, PlantConfig())
    for k in range(4000):
        v = 12.0 if (k // 250) % 2 == 0 else -12.0
        plant.step(v, -v)
        assert all(math.isfinite(x) for x in plant.q + plant.qd)
        assert abs(plant.qd[0]) < 200.0
    w0 = forces.motor_no_load_speed_rad_s(12.0, params)
    # No rate can exceed what the motors can drive by much.
    assert abs(plant.qd[0] - plant.qd[2]) < 1.2 * w0


def test_thrust_at_rest_is_the_sliding_weight(params):
    plant = Plant(params)
    plant.step(0.0, 0.0)
    assert plant.actuator_thrust_n == pytest.approx(
        (params.upper_mass + params.payload_mass) * params.gravity, rel=1e-9)


def test_stepper_follows_the_command_at_the_step_rate(params):
    plant = Plant(params)
    plant.set_payload_step_command(200)
    for _ in range(100):
        plant.step(0.0, 0.0)
    # 500 steps/s for 0.1 s: 50 steps.
    assert plant.payload_steps == 50
    for _ in range(400):
        plant.step(0.0, 0.0)
    assert plant.payload_steps == 200 and plant.lost_steps == 0
    assert plant.q[3] == pytest.approx(200 * params.step_length_m)
    plant.set_payload_step_command(150)
    for _ in range(200):
        plant.step(0.0, 0.0)
    assert plant.payload_steps == 150
    with pytest.raises(ValueError, match='whole number'):
        plant.set_payload_step_command(1.5)


def test_stepper_stalls_above_the_thrust_limit_and_counts_lost_steps(params):
    # Weight of the sliding parts (0.7 kg * 9.81 = 6.87 N) above a 5 N limit: every
    # step is lost, the payload holds.
    weak = params.replace(actuator_thrust_limit=5.0)
    plant = Plant(weak)
    plant.set_payload_step_command(100)
    for _ in range(400):
        plant.step(0.0, 0.0)
    assert plant.payload_steps == 0 and plant.lost_steps == 100
    # With the default 13.3 N nothing is lost; pushed past the end of the stroke, the
    # excess is lost against the end stop.
    plant = Plant(params, PlantConfig(initial_payload_steps=params.stroke_steps - 5))
    plant.set_payload_step_command(params.stroke_steps + 10)
    for _ in range(100):
        plant.step(0.0, 0.0)
    assert plant.payload_steps == params.stroke_steps and plant.lost_steps == 10
    # Switched off, the limit is ignored.
    plant = Plant(weak, PlantConfig(stepper_stall=False))
    plant.set_payload_step_command(100)
    for _ in range(400):
        plant.step(0.0, 0.0)
    assert plant.payload_steps == 100 and plant.lost_steps == 0


def test_accelerometer_specific_force_at_rest_and_driven(params):
    plant = Plant(params, PlantConfig(initial_theta_rad=0.3))
    for _ in range(1500):
        plant.step(0.0, 0.0)
    th = plant.q[2]
    g = params.gravity
    f = plant.specific_force_body(0.1)
    assert f == pytest.approx((-g * math.sin(th), 0.0, g * math.cos(th)), abs=1e-6)


def test_electrical_energy_integrates_v_times_i(params):
    plant = Plant(params)
    total = 0.0
    for k in range(500):
        v = 6.0 * math.sin(0.01 * k)
        plant.step(v, 0.5 * v)
        il, ir = plant.motor_currents_a
        total += 1e-3 * (v * il + 0.5 * v * ir)
    assert plant.electrical_energy_j == pytest.approx(total, rel=1e-12)
    assert plant.electrical_energy_j > 0.0


def test_bad_plant_inputs(params):
    with pytest.raises(ValueError, match='dt_s'):
        PlantConfig(dt_s=0.0)
    with pytest.raises(ValueError, match='roller_stiffness'):
        PlantConfig(roller_stiffness_nm_per_rad=-1.0)
    with pytest.raises(ValueError, match='outside'):
        Plant(params, PlantConfig(initial_payload_steps=params.stroke_steps + 1))
    plant = Plant(params)
    with pytest.raises(ValueError, match='finite'):
        plant.set_disturbance(float('nan'), 0.2)
    with pytest.raises(ValueError, match='finite'):
        plant.set_state([0.0, 0.0, float('inf'), 0.0], [0.0] * 4)


def test_odometry_straight_turn_and_tilt(params):
    rw, track = params.wheel_radius, params.wheel_track
    odo = Odometry(params)
    # Straight: one revolution of both wheels = 2 pi Rw forward.
    assert odo.update(2 * math.pi, 2 * math.pi) == pytest.approx((2 * math.pi * rw, 0.0, 0.0))
    # Spin on the spot: dR - dL = 2 a gives phi = 2 a Rw / H, no travel.
    odo.reset()
    x, y, phi = odo.update(-1.0, 1.0)
    assert (x, y) == pytest.approx((0.0, 0.0)) and phi == pytest.approx(2 * rw / track)
    # A quarter circle of radius R in many small steps ends at (R, R), phi = pi/2.
    odo.reset()
    radius = 0.5
    arc = math.pi / 2
    n = 7  # few big steps: each is an exact arc
    for k in range(1, n + 1):
        a = arc * k / n
        odo.update((radius - track / 2) * a / rw, (radius + track / 2) * a / rw)
    assert odo.pose == pytest.approx((radius, radius, arc), abs=1e-9)
    # Encoders measure alpha = d - theta: a pure tilt with the wheels still on the
    # ground changes alpha but not the pose once the tilt is added back.
    odo.reset()
    th = 0.3
    alpha = -th
    assert odo.update_from_encoders(alpha, alpha, th) == pytest.approx((0.0, 0.0, 0.0))
    assert wheel_angles_from_encoders(0.1, 0.2, 0.3) == pytest.approx((0.4, 0.5))


def test_plant_wheel_angles_give_the_odometry(params):
    # Drive a curve in the plant; the pose from its absolute wheel angles, and from its
    # encoder angles plus its tilt, agree; from encoders alone (tilt forgotten) not.
    plant = Plant(params)
    odo = Odometry(params)
    odo_enc = Odometry(params)
    odo_bad = Odometry(params)
    for _ in range(2000):
        plant.step(4.0, 3.0)
        q = plant.q
        odo.update(q[0], q[1])
        al, ar = plant.relative_wheel_angles()
        odo_enc.update_from_encoders(al, ar, q[2])
        odo_bad.update(al, ar)
    assert odo_enc.pose == pytest.approx(odo.pose, abs=1e-9)
    # The plant's own pose integrates the same kinematics step by step.
    assert plant.pose == pytest.approx(odo.pose, abs=1e-6)
    assert abs(odo_bad.pose[0] - odo.pose[0]) > 0.01
    assert odo.pose[2] < 0.0  # left wheel faster: turning right, negative yaw


@pytest.mark.parametrize('volts', [2.0, -5.0, 12.0])
def test_slipping_shafts_reach_the_no_load_speed(params, volts):
    # Resting on a roller and driving along at constant speed nothing loads the motors
    # but their own friction: w_rel settles at (Kt V / Ra - tc) / (Kt Ke / Ra + b),
    # which checks the Coulomb torque's size and sign while slipping.
    plant = Plant(params, PlantConfig(initial_theta_rad=-0.3 if volts > 0 else 0.3))
    for _ in range(4000):
        plant.step(volts, volts)
    assert plant.on_roller
    w = forces.motor_no_load_speed_rad_s(volts, params)
    assert plant.qd[0] - plant.qd[2] == pytest.approx(w, rel=1e-6)
    assert plant.qd[1] - plant.qd[2] == pytest.approx(w, rel=1e-6)


def test_plant_creates_no_energy(params):
    # Random +-12 V steps for 20 s, falling onto and driving off the rollers: the
    # mechanical energy gained (plus what the roller spring holds) never exceeds the
    # electrical energy delivered less the copper losses Ra i^2. A sign error in a
    # reaction torque or an integrator that pumps energy fails this.
    rng = np.random.default_rng(0)
    plant = Plant(params, PlantConfig(initial_theta_rad=0.1))
    e0 = dynamics.energy(plant.q, plant.qd, params)
    copper = 0.0
    worst = math.inf
    ra = params.motor_resistance
    stiffness = plant.config.roller_stiffness_nm_per_rad
    for k in range(20000):
        if k % 50 == 0:
            vl, vr = (float(v) for v in rng.uniform(-12.0, 12.0, 2))
        plant.step(vl, vr)
        il, ir = plant.motor_currents_a
        copper += 1e-3 * ra * (il * il + ir * ir)
        pen = max(0.0, abs(plant.q[2]) - plant.theta_o_rad)
        stored = dynamics.energy(plant.q, plant.qd, params) + 0.5 * stiffness * pen * pen - e0
        worst = min(worst, plant.electrical_energy_j - copper - stored)
    assert plant.roller_contact_s > 1.0  # it really hit the rollers
    assert worst >= -1e-4


def _stick_slip_run(params, dt_s):
    plant = Plant(params, PlantConfig(dt_s=dt_s, initial_theta_rad=0.3))
    samples = []
    every = int(round(0.25 / dt_s))
    for k in range(int(round(2.0 / dt_s))):
        # 2 V peak on the left crosses breakaway (1.09 V) both ways; 1 V on the right
        # never does.
        v = 2.0 * math.sin(2 * math.pi * k * dt_s)
        plant.step(v, 0.5 * v)
        if (k + 1) % every == 0:
            samples.append(plant.relative_wheel_angles() + (plant.q[2],))
    return np.array(samples)


def test_stick_slip_converges_with_the_step(params):
    # Resting on the roller, shafts starting and stopping every half period: the 1 ms
    # plant follows a 50 us reference within 2 mrad (it is first order: 0.2 ms gets
    # 0.1 mrad), and the right shaft, below breakaway after the landing, never moves.
    ref = _stick_slip_run(params, 5e-5)
    run = _stick_slip_run(params, 1e-3)
    assert np.max(np.abs(run - ref)) < 2e-3
    assert np.ptp(ref[:, 0]) > 0.2  # the left shaft really turned back and forth
    assert np.ptp(run[1:, 1]) < 1e-12  # the right one is stuck (to round-off)
