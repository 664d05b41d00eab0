"""
Linear model of the vehicle about upright at a fixed payload stroke Q.

Coordinates (Q frozen, Q' = 0): the common (pitch) mode holds the mean absolute wheel
angle c = (dL + dR) / 2 and the tilt theta, driven by the common voltage
u_c = (V_L + V_R) / 2; the differential (yaw) mode holds w = (dR - dL) / 2, driven by
u_d = (V_R - V_L) / 2. At upright the two modes decouple exactly.

The motor enters as a voltage source with back-EMF and viscous friction,
tau = Kt / Ra (V - Ke w_rel) - b w_rel; the Coulomb friction is deliberately left out
(doc/model.md: linearising it gives gains that fail on the plant). Two derivations are kept:
`upright_model` is analytic from the energies of doc/model.md; `upright_model_fd` takes
finite differences of `dynamics.mass_matrix` / `dynamics.bias` and `forces.motor_torque`,
and the tests check that they agree.
"""

import dataclasses
import math

import numpy as np
import scipy.linalg

# Finite-difference step for the numerical linearisation (rad, rad/s).
_FD_STEP = 1e-6


@dataclasses.dataclass(frozen=True)
class ModeModel:
    """
    Continuous linear model x' = A x + B u of one mode.

    Common mode: x = [c_rad, theta_rad, c_rate, theta_rate], u = u_c (V).
    Differential mode: x = [w_rad, w_rate], u = u_d (V). The lower half of A and B
    gives the mode's accelerations.
    """

    a: np.ndarray
    b: np.ndarray
    name: str


@dataclasses.dataclass(frozen=True)
class UprightModel:
    """Both modes of the upright linearisation at payload stroke `payload_q_m`."""

    payload_q_m: float
    common: ModeModel
    differential: ModeModel
    # 3x3 mass, stiffness and damping matrices and 3x2 input matrix over [dL, dR, theta].
    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    input_matrix: np.ndarray

    def open_loop_poles(self):
        """Return the eigenvalues of the common-mode A (rad/s)."""
        return np.linalg.eigvals(self.common.a)


def _check_q(params, payload_q_m):
    q = float(payload_q_m)
    if not math.isfinite(q) or q < -1e-9 or q > params.actuator_stroke + 1e-9:
        raise ValueError(f'payload_q_m must be within the stroke [0, {params.actuator_stroke}] '
                         f'm, got {payload_q_m}')
    return min(max(q, 0.0), params.actuator_stroke)


def motor_gains(params):
    """Return (volts-to-torque Kt/Ra in N m/V, total damping Kt Ke/Ra + b in N m s/rad)."""
    kt = params.motor_torque_constant
    ra = params.motor_resistance
    return kt / ra, kt * params.motor_back_emf_constant / ra + params.motor_viscous_friction


def friction_volts(params):
    """Return the voltage that cancels the Coulomb friction torque at the shaft, V."""
    return params.motor_coulomb_friction * params.motor_resistance / params.motor_torque_constant


def _modal_from_matrices(mass, stiff, damp, inp):
    # q = T p with p = [c, w, theta]; V = Tu [u_c, u_d].
    t = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    tu = np.array([[1.0, -1.0], [1.0, 1.0]])
    mp = t.T @ mass @ t
    kp = t.T @ stiff @ t
    dp = t.T @ damp @ t
    bp = t.T @ inp @ tu
    common_idx = [0, 2]
    diff_idx = [1]

    def mode(idx, col, name):
        m = mp[np.ix_(idx, idx)]
        k = kp[np.ix_(idx, idx)]
        d = dp[np.ix_(idx, idx)]
        bb = bp[idx, col]
        n = len(idx)
        minv = np.linalg.inv(m)
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -minv @ k
        a[n:, n:] = -minv @ d
        b = np.zeros((2 * n, 1))
        b[n:, 0] = minv @ bb
        return ModeModel(a=a, b=b, name=name)

    return mode(common_idx, 0, 'common'), mode(diff_idx, 1, 'differential')


def upright_model(params, payload_q_m):
    """Linearise analytically about upright at stroke `payload_q_m` (m)."""
    q = _check_q(params, payload_q_m)
    parts = params.body_parts(q)
    mb = sum(p[0] for p in parts)
    s1 = sum(p[0] * p[1] for p in parts)
    s2 = sum(p[2] + p[0] * p[1] ** 2 for p in parts)
    jz = sum(p[3] for p in parts)
    rw = params.wheel_radius
    h = params.wheel_track
    jm = params.motor_rotor_inertia
    yaw = (2.0 * params.wheel_diametral_inertia + jz) * rw ** 2 / h ** 2
    m_ll = params.wheel_mass * rw ** 2 + params.wheel_spin_inertia + jm + mb * rw ** 2 / 4.0 + yaw
    m_lr = mb * rw ** 2 / 4.0 - yaw
    m_lt = rw / 2.0 * s1 - jm
    mass = np.array([[m_ll, m_lr, m_lt], [m_lr, m_ll, m_lt], [m_lt, m_lt, s2 + 2.0 * jm]])
    stiff = np.zeros((3, 3))
    stiff[2, 2] = -params.gravity * s1
    kv, cm = motor_gains(params)
    # Motor damping acts on the relative rate w_k = dk' - theta'; +tau on dk, -tau on theta.
    damp = np.zeros((3, 3))
    for k in (0, 1):
        e = np.zeros(3)
        e[k] = 1.0
        e[2] = -1.0
        damp += cm * np.outer(e, e)
    # Viscous yaw scrub: M_fg = cv phi', phi' = Rw (dR' - dL') / H.
    g_yaw = np.array([-rw / h, rw / h, 0.0])
    damp += params.yaw_viscous * np.outer(g_yaw, g_yaw)
    inp = np.array([[kv, 0.0], [0.0, kv], [-kv, -kv]])
    common, diff = _modal_from_matrices(mass, stiff, damp, inp)
    return UprightModel(payload_q_m=q, common=common, differential=diff, mass=mass,
                        stiffness=stiff, damping=damp, input_matrix=inp)


def upright_model_fd(params, payload_q_m):
    """
    Linearise numerically from `dynamics` and `forces` about upright at stroke Q (m).

    Coulomb friction is switched off (`friction=False`); yaw scrub and the Q row are not
    part of the pitch/yaw design model (Q is held), so only the viscous yaw scrub of the
    analytic model is added back for comparison.
    """
    from twowheel_ros.model import dynamics
    from twowheel_ros.model import forces
    q = _check_q(params, payload_q_m)
    q0 = np.array([0.0, 0.0, 0.0, q])
    qd0 = np.zeros(4)
    mass = np.asarray(dynamics.mass_matrix(q0, params), dtype=float)[:3, :3]

    def gen_force(qv, qdv, volts):
        tau = np.zeros(3)
        for k in (0, 1):
            w = qdv[k] - qdv[2]
            torque, _ = forces.motor_torque(volts[k], w, params, friction=False)
            tau[k] += torque
            tau[2] -= torque
        h = np.asarray(dynamics.bias(qv, qdv, params), dtype=float)[:3]
        return tau - h

    base = gen_force(q0, qd0, (0.0, 0.0))
    stiff = np.zeros((3, 3))
    damp = np.zeros((3, 3))
    for j in range(3):
        dq = np.zeros(4)
        dq[j] = _FD_STEP
        stiff[:, j] = -(gen_force(q0 + dq, qd0, (0.0, 0.0))
                        - gen_force(q0 - dq, qd0, (0.0, 0.0))) / (2 * _FD_STEP)
        damp[:, j] = -(gen_force(q0, qd0 + dq, (0.0, 0.0))
                       - gen_force(q0, qd0 - dq, (0.0, 0.0))) / (2 * _FD_STEP)
    inp = np.zeros((3, 2))
    for k in (0, 1):
        volts = [0.0, 0.0]
        volts[k] = 1.0
        inp[:, k] = gen_force(q0, qd0, volts) - base
    rw = params.wheel_radius
    h = params.wheel_track
    g_yaw = np.array([-rw / h, rw / h, 0.0])
    damp += params.yaw_viscous * np.outer(g_yaw, g_yaw)
    common, diff = _modal_from_matrices(mass, stiff, damp, inp)
    return UprightModel(payload_q_m=q, common=common, differential=diff, mass=mass,
                        stiffness=stiff, damping=damp, input_matrix=inp)


def discretise(a, b, period_s):
    """Return (Phi, Gamma) of x' = A x + B u under a zero-order hold of `period_s`."""
    if not period_s > 0.0:
        raise ValueError(f'period_s must be positive, got {period_s}')
    n = a.shape[0]
    m = b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = scipy.linalg.expm(big * period_s)
    return e[:n, :n], e[:n, n:]


def with_voltage_state(mode):
    """
    Augment a mode with its voltage as a state and the voltage rate (V/s) as input.

    This is how the MD25 ramp enters the design: the controller commands how fast the
    voltage moves, and a weight on that rate keeps it inside the ramp limit.
    """
    n = mode.a.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = mode.a
    a[:n, n:] = mode.b
    b = np.zeros((n + 1, 1))
    b[n, 0] = 1.0
    return a, b
