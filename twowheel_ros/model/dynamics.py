"""
Rigid-body dynamics of the vehicle: M(q) qdd + h(q, qd) = tau, and the energy T + V.

q = [dL, dR, theta, Q] (absolute wheel angles in rad, tilt in rad positive leaning
forward, payload stroke in m), qd their rates. The closed form lives in
`dynamics_generated` (written by tools/derive_dynamics.py from the energies of
doc/model.md); this module turns a `VehicleParams` into the handful of
aggregated constants that form needs and wraps it for plain-array callers.
"""

import functools
import math

import numpy as np

from twowheel_ros.model.dynamics_generated import energy_terms
from twowheel_ros.model.dynamics_generated import mass_and_bias
from twowheel_ros.model.dynamics_generated import mass_bias_constants

# Index of each generalised coordinate in q.
DL = 0
DR = 1
THETA = 2
PAYLOAD = 3

# Upper-triangle order of the ten entries `mass_and_bias` returns.
_M_ENTRIES = ((0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))


@functools.lru_cache(maxsize=64)
def aggregate_constants(params):
    """
    Return the constants tuple k of the generated code for `params`.

    k = (Rw, H, Mw, Jw, Jwz, Jm, g, Mb, Mm, a1, a2, b1, Jp, Jz) with Mb the body mass,
    Mm = Mu + M the mass the actuator slides, a1 = sum m_i r_i and a2 = sum m_i r_i^2
    at Q = 0, b1 = the moving parts' sum m_i r_i at Q = 0, and Jp, Jz the summed pitch
    and yaw inertias of the body parts (doc/model.md's table).
    """
    parts = params.body_parts(0.0)
    mb = sum(m for m, _, _, _, _ in parts)
    mm = sum(m for m, _, _, _, moves in parts if moves)
    a1 = sum(m * r for m, r, _, _, _ in parts)
    a2 = sum(m * r * r for m, r, _, _, _ in parts)
    b1 = sum(m * r for m, r, _, _, moves in parts if moves)
    jp = sum(j for _, _, j, _, _ in parts)
    jz = sum(jz for _, _, _, jz, _ in parts)
    return (params.wheel_radius, params.wheel_track, params.wheel_mass,
            params.wheel_spin_inertia, params.wheel_diametral_inertia,
            params.motor_rotor_inertia, params.gravity, mb, mm, a1, a2, b1, jp, jz)


@functools.lru_cache(maxsize=64)
def folded_constants(params):
    """Return the constants tuple `mass_and_bias` takes for `params` (folded once)."""
    return mass_bias_constants(aggregate_constants(params))


def _state(q, qd=None):
    qv = [float(v) for v in q]
    if len(qv) != 4:
        raise ValueError(f'q must have 4 entries [dL, dR, theta, Q], got {len(qv)}')
    if qd is None:
        return qv, None
    qdv = [float(v) for v in qd]
    if len(qdv) != 4:
        raise ValueError(f'qd must have 4 entries, got {len(qdv)}')
    return qv, qdv


def mass_matrix(q, params):
    """Return the 4x4 mass matrix M(q) (kg m^2, kg m, kg by entry) as a numpy array."""
    qv, _ = _state(q)
    out = mass_and_bias(math.sin(qv[2]), math.cos(qv[2]), qv[3], 0.0, 0.0, 0.0, 0.0,
                        folded_constants(params))
    mass = np.empty((4, 4))
    for value, (j, k) in zip(out[:10], _M_ENTRIES):
        mass[j, k] = value
        mass[k, j] = value
    return mass


def bias(q, qd, params):
    """Return h(q, qd): Coriolis, centrifugal and gravity terms (N m, N m, N m, N)."""
    qv, qdv = _state(q, qd)
    out = mass_and_bias(math.sin(qv[2]), math.cos(qv[2]), qv[3], qdv[0], qdv[1], qdv[2],
                        qdv[3], folded_constants(params))
    return np.array(out[10:])


def energy(q, qd, params):
    """Return the total mechanical energy T + V (J), potential zero at the axle height."""
    qv, qdv = _state(q, qd)
    return float(energy_terms(math.sin(qv[2]), math.cos(qv[2]), qv[3], qdv[0], qdv[1],
                              qdv[2], qdv[3], aggregate_constants(params)))


def accelerations(q, qd, tau, params):
    """Return qdd = M(q)^-1 (tau - h(q, qd)) for the unconstrained 4-DOF system."""
    mass = mass_matrix(q, params)
    rhs = np.asarray(tau, dtype=float) - bias(q, qd, params)
    return np.linalg.solve(mass, rhs)


def conjugate_wheel_momenta(q, qd, params):
    """Return the wheels' conjugate momenta (rows dL and dR of M qd), N m s."""
    mass = mass_matrix(q, params)
    return mass[:2] @ np.asarray(qd, dtype=float)
