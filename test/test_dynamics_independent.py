"""
Independent check of twowheel_ros.model.dynamics against a fresh derivation of doc/model.md.

The reference model is derived here with sympy, straight from the energies of
doc/model.md (section "Energies"), without using the shipped
derivation: the body parts of the table with their v_i^2 and T_i as written, the
wheels, Jwz phi'^2, the motor rotors at the relative rates (dk' - th'), and
V = g cos th sum m_i r_i. Lagrange's equations give M(q) qdd + h(q, qd) = tau with

    M = d2T/dqd2,
    h_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) qd_j qd_k + dV/dq_i.

The parameters come from vehicle files written by the test with random valid values
(payload mass and stroke varied), loaded by load_vehicle_params, and compared with
the shipped functions at random states, large tilts and moving payload included.
"""

import functools
import math

import numpy as np
import pytest
import sympy as sp
import yaml

from twowheel_ros.model import dynamics  # noqa: I100
from twowheel_ros.model.vehicle import load_vehicle_params

RTOL = 1e-9

# Parameter symbols in the order the lambdified functions take them.
_PARAM_NAMES = (
    'Rw', 'H', 'Mw', 'Jw', 'Jwz', 'Jm', 'g',
    'Mc', 'Lc', 'Jc', 'Jcz',
    'Ml', 'Ll', 'Jl', 'Jlz',
    'Ma', 'Ja', 'Jaz',
    'Mu', 'Lu', 'Ju', 'Juz',
    'M', 'JM', 'JMz',
)


def _param_vector(p):
    """Return the doc/model.md symbols of `p` in the order of _PARAM_NAMES."""
    return (
        p.wheel_radius, p.wheel_track, p.wheel_mass, p.wheel_spin_inertia,
        p.wheel_diametral_inertia, p.motor_rotor_inertia, p.gravity,
        p.chassis_mass, p.chassis_com_height, p.chassis_pitch_inertia,
        p.chassis_axial_inertia,
        p.lower_mass, p.lower_half_length, p.lower_pitch_inertia, p.lower_axial_inertia,
        p.actuator_mass, p.actuator_pitch_inertia, p.actuator_axial_inertia,
        p.upper_mass, p.upper_half_length, p.upper_pitch_inertia, p.upper_axial_inertia,
        p.payload_mass, p.payload_pitch_inertia, p.payload_axial_inertia,
    )


@functools.lru_cache(maxsize=None)
def _reference():
    """Derive M, h and T + V from doc/model.md once and lambdify them."""
    sym = dict(zip(_PARAM_NAMES, sp.symbols(_PARAM_NAMES, real=True)))
    q = sp.symbols('dL dR th Q', real=True)
    qd = sp.symbols('dLd dRd thd Qd', real=True)
    _, _, th, big_q = q
    dld, drd, thd, qdd = qd
    rw = sym['Rw']
    ll = sym['Ll']
    lu = sym['Lu']
    sd = rw * (dld + drd) / 2
    phid = rw * (drd - dld) / sym['H']
    # (mass, r, r', pitch inertia, axial inertia) as in the table of doc/model.md.
    parts = (
        (sym['Mc'], sym['Lc'], 0, sym['Jc'], sym['Jcz']),
        (sym['Ml'], ll, 0, sym['Jl'], sym['Jlz']),
        (sym['Ma'], 2 * ll, 0, sym['Ja'], sym['Jaz']),
        (sym['Mu'], 2 * ll + lu + big_q, qdd, sym['Ju'], sym['Juz']),
        (sym['M'], 2 * ll + 2 * lu + big_q, qdd, sym['JM'], sym['JMz']),
    )
    sin = sp.sin(th)
    cos = sp.cos(th)
    # T as a sum of weight * (linear form in qd)^2, term by term as doc/model.md writes it.
    squares = [
        (sym['Mw'] * rw ** 2 / 2, dld), (sym['Mw'] * rw ** 2 / 2, drd),
        (sym['Jw'] / 2, dld), (sym['Jw'] / 2, drd),
        (sym['Jwz'], phid),
        (sym['Jm'] / 2, dld - thd), (sym['Jm'] / 2, drd - thd),
    ]
    potential = 0
    for mass, r, rd, pitch, axial in parts:
        squares += [
            (mass / 2, sd + rd * sin + r * thd * cos),
            (mass / 2, phid * r * sin),
            (mass / 2, rd * cos - r * thd * sin),
            (pitch / 2, thd),
            ((pitch * sin ** 2 + axial * cos ** 2) / 2, phid),
        ]
        potential += sym['g'] * cos * mass * r
    kinetic = sum(weight * form ** 2 for weight, form in squares)
    # d2/dqd2 of w (a . qd)^2 is 2 w a a^T: the Hessian of T without expanding it.
    mass_matrix = sp.zeros(4, 4)
    for weight, form in squares:
        grad = sp.Matrix([sp.diff(form, v) for v in qd])
        mass_matrix += 2 * weight * grad * grad.T
    mass_matrix = mass_matrix.applyfunc(sp.expand)
    # L does not depend on dL, dR: only dM/dth and dM/dQ enter h.
    assert not mass_matrix.free_symbols & (set(q[:2]) | set(qd))
    qd_col = sp.Matrix(qd)
    dm = [sp.zeros(4, 4), sp.zeros(4, 4)] + [mass_matrix.diff(v) for v in q[2:]]
    mdot = sum((dm[k] * qd[k] for k in (2, 3)), sp.zeros(4, 4))
    half_grad = sp.Matrix([(qd_col.T * dm[i] * qd_col)[0] / 2 for i in range(4)])
    grav = sp.Matrix([sp.diff(potential, v) for v in q])
    bias = mdot * qd_col - half_grad + grav
    args = (q, qd, tuple(sym[name] for name in _PARAM_NAMES))
    return (
        sp.lambdify(args, mass_matrix, 'numpy', cse=True),
        sp.lambdify(args, bias, 'numpy', cse=True),
        sp.lambdify(args, kinetic + potential, 'numpy', cse=True),
    )


def ref_mass_matrix(q, p):
    """Return the reference M(q) (4x4)."""
    return np.array(_reference()[0](tuple(q), (0.0,) * 4, _param_vector(p)), dtype=float)


def ref_bias(q, qd, p):
    """Return the reference h(q, qd) (4,)."""
    return np.array(_reference()[1](tuple(q), tuple(qd), _param_vector(p)),
                    dtype=float).reshape(4)


def ref_energy(q, qd, p):
    """Return the reference T + V, J."""
    return float(_reference()[2](tuple(q), tuple(qd), _param_vector(p)))


def _parts(p, q_m):
    """Return (mass, r, pitch inertia) of the body parts from the doc/model.md table."""
    ll = p.lower_half_length
    lu = p.upper_half_length
    return (
        (p.chassis_mass, p.chassis_com_height, p.chassis_pitch_inertia),
        (p.lower_mass, ll, p.lower_pitch_inertia),
        (p.actuator_mass, 2 * ll, p.actuator_pitch_inertia),
        (p.upper_mass, 2 * ll + lu + q_m, p.upper_pitch_inertia),
        (p.payload_mass, 2 * ll + 2 * lu + q_m, p.payload_pitch_inertia),
    )


def _random_vehicle_dict(rng, payload_mass_kg, stroke_m):
    """Return a vehicle file dict in the doc/model.md schema with random valid values."""
    def u(low, high):
        return float(rng.uniform(low, high))

    rw = u(0.03, 0.08)
    return {
        'wheel': {'radius': rw, 'track': u(0.12, 0.35), 'mass': u(0.05, 0.4),
                  'spin_inertia': u(5e-5, 5e-4), 'diametral_inertia': u(2e-5, 3e-4),
                  'encoder_counts_per_rev': 360},
        'motor': {'resistance': u(2.0, 10.0), 'torque_constant': u(0.1, 0.8),
                  'back_emf_constant': u(0.1, 0.8), 'rotor_inertia': u(1e-4, 8e-4),
                  'viscous_friction': u(0.0, 2e-3), 'coulomb_friction': u(0.0, 0.1),
                  'battery_voltage': u(6.0, 24.0)},
        'chassis': {'mass': u(0.5, 2.5), 'com_height': u(0.005, 0.08),
                    'pitch_inertia': u(5e-4, 5e-3), 'axial_inertia': u(5e-4, 5e-3)},
        'lower': {'mass': u(0.1, 1.0), 'half_length': u(0.03, 0.15),
                  'pitch_inertia': u(1e-4, 2e-3), 'axial_inertia': u(1e-4, 2e-3)},
        'actuator': {'mass': u(0.05, 0.4), 'pitch_inertia': u(5e-6, 1e-4),
                     'axial_inertia': u(5e-6, 1e-4), 'stroke': stroke_m,
                     'thrust_limit': u(5.0, 30.0), 'lead': u(5e-4, 3e-3),
                     'steps_per_rev': int(rng.integers(24, 400)),
                     'max_step_rate': u(100.0, 1000.0)},
        'upper': {'mass': u(0.05, 0.6), 'half_length': u(0.02, 0.12),
                  'pitch_inertia': u(5e-5, 5e-4), 'axial_inertia': u(5e-6, 1e-4)},
        'payload': {'mass': payload_mass_kg, 'pitch_inertia': u(5e-5, 1e-3),
                    'axial_inertia': u(5e-5, 1e-3)},
        'ground': {'gravity': u(9.7, 9.9), 'yaw_viscous': u(0.0, 0.05),
                   'yaw_coulomb': u(0.0, 0.05)},
        'aux_wheels': {'radius': u(0.2, 0.8) * rw, 'horizontal_offset': u(0.05, 0.2),
                       'vertical_offset': u(-0.02, 0.02)},
        'imu': {'height': u(0.02, 0.3)},
    }


# (seed, payload mass kg, stroke m): light, default-like, heavy payloads; short and full strokes.
_VEHICLES = (
    (1, 0.05, 0.048),
    (2, 0.5, 0.048),
    (3, 1.3, 0.030),
    (4, 2.5, 0.010),
    (5, 0.8, 0.002),
)


@pytest.fixture(scope='module')
def vehicles(tmp_path_factory):
    """Write the random vehicle files and load them through load_vehicle_params."""
    folder = tmp_path_factory.mktemp('vehicles')
    loaded = []
    for seed, payload_kg, stroke_m in _VEHICLES:
        data = _random_vehicle_dict(np.random.default_rng(seed), payload_kg, stroke_m)
        path = folder / f'vehicle_{seed}.yaml'
        path.write_text(yaml.safe_dump(data), encoding='utf-8')
        p = load_vehicle_params(path)
        assert p.payload_mass == payload_kg
        assert p.actuator_stroke == stroke_m
        loaded.append(p)
    return loaded


def _random_states(rng, p, count):
    """Yield (q, qd) with tilts over the whole circle and the payload anywhere in its stroke."""
    for index in range(count):
        q = np.array([rng.uniform(-20.0, 20.0), rng.uniform(-20.0, 20.0),
                      rng.uniform(-math.pi, math.pi), rng.uniform(0.0, p.actuator_stroke)])
        if index == 0:
            q[2] = 0.0
        elif index == 1:
            q[2] = 0.5 * math.pi
        qd = rng.uniform(-8.0, 8.0, size=4)
        qd[3] = rng.uniform(-0.05, 0.05)
        yield q, qd


def _assert_close(actual, expected, what):
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f'{what}: shape {actual.shape} != {expected.shape}'
    # Entries that cancel to zero are compared against the scale of the whole array.
    scale = max(float(np.max(np.abs(expected))), 1e-300)
    err = np.abs(actual - expected)
    bad = np.argwhere(err > RTOL * np.maximum(np.abs(expected), scale * 1e-3))
    assert bad.size == 0, (
        f'{what}: entries {bad.tolist()} differ; shipped\n{actual}\nreference\n{expected}')


def test_reference_reproduces_the_spec_structure(vehicles):
    """Check the derivation itself against the structural facts listed in doc/model.md."""
    for p in vehicles:
        q = np.array([0.3, -1.0, 0.7, 0.5 * p.actuator_stroke])
        m = ref_mass_matrix(q, p)
        parts = _parts(p, q[3])
        sum_mr = sum(mass * r for mass, r, _ in parts)
        rw = p.wheel_radius
        jm = p.motor_rotor_inertia
        assert m[0, 3] == pytest.approx(rw / 2 * (p.upper_mass + p.payload_mass)
                                        * math.sin(q[2]), rel=1e-12)
        assert m[0, 2] == pytest.approx(rw / 2 * math.cos(q[2]) * sum_mr - jm, rel=1e-12)
        # The reference M carries all of the T written in doc/model.md (T = qd^T M qd / 2).
        qd = np.array([1.5, -0.7, 2.2, 0.03])
        potential = p.gravity * math.cos(q[2]) * sum_mr
        assert ref_energy(q, qd, p) == pytest.approx(qd @ m @ qd / 2 + potential, rel=1e-12)


def test_mass_matrix_matches_the_derivation(vehicles):
    """Compare every entry of M(q) at random states with the reference."""
    rng = np.random.default_rng(11)
    for p in vehicles:
        for q, _ in _random_states(rng, p, 25):
            _assert_close(dynamics.mass_matrix(q, p), ref_mass_matrix(q, p),
                          f'mass_matrix at q={q.tolist()} ({p.source})')


def test_bias_matches_the_derivation(vehicles):
    """Compare h(q, qd) (Coriolis, centrifugal, gravity) at random states with the reference."""
    rng = np.random.default_rng(12)
    for p in vehicles:
        for q, qd in _random_states(rng, p, 25):
            _assert_close(dynamics.bias(q, qd, p), ref_bias(q, qd, p),
                          f'bias at q={q.tolist()}, qd={qd.tolist()} ({p.source})')


def test_bias_at_rest_is_gravity_alone(vehicles):
    """Check h(q, 0) = dV/dq with V = g cos th sum m_i r_i (no velocity terms leak in)."""
    for p in vehicles:
        for theta in (-2.5, -0.4, 0.0, 0.9, 3.0):
            q = np.array([1.0, -2.0, theta, 0.3 * p.actuator_stroke])
            sum_mr = sum(mass * r for mass, r, _ in _parts(p, q[3]))
            g = p.gravity
            expected = np.array([0.0, 0.0, -g * math.sin(theta) * sum_mr,
                                 g * math.cos(theta) * (p.upper_mass + p.payload_mass)])
            got = np.asarray(dynamics.bias(q, np.zeros(4), p), dtype=float)
            np.testing.assert_allclose(got, expected, rtol=RTOL, atol=1e-12 * g * sum_mr)


def test_energy_matches_the_derivation(vehicles):
    """Compare T + V at random states with the reference."""
    rng = np.random.default_rng(13)
    for p in vehicles:
        for q, qd in _random_states(rng, p, 25):
            got = float(dynamics.energy(q, qd, p))
            expected = ref_energy(q, qd, p)
            assert got == pytest.approx(expected, rel=RTOL, abs=1e-12), (
                f'energy at q={q.tolist()}, qd={qd.tolist()} ({p.source})')


def test_mass_matrix_structure(vehicles):
    """Check the structural facts of doc/model.md on the shipped M(q)."""
    rng = np.random.default_rng(14)
    for p in vehicles:
        rw = p.wheel_radius
        jm = p.motor_rotor_inertia
        mu_m = p.upper_mass + p.payload_mass
        for q, _ in _random_states(rng, p, 10):
            m = np.asarray(dynamics.mass_matrix(q, p), dtype=float)
            th = q[2]
            parts = _parts(p, q[3])
            sum_mr = sum(mass * r for mass, r, _ in parts)
            sum_j = sum(pitch + mass * r ** 2 for mass, r, pitch in parts)
            np.testing.assert_allclose(m, m.T, rtol=0.0, atol=1e-15 * np.max(np.abs(m)))
            assert np.all(np.linalg.eigvalsh(m) > 0.0), f'M not positive definite at {q}'
            for wheel in (0, 1):
                assert m[wheel, 3] == pytest.approx(rw / 2 * mu_m * math.sin(th),
                                                    rel=RTOL, abs=1e-15)
                assert m[wheel, 2] == pytest.approx(rw / 2 * math.cos(th) * sum_mr - jm,
                                                    rel=RTOL, abs=1e-15)
            assert m[2, 3] == pytest.approx(0.0, abs=1e-15)
            assert m[2, 2] == pytest.approx(sum_j + 2 * jm, rel=RTOL)
            assert m[3, 3] == pytest.approx(mu_m, rel=RTOL)
            # L does not depend on the wheel angles themselves.
            shifted = q + np.array([3.7, -5.1, 0.0, 0.0])
            np.testing.assert_array_equal(dynamics.mass_matrix(shifted, p), m)


def _accel(q, qd, p):
    """Return the free (tau = 0) acceleration of the shipped model."""
    return np.linalg.solve(dynamics.mass_matrix(q, p), -np.asarray(dynamics.bias(q, qd, p)))


def test_free_motion_conserves_energy_and_wheel_momenta(vehicles):
    """Integrate the shipped model with no input: T + V and rows dL, dR of M qd stay constant."""
    dt_s = 2e-4
    for p in vehicles[:3]:
        q = np.array([0.0, 0.0, 1.2, 0.4 * p.actuator_stroke])
        qd = np.array([2.0, -1.0, 0.5, 0.0])
        e0 = dynamics.energy(q, qd, p)
        p0 = (dynamics.mass_matrix(q, p) @ qd)[:2]
        # Q is free here (no actuator force), so the payload falls: that exercises Q'.
        for _ in range(500):
            k1q, k1v = qd, _accel(q, qd, p)
            k2q, k2v = qd + dt_s / 2 * k1v, _accel(q + dt_s / 2 * k1q, qd + dt_s / 2 * k1v, p)
            k3q, k3v = qd + dt_s / 2 * k2v, _accel(q + dt_s / 2 * k2q, qd + dt_s / 2 * k2v, p)
            k4q, k4v = qd + dt_s * k3v, _accel(q + dt_s * k3q, qd + dt_s * k3v, p)
            q = q + dt_s / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            qd = qd + dt_s / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        assert abs(q[2] - 1.2) > 1e-3, 'the body did not move: the check would be empty'
        e1 = dynamics.energy(q, qd, p)
        p1 = (dynamics.mass_matrix(q, p) @ qd)[:2]
        assert e1 == pytest.approx(e0, rel=1e-8)
        np.testing.assert_allclose(p1, p0, rtol=1e-8, atol=1e-10)
