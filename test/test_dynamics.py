"""
Tests of twowheel_ros.model.dynamics against doc/model.md: structure, derivation, conservation.

The shipped closed form is compared with a fresh sympy derivation of doc/model.md's
per-part energies, checked for the structural facts doc/model.md lists, and integrated
without friction or input to check the conservation laws.
"""

import importlib.util
import json
import math
import os

import numpy as np
import pytest
import sympy as sp

from twowheel_ros.model import dynamics
from twowheel_ros.model.dynamics_generated import mass_and_bias
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.model.vehicle import vehicle_params_from_dict

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load_derivation():
    spec = importlib.util.spec_from_file_location(
        'derive_dynamics', os.path.join(REPO, 'tools', 'derive_dynamics.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def derivation():
    return _load_derivation()


def random_params(rng):
    """Return valid VehicleParams with every physical value scaled by 0.5..2 at random."""
    data = default_vehicle_params().to_yaml_dict()
    for section, values in data.items():
        for key, value in values.items():
            if isinstance(value, float) and value != 0.0 and key != 'stroke':
                values[key] = value * float(rng.uniform(0.5, 2.0))
    data['actuator']['stroke'] = float(rng.uniform(0.01, 0.048))
    data['aux_wheels']['radius'] = 0.3 * data['wheel']['radius']
    return vehicle_params_from_dict(data, source='<random>')


def random_state(rng, params):
    q = [rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-math.pi, math.pi),
         rng.uniform(0.0, params.actuator_stroke)]
    qd = rng.uniform(-5, 5, size=4)
    return np.array(q), qd


def test_generated_file_matches_a_fresh_derivation(derivation):
    # Proves the aggregated Lagrangian equal to doc/model.md's per-part one and regenerates
    # the code: the shipped file must be byte for byte what the derivation prints.
    assert derivation.check_aggregation()
    with open(derivation.TARGET, encoding='utf-8') as stream:
        assert stream.read() == derivation.generate_source()


def test_matches_per_part_lagrangian_numerically(derivation, tmp_path):
    d = derivation
    t_kin, v_pot = d.lagrangian_parts()
    mass, h = d.equations_of_motion(t_kin, v_pot)
    pars = (d.rw, d.track, d.mw, d.jw, d.jwz, d.jm, d.g, d.mc, d.lc, d.jc, d.jcz,
            d.ml, d.ll, d.jl, d.jlz, d.ma, d.ja, d.jaz, d.mu, d.lu, d.ju, d.juz,
            d.mp, d.jpay, d.jpayz)
    args = d.COORDS + d.RATES + pars
    f_mass = sp.lambdify(args, mass.tolist(), 'math')
    f_h = sp.lambdify(args, list(h), 'math')
    f_e = sp.lambdify(args, t_kin + v_pot, 'math')
    rng = np.random.default_rng(3)
    for trial in range(20):
        p = random_params(rng)
        if trial == 0:
            # One case goes through a parameter file, the route external checks use.
            path = tmp_path / 'vehicle.yaml'
            # JSON is YAML: the stdlib writes the file, the YAML loader reads it.
            path.write_text(json.dumps(p.to_yaml_dict()))
            p = load_vehicle_params(str(path))
        values = (p.wheel_radius, p.wheel_track, p.wheel_mass, p.wheel_spin_inertia,
                  p.wheel_diametral_inertia, p.motor_rotor_inertia, p.gravity,
                  p.chassis_mass, p.chassis_com_height, p.chassis_pitch_inertia,
                  p.chassis_axial_inertia, p.lower_mass, p.lower_half_length,
                  p.lower_pitch_inertia, p.lower_axial_inertia, p.actuator_mass,
                  p.actuator_pitch_inertia, p.actuator_axial_inertia, p.upper_mass,
                  p.upper_half_length, p.upper_pitch_inertia, p.upper_axial_inertia,
                  p.payload_mass, p.payload_pitch_inertia, p.payload_axial_inertia)
        q, qd = random_state(rng, p)
        a = tuple(q) + tuple(qd) + values
        np.testing.assert_allclose(dynamics.mass_matrix(q, p), np.array(f_mass(*a)),
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(dynamics.bias(q, qd, p), np.array(f_h(*a)),
                                   rtol=1e-11, atol=1e-13)
        assert dynamics.energy(q, qd, p) == pytest.approx(f_e(*a), rel=1e-12, abs=1e-14)


def test_structural_facts_of_model_md():
    rng = np.random.default_rng(11)
    for _ in range(50):
        p = random_params(rng)
        q, qd = random_state(rng, p)
        th, payload = q[2], q[3]
        m = dynamics.mass_matrix(q, p)
        parts = p.body_parts(payload)
        s1 = sum(mi * ri for mi, ri, _, _, _ in parts)
        jm = p.motor_rotor_inertia
        rw = p.wheel_radius
        moving = p.upper_mass + p.payload_mass
        for wheel in (0, 1):
            assert m[wheel, 3] == pytest.approx(rw / 2 * moving * math.sin(th), abs=1e-14)
            assert m[wheel, 2] == pytest.approx(rw / 2 * math.cos(th) * s1 - jm, rel=1e-12)
        assert m[2, 3] == 0.0
        assert m[2, 2] == pytest.approx(
            sum(ji + mi * ri ** 2 for mi, ri, ji, _, _ in parts) + 2 * jm, rel=1e-12)
        assert m[3, 3] == pytest.approx(moving, rel=1e-14)
        np.testing.assert_array_equal(m, m.T)
        assert np.all(np.linalg.eigvalsh(m) > 0.0)
        # T is the quadratic form of M: energy - V = qd' M qd / 2.
        v = p.gravity * math.cos(th) * s1
        t = dynamics.energy(q, qd, p) - v
        assert t == pytest.approx(0.5 * qd @ m @ qd, rel=1e-10)
        # The dynamics do not depend on the wheel angles themselves.
        q2 = q.copy()
        q2[:2] += rng.uniform(-50, 50, size=2)
        np.testing.assert_array_equal(dynamics.mass_matrix(q2, p), m)
        np.testing.assert_array_equal(dynamics.bias(q2, qd, p), dynamics.bias(q, qd, p))


def test_rolling_energy_by_hand():
    # Upright, both wheels rolling forward at w, body translating with them (th' = 0):
    # T = 1/2 (Mb + 2 Mw) (Rw w)^2 + Jw w^2 + Jm w^2, V = g sum m_i r_i.
    p = default_vehicle_params()
    w = 3.0
    e = dynamics.energy([0.0, 0.0, 0.0, 0.02], [w, w, 0.0, 0.0], p)
    parts = p.body_parts(0.02)
    mb = sum(m for m, _, _, _, _ in parts)
    expect = (0.5 * (mb + 2 * p.wheel_mass) * (p.wheel_radius * w) ** 2
              + p.wheel_spin_inertia * w ** 2 + p.motor_rotor_inertia * w ** 2
              + p.gravity * sum(m * r for m, r, _, _, _ in parts))
    assert e == pytest.approx(expect, rel=1e-13)


def test_bad_state_shapes_raise():
    p = default_vehicle_params()
    with pytest.raises(ValueError, match='q must have 4'):
        dynamics.mass_matrix([0.0, 0.0, 0.0], p)
    with pytest.raises(ValueError, match='qd must have 4'):
        dynamics.bias([0.0] * 4, [0.0] * 5, p)


def _rk4(f, x, dt):
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _free_rhs(p, spring_n_m, q_rest_m):
    """Right-hand side of the unforced 4-DOF system, with a spring holding Q near rest."""
    k = dynamics.folded_constants(p)

    def rhs(x):
        th, payload = x[2], x[3]
        out = mass_and_bias(math.sin(th), math.cos(th), payload, x[4], x[5], x[6], x[7], k)
        m = np.empty((4, 4))
        idx = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3),
               (3, 3))
        for value, (a, b) in zip(out[:10], idx):
            m[a, b] = m[b, a] = value
        tau = np.array([0.0, 0.0, 0.0, -spring_n_m * (payload - q_rest_m)])
        qdd = np.linalg.solve(m, tau - np.array(out[10:]))
        return np.concatenate((x[4:], qdd))
    return rhs


def test_energy_and_wheel_momenta_conserved_over_10_s_of_large_motion():
    # Tumbling body (several full turns), fast spin about yaw, payload oscillating on a
    # spring (its energy 1/2 k (Q - Q0)^2 is added): no friction, no motor input.
    # RK4 at 0.5 ms over 10 s, checked every 50 ms. Reached (worst over the run):
    # |dE|/E = 7e-10 and |dp|/|p| = 9e-9 for each wheel; asserted: 5e-9 and 5e-8.
    p = default_vehicle_params()
    spring, q0 = 200.0, 0.024
    rhs = _free_rhs(p, spring, q0)
    x = np.array([0.0, 0.0, 0.3, 0.03, -15.0, 25.0, 6.0, 0.05])

    def total(x):
        return (dynamics.energy(x[:4], x[4:], p) + 0.5 * spring * (x[3] - q0) ** 2)

    e0 = total(x)
    p0 = dynamics.conjugate_wheel_momenta(x[:4], x[4:], p)
    dt = 5e-4
    th_min, th_max = x[2], x[2]
    for step in range(1, 20001):
        x = _rk4(rhs, x, dt)
        th_min, th_max = min(th_min, x[2]), max(th_max, x[2])
        if step % 100 == 0:
            assert abs(total(x) - e0) <= 5e-9 * abs(e0), step
            p1 = dynamics.conjugate_wheel_momenta(x[:4], x[4:], p)
            np.testing.assert_allclose(p1, p0, rtol=5e-8, atol=0.0)
    assert th_max - th_min > 2 * math.pi  # really large motion: full turns of the body
    assert abs(x[4] - x[5]) > 10.0  # and a fast yaw


def _theta_row(p, payload, th, thd):
    """Tilt acceleration with both wheels held still (dL' = dR' = 0, Q fixed)."""
    out = mass_and_bias(math.sin(th), math.cos(th), payload, 0.0, 0.0, thd, 0.0,
                        dynamics.folded_constants(p))
    return -out[12] / out[7]


def test_compound_pendulum_frequency_with_wheels_held():
    # Hanging (theta near pi), wheels held: omega^2 = g sum(m_i r_i) / (sum(J_i +
    # m_i r_i^2) + 2 Jm), the rotors turning at -theta'. Measure the period by zero
    # crossings of a 0.02 rad swing integrated with RK4.
    p = default_vehicle_params()
    payload = 0.03
    parts = p.body_parts(payload)
    s1 = sum(m * r for m, r, _, _, _ in parts)
    jt = sum(j + m * r * r for m, r, j, _, _ in parts) + 2 * p.motor_rotor_inertia
    omega = math.sqrt(p.gravity * s1 / jt)

    def f(x):
        return np.array([x[1], _theta_row(p, payload, x[0], x[1])])

    x = np.array([math.pi + 0.02, 0.0])
    dt = 1e-3
    t = 0.0
    crossings = []
    prev = x[0] - math.pi
    while len(crossings) < 9:
        x = _rk4(f, x, dt)
        t += dt
        now = x[0] - math.pi
        if prev < 0.0 <= now or prev > 0.0 >= now:
            crossings.append(t - dt * now / (now - prev))
        prev = now
    period = 2.0 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    assert period == pytest.approx(2 * math.pi / omega, rel=1e-4)
    # Upright the same body diverges at exactly that rate: theta'' = omega^2 theta.
    assert _theta_row(p, payload, 1e-6, 0.0) / 1e-6 == pytest.approx(omega ** 2, rel=1e-6)


def test_free_wheel_unstable_pole_fd_vs_analytic():
    # No motor (open circuit, no friction), Q fixed: the 6-state linearisation about
    # upright by central differences of M^-1(-h) against the hand-derived pole.
    p = default_vehicle_params()
    payload = 0.0
    eps = 1e-6

    def qdd(x):
        q = [x[0], x[1], x[2], payload]
        qd = [x[3], x[4], x[5], 0.0]
        m = dynamics.mass_matrix(q, p)[:3, :3]
        return np.linalg.solve(m, -dynamics.bias(q, qd, p)[:3])

    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = eps
        a[3:, j] = (qdd(dx) - qdd(-dx)) / (2 * eps)
    poles = np.linalg.eigvals(a)
    # By hand from doc/model.md at theta = 0: common mode c = dL = dR,
    # m_cc = 2 (Mw Rw^2 + Jw + Jm) + Mb Rw^2, m_ct = Rw S1 - 2 Jm, m_tt = S2 + 2 Jm
    # (S1 = sum m_i r_i, S2 = sum (J_i + m_i r_i^2)), stiffness g S1 on theta:
    # lambda^2 = g S1 / (m_tt - m_ct^2 / m_cc).
    parts = p.body_parts(payload)
    s1 = sum(m * r for m, r, _, _, _ in parts)
    s2 = sum(j + m * r * r for m, r, j, _, _ in parts)
    mb = sum(m for m, _, _, _, _ in parts)
    rw, jm = p.wheel_radius, p.motor_rotor_inertia
    m_cc = 2 * (p.wheel_mass * rw ** 2 + p.wheel_spin_inertia + jm) + mb * rw ** 2
    m_ct = rw * s1 - 2 * jm
    m_tt = s2 + 2 * jm
    lam = math.sqrt(p.gravity * s1 / (m_tt - m_ct ** 2 / m_cc))
    assert max(poles.real) == pytest.approx(lam, rel=1e-6)
    assert min(poles.real) == pytest.approx(-lam, rel=1e-6)
    # The other four are the rigid-body zeros (rolling and yaw: free integrators).
    assert np.sum(np.abs(poles) < 1e-4) == 4
