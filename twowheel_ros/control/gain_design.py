"""
LQR design of the balance gains, their schedule over Q, and the `twowheel_gains` CLI.

Each mode of `linear_model` is discretised at the control period with the voltage as a
zero-order-hold input, then augmented with the previous voltage as a state and the
voltage rate (V/s) as the design input:

    V_k = V_{k-1} + T r_k,    x_{k+1} = Phi x_k + Gamma V_k

so the weight on r keeps the commanded slew inside the MD25 ramp, and the motor enters
as a voltage source with back-EMF (never as a torque source). Coulomb friction is not
in the design model; the differential (yaw) mode therefore also carries the integral of
its wheel angle, I_{k+1} = I_k + T w_k (rad s), whose gain ki = K_I / K_v removes the
steady yaw error the friction leaves (`controllers.ModalBalanceController`). The
optimal r_k = -K [x_k - x_ss; V_{k-1} - u_ss] is rewritten exactly as the paper's PD
structure followed by a first-order output stage (`controllers` module docstring):
alpha = T K_v, PD gains = K_x / K_v, ki = K_I / K_v.
"""

import argparse
import dataclasses
import math
import sys

import numpy as np
import scipy.linalg
import yaml

from twowheel_ros.control import controllers  # noqa: I100
from twowheel_ros.control import sensing_limit
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.control.loop_params import payload_mass_spec
from twowheel_ros.control.loop_params import schedules_to_params
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.devices.md25.output import RAMP_TICK_S as MD25_TICK_S
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.model import linear_model
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.model.vehicle import load_vehicle_params

# The MD25 applies, between two of its 25 ms ticks, the speed byte it took at the first:
# the applied volts are 0-25 ms older than the newest command. `md25_tick_radius`
# models that exactly; DELAY_MARGIN_S is a pure output delay beyond the board's worst
# case, as a robustness margin, in whole control periods (`delay_margin_steps`).
DELAY_MARGIN_S = 0.035
# Payload masses (x the vehicle file's) over which the gains must keep that margin with
# the true state; through a tilt filter built on the design mass the range is narrower
# (`filter_mass_range`), which is why the loop is told its payload (payload_mass_kg).
MASS_SCALES = (0.5, 1.0, 1.5)


def delay_margin_steps(period_s=CONTROL_PERIOD_S):
    """Return DELAY_MARGIN_S in control periods of `period_s`, rounded up."""
    return int(math.ceil(DELAY_MARGIN_S / period_s - 1e-9))


# The margin at the default period.
DELAY_MARGIN_STEPS = delay_margin_steps()


@dataclasses.dataclass(frozen=True)
class DesignWeights:
    """
    Bryson-style LQR weights: the excursion of each quantity that costs 1.

    Angles in rad, rates in rad/s, voltages in V, voltage rate in V/s. The design
    model has neither the MD25's ticks nor the controller's slew limit. These weights
    ask for gentle voltage moves (common rate 15 V/s) and a loose tilt, and keep both
    modes stable with the ticks and with DELAY_MARGIN_STEPS of pure delay, over the
    stroke and payload mass +-50 % with the true state (tested). Tighter weights track
    better on paper but ride the slew limit on the rig (doc/decisions/lqr-weights.md).

    yaw_integral_rad_s weighs the yaw integral state (rad s); a smaller value (a
    stronger integral) loses the delay margin (tested; doc/decisions/yaw-integral.md).
    """

    wheel_rad: float = 0.1
    tilt_rad: float = 0.05
    wheel_rate: float = 0.5
    tilt_rate: float = 0.5
    common_volts: float = 6.0
    common_rate_v_per_s: float = 15.0
    yaw_wheel_rad: float = 0.03
    yaw_wheel_rate: float = 0.4
    diff_volts: float = 6.0
    diff_rate_v_per_s: float = 30.0
    yaw_integral_rad_s: float = 0.006

    def validate(self):
        """Raise ValueError naming a weight that is not positive and finite."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'design weight {f.name} must be positive, got {value!r}')


# The recovery schedule (`controllers.Lqr`): a common-mode design for slower voltage
# moves (5 V/s instead of 15) and a firmer tilt rate (0.2 rad/s instead of 0.5). It
# recovers from tilts where the tracking gains fall but tracks worse, so the law only
# blends to it at a large tilt (doc/decisions/recovery-mode.md).
RECOVERY_WEIGHTS = {'common_rate_v_per_s': 5.0, 'tilt_rate': 0.2}
BLEND_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _dlqr(phi, gam, qmat, rmat):
    p = scipy.linalg.solve_discrete_are(phi, gam, qmat, rmat)
    k = np.linalg.solve(rmat + gam.T @ p @ gam, gam.T @ p @ phi)
    return k


def _augment(phi, gam, period_s):
    n = phi.shape[0]
    phi_z = np.zeros((n + 1, n + 1))
    phi_z[:n, :n] = phi
    phi_z[:n, n:] = gam
    phi_z[n, n] = 1.0
    gam_z = np.zeros((n + 1, 1))
    gam_z[:n, :] = gam * period_s
    gam_z[n, 0] = period_s
    return phi_z, gam_z


def _integrate_first(phi, period_s):
    """
    Return phi with an integrator of its first state appended: I_{k+1} = I_k + T x0_k.

    This is the controller's own sum (rad s), updated after the law used I_k.
    """
    n = phi.shape[0]
    out = np.zeros((n + 1, n + 1))
    out[:n, :n] = phi
    out[n, 0] = period_s
    out[n, n] = 1.0
    return out


def steady_state_common(mode):
    """Return (tilt rad, volts) per rad/s of steady common wheel rate (upright model)."""
    a = mode.a
    b = mode.b
    lhs = np.array([[a[2, 1], b[2, 0]], [a[3, 1], b[3, 0]]])
    rhs = -a[2:, 2]
    tilt, volts = np.linalg.solve(lhs, rhs)
    return float(tilt), float(volts)


def accel_feedforward_common(mode):
    """
    Return (tilt rad, volts) per rad/s^2 of common wheel acceleration (upright model).

    The lean and the voltage that hold the body's tilt still (theta'' = 0) while the
    wheels accelerate: the rest of the feedforward the rate terms leave out.
    """
    a = mode.a
    b = mode.b
    lhs = np.array([[a[2, 1], b[2, 0]], [a[3, 1], b[3, 0]]])
    tilt, volts = np.linalg.solve(lhs, np.array([1.0, 0.0]))
    return float(tilt), float(volts)


# Orders of the common wheel angle's derivatives the motion feedforward uses (from the
# acceleration on); the series converges below the pitch mode's real pole (6 rad/s at
# Q = 0), and at the 0.5 Hz a forward sweep reaches its fourth-order term is a quarter
# of the second's.
FEEDFORWARD_ORDERS = (2, 3, 4)


def motion_feedforward_common(mode, orders=FEEDFORWARD_ORDERS):
    """
    Return (tilt rad, volts) per unit of each derivative of the common wheel angle.

    The exact lean and voltage that carry the linear pitch mode along a common wheel
    trajectory c(t), as the low-frequency series theta = sum t_n c^(n),
    V = sum v_n c^(n) of the transfer functions c -> theta and c -> V that the mode's
    two rows give. Returns two arrays over `orders`; order 1 (the steady rate) is
    `steady_state_common`, order 2 `accel_feedforward_common`.
    """
    a = mode.a
    b = mode.b[:, 0]
    # Rows c'' and theta'' of the mode, in s, with theta and V unknown:
    # (a21 + a23 s) th + b2 V = (s^2 - a22 s) c;  (a31 + a33 s - s^2) th + b3 V = -a32 s c.
    poly = np.polynomial.polynomial
    th_wheel, th_tilt = [a[2, 1], a[2, 3]], [a[3, 1], a[3, 3], -1.0]
    rhs_wheel, rhs_tilt = [0.0, -a[2, 2], 1.0], [0.0, -a[3, 2]]
    det = poly.polysub(poly.polymul(th_wheel, [b[3]]), poly.polymul([b[2]], th_tilt))
    th_num = poly.polysub(poly.polymul(rhs_wheel, [b[3]]), poly.polymul([b[2]], rhs_tilt))
    v_num = poly.polysub(poly.polymul(th_wheel, rhs_tilt), poly.polymul(rhs_wheel, th_tilt))
    n = max(orders) + 1
    tilt = _series(th_num, det, n)
    volts = _series(v_num, det, n)
    return (np.array([tilt[k] for k in orders]), np.array([volts[k] for k in orders]))


def _series(num, den, n):
    """Return the first n Taylor coefficients (in s) of num(s) / den(s)."""
    num = list(num) + [0.0] * n
    den = list(den) + [0.0] * n
    out = []
    for k in range(n):
        out.append((num[k] - sum(out[j] * den[k - j] for j in range(k))) / den[0])
    return out


def motion_feedforward_table(params, n_points=9):
    """
    Return the motion feedforward over the stroke: (strokes (n,) m, tilt, volts).

    tilt and volts are (n, len(FEEDFORWARD_ORDERS)): per unit of each derivative.
    """
    q_points = np.linspace(0.0, params.actuator_stroke, int(n_points))
    rows = [motion_feedforward_common(linear_model.upright_model(params, q).common)
            for q in q_points]
    return (q_points, np.array([r[0] for r in rows]), np.array([r[1] for r in rows]))


def steady_state_diff(mode):
    """Return the volts per rad/s of steady differential wheel rate."""
    return float(-mode.a[1, 1] / mode.b[1, 0])


def design_gains(params, payload_q_m, weights=None, period_s=CONTROL_PERIOD_S):
    """
    Return the LQR ControllerGains at stroke Q (m) and the closed-loop poles.

    The poles are those of the augmented design models (common, differential), as
    z-plane eigenvalues.
    """
    weights = weights if weights is not None else DesignWeights()
    weights.validate()
    model = linear_model.upright_model(params, payload_q_m)
    phi, gam = linear_model.discretise(model.common.a, model.common.b, period_s)
    phi_z, gam_z = _augment(phi, gam, period_s)
    w = weights
    qc = np.diag([1 / w.wheel_rad ** 2, 1 / w.tilt_rad ** 2, 1 / w.wheel_rate ** 2,
                  1 / w.tilt_rate ** 2, 1 / w.common_volts ** 2])
    rc = np.array([[1 / w.common_rate_v_per_s ** 2]])
    kc = _dlqr(phi_z, gam_z, qc, rc)[0]
    poles_c = np.linalg.eigvals(phi_z - gam_z @ kc[None, :])
    phi_d, gam_d = linear_model.discretise(model.differential.a, model.differential.b,
                                           period_s)
    phi_dz, gam_dz = _augment(_integrate_first(phi_d, period_s),
                              np.vstack([gam_d, [[0.0]]]), period_s)
    qd = np.diag([1 / w.yaw_wheel_rad ** 2, 1 / w.yaw_wheel_rate ** 2,
                  1 / w.yaw_integral_rad_s ** 2, 1 / w.diff_volts ** 2])
    rd = np.array([[1 / w.diff_rate_v_per_s ** 2]])
    kd = _dlqr(phi_dz, gam_dz, qd, rd)[0]
    poles_d = np.linalg.eigvals(phi_dz - gam_dz @ kd[None, :])
    kv_c = kc[4]
    kv_d = kd[3]
    if kv_c <= 0.0 or kv_d <= 0.0:
        raise ValueError(f'LQR design at Q={payload_q_m} m gave a non-positive voltage '
                         f'feedback ({kv_c}, {kv_d}); the weights do not fit this vehicle')
    tilt_ff, volts_ff = steady_state_common(model.common)
    gains = controllers.ControllerGains(
        wheel_common_kp=kc[0] / kv_c,
        wheel_common_kd=kc[2] / kv_c,
        wheel_diff_kp=kd[0] / kv_d,
        wheel_diff_kd=kd[1] / kv_d,
        wheel_diff_ki=kd[2] / kv_d,
        tilt_kp=-kc[1] / kv_c,
        tilt_kd=-kc[3] / kv_c,
        common_alpha=kv_c * period_s,
        diff_alpha=kv_d * period_s,
        common_ff_v_per_rad_s=volts_ff,
        tilt_ff_rad_per_rad_s=tilt_ff,
        diff_ff_v_per_rad_s=steady_state_diff(model.differential),
    )
    return gains, poles_c, poles_d


def design_schedule(params, n_points=7, weights=None, period_s=CONTROL_PERIOD_S):
    """Return a GainSchedule of LQR gains at n_points strokes evenly over [0, stroke]."""
    if int(n_points) < 2:
        raise ValueError(f'a schedule needs at least 2 stroke points, got {n_points}')
    q_points = np.linspace(0.0, params.actuator_stroke, int(n_points))
    gains = [design_gains(params, q, weights, period_s)[0] for q in q_points]
    return controllers.GainSchedule(q_points, gains)


def recovery_weights(weights=None):
    """Return `weights` (default DesignWeights()) with RECOVERY_WEIGHTS applied."""
    base = weights if weights is not None else DesignWeights()
    return dataclasses.replace(base, **RECOVERY_WEIGHTS)


def design_recovery_schedule(params, n_points=7, weights=None, period_s=CONTROL_PERIOD_S):
    """Return the recovery GainSchedule that goes with `design_schedule(..., weights)`."""
    return design_schedule(params, n_points, recovery_weights(weights), period_s)


def blend_schedule(schedule, other, fraction):
    """Return the schedule (1 - f) schedule + f other, point by point."""
    return controllers.GainSchedule(
        schedule.q_points_m, [a.blend(b, fraction) for a, b in zip(schedule.gains, other.gains)])


def _modal_law(params, payload_q_m, gains, period_s, substep_s):
    """
    Return [(phi, gamma, PD row, alpha, integrator row)] for the common and differential mode.

    phi, gamma: the mode discretised at `substep_s`; when the law has a yaw integral
    (ki != 0) the differential state gets I = sum T w (rad s), which the plant
    holds. The PD row maps the state to the law's volts before the output stage (the
    common state is [c, theta, c', theta'], the differential one [w, w'] or
    [w, w', I]); the integrator row (None without one) is I's update per control
    period, I_{k+1} = row . x_k, made at the law's update after the law read I_k.
    """
    model = linear_model.upright_model(params, payload_q_m)
    g = gains
    out = []
    for mode, pd_row, alpha, ki in (
            (model.common, g.common_row(), g.common_alpha, 0.0),
            (model.differential, [-g.wheel_diff_kp, -g.wheel_diff_kd], g.diff_alpha,
             g.wheel_diff_ki)):
        phi, gam = linear_model.discretise(mode.a, mode.b, substep_s)
        row = None
        if ki != 0.0:
            n = phi.shape[0]
            phi = _integrate_first(phi, 0.0)
            gam = np.vstack([gam, [[0.0]]])
            pd_row = pd_row + [-ki]
            row = np.zeros(n + 1)
            row[0] = period_s
            row[n] = 1.0
        out.append((phi, gam, np.array(pd_row), alpha, row))
    return out


def closed_loop_matrices(params, payload_q_m, gains, period_s=CONTROL_PERIOD_S,
                         delay_steps=0):
    """
    Return the z-plane closed-loop matrices (common, differential) of the law.

    The plant is the upright model of `params` at Q (which may differ from the design
    vehicle, to test robustness); the controller is the modal law with `gains`, no
    saturation. `delay_steps` adds whole control periods of pure output delay (a
    robustness margin; `md25_tick_radius` models the MD25's ticks themselves).
    """
    out = []
    modes = _modal_law(params, payload_q_m, gains, period_s, period_s)
    for phi, gam, pd_row, alpha, int_row in modes:
        if int_row is not None:
            # At the control period the integrator's update is part of the plant step.
            phi = phi.copy()
            phi[-1, :] = int_row
        n = phi.shape[0]
        d = int(delay_steps)
        # State z_k = [x_k, V_{k-1}, ..., V_{k-m}], m = max(1, d); the plant gets
        # V_{k-d} (V_k itself when d = 0).
        m = max(1, d)
        size = n + m
        v_row = np.zeros(size)
        v_row[:n] = alpha * pd_row
        v_row[n] = 1.0 - alpha
        applied = v_row if d == 0 else np.eye(size)[n + d - 1]
        a = np.zeros((size, size))
        a[:n, :n] = phi
        a[:n, :] += np.outer(gam[:, 0], applied)
        a[n, :] = v_row
        for i in range(1, m):
            a[n + i, n + i - 1] = 1.0
        out.append(a)
    return out[0], out[1]


def tick_lift_steps(period_s, tick_s=MD25_TICK_S, max_substep_s=1e-3):
    """
    Return (substep s, substeps per period, substeps per tick) for lifting the ticks.

    The substep divides both the control period and the tick (their common divisor,
    split until it is at most `max_substep_s`), so that either may be any multiple of
    it: 10 ms against 25 ms lifts at 1 ms, 12.5 ms at 12.5 / 13 ms.
    """
    # Whole nanoseconds: the periods in use are exact there, and gcd needs integers.
    period_ns = round(period_s * 1e9)
    tick_ns = round(tick_s * 1e9)
    if (period_ns <= 0 or tick_ns <= 0 or abs(period_ns * 1e-9 - period_s) > 1e-12
            or abs(tick_ns * 1e-9 - tick_s) > 1e-12):
        raise ValueError(f'period {period_s} s and tick {tick_s} s must be positive whole '
                         f'nanoseconds')
    common_ns = math.gcd(period_ns, tick_ns)
    split = max(1, math.ceil(common_ns * 1e-9 / max_substep_s - 1e-9))
    return (common_ns * 1e-9 / split, period_ns // common_ns * split,
            tick_ns // common_ns * split)


def md25_tick_radius(params, payload_q_m, gains, period_s=CONTROL_PERIOD_S,
                     tick_s=MD25_TICK_S, max_substep_s=1e-3):
    """
    Return the closed loop's spectral radius per control period with the MD25's ticks.

    The law updates its command every period; the MD25 latches the newest command
    at each tick and applies it until the next (a periodic sample-and-hold that no
    whole-period delay describes). The loop is lifted over the least common multiple
    of the period and the tick (`tick_lift_steps` resolution) for every phase of the
    ticks against the control periods; the result is the worst phase's radius, as
    (common, differential), per control period.
    """
    substep_s, steps, per_tick = tick_lift_steps(period_s, tick_s, max_substep_s)
    span = steps * per_tick // math.gcd(steps, per_tick)
    worst = []
    modes = _modal_law(params, payload_q_m, gains, period_s, substep_s)
    for phi, gam, pd_row, alpha, int_row in modes:
        n = phi.shape[0]
        # State [x, V (the law's output stage), H (the volts the MD25 applies)].
        law = np.eye(n + 2)
        law[n, :] = 0.0
        law[n, :n] = alpha * pd_row
        law[n, n] = 1.0 - alpha
        if int_row is not None:
            law[n - 1, :] = 0.0
            law[n - 1, :n] = int_row
        latch = np.eye(n + 2)
        latch[n + 1, :] = 0.0
        latch[n + 1, n] = 1.0
        plant = np.eye(n + 2)
        plant[:n, :n] = phi
        plant[:n, n + 1] = gam[:, 0]
        radius = 0.0
        # Tick phases that differ by a period or a tick give the same loop, shifted.
        for phase in range(math.gcd(steps, per_tick)):
            m = np.eye(n + 2)
            for k in range(span):
                if k % steps == 0:
                    m = law @ m
                if k % per_tick == phase:
                    m = latch @ m
                m = plant @ m
            radius = max(radius, spectral_radius(m) ** (steps / span))
        worst.append(radius)
    return worst[0], worst[1]


def spectral_radius(matrix):
    """Return max |eigenvalue|."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def worst_radii(params, schedule, mass_scales=MASS_SCALES, q_points=9,
                period_s=CONTROL_PERIOD_S):
    """
    Return each mode's worst closed-loop spectral radius and where it occurs.

    Over `q_points` strokes and the payload masses `mass_scales` (x the vehicle's), each
    with the MD25's ticks (`md25_tick_radius`) and with 0..`delay_margin_steps` periods
    of pure delay: {'common': (radius, what, mass scale, Q m), 'differential': ...},
    what 'ticks' or the delay in periods. Below 1 the law keeps the mode stable with
    that margin; `twowheel_gains` prints it.
    """
    worst = {'common': (0.0, None, None, None), 'differential': (0.0, None, None, None)}
    margin = delay_margin_steps(period_s)
    for scale in mass_scales:
        plant = params.replace(payload_mass=params.payload_mass * float(scale))
        for q in np.linspace(0.0, params.actuator_stroke, int(q_points)):
            gains = schedule.at(q)
            cases = [('ticks', md25_tick_radius(plant, q, gains, period_s))]
            for delay in range(margin + 1):
                loops = closed_loop_matrices(plant, q, gains, period_s, delay_steps=delay)
                cases.append((delay, [spectral_radius(m) for m in loops]))
            for what, radii in cases:
                for mode, radius in zip(('common', 'differential'), radii):
                    if radius > worst[mode][0]:
                        worst[mode] = (radius, what, float(scale), float(q))
    return worst


def accel_plant(mode, plant, period_s=CONTROL_PERIOD_S):
    """
    Return (phi, gamma, C) of a pitch `mode` (ModeModel) with the accelerometer's low-pass.

    State [c, theta, c', theta', f_x] (f_x the part's filtered x reading, its bandwidth
    and lever arm those of vehicle `plant`); C gives the mean encoder angle c - theta
    and f_x.
    """
    a4, b4 = mode.a, mode.b
    c_acc = (plant.wheel_radius * a4[2] + plant.imu_height * a4[3]
             + np.array([0.0, -plant.gravity, 0.0, 0.0]))
    d_acc = float(plant.wheel_radius * b4[2, 0] + plant.imu_height * b4[3, 0])
    w_f = 2.0 * math.pi * variants.variant(plant.imu_variant).bandwidth_hz
    a = np.zeros((5, 5))
    b = np.zeros((5, 1))
    a[:4, :4] = a4
    b[:4, 0] = b4[:, 0]
    a[4, :4] = w_f * c_acc
    a[4, 4] = -w_f
    b[4, 0] = w_f * d_acc
    phi, gam = linear_model.discretise(a, b, period_s)
    c = np.array([[1.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    return phi, gam[:, 0], c


def filter_loop_matrix(filter_model, plant_model, gains):
    """
    Return the pitch mode's closed-loop matrix with a Kalman filter in the loop.

    `filter_model` is (phi, gamma, qd, h, r) of the filter (its first four states c,
    theta, c', theta'; its steady-state gain is used), `plant_model` the
    (phi, gamma, C) of `accel_plant`, `gains` the law's ControllerGains. State
    [x_k, xhat_k, V_{k-1}]: the sample of t_k, the filter fed the volts of the period
    that ended, then the law and its output stage.
    """
    phi_f, gam_f, qd, h, r = filter_model
    phi_t, gam_t, c = plant_model
    p = scipy.linalg.solve_discrete_are(phi_f.T, h.T, qd, np.diag(r))
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + np.diag(r))
    g = gains
    law = np.zeros(phi_f.shape[0])
    law[:4] = g.common_row()
    nt, nf = phi_t.shape[0], phi_f.shape[0]
    a = np.zeros((nt + nf + 1, nt + nf + 1))
    a[:nt, :nt] = phi_t
    a[:nt, -1] = gam_t
    ikh = np.eye(nf) - k @ h
    a[nt:-1, nt:-1] = ikh @ phi_f
    a[nt:-1, -1] = ikh @ gam_f
    a[nt:-1, :] += k @ c @ a[:nt, :]
    a[-1, :] = g.common_alpha * (law @ a[nt:-1, :])
    a[-1, -1] += 1.0 - g.common_alpha
    return a


def filter_loop_radius(estimator, plant, payload_q_m, gains, period_s=CONTROL_PERIOD_S):
    """
    Return the pitch mode's closed-loop spectral radius with the tilt filter in the loop.

    The law with `gains` acts on the estimate of `estimator` (a TiltEstimator, its
    steady-state gain at stroke Q), which is built on its own vehicle; the plant is
    the upright model of `plant` (which may differ, say in its payload mass) with the
    accelerometer's low-pass. No MD25 ticks, no friction, no offset compensation.
    Unlike `worst_radii`, whose law sees the true state, this shows what a model the
    filter gets wrong does to the loop.
    """
    *model, d_meas = estimator.common_model(payload_q_m)
    if d_meas != 0.0:
        raise ValueError('filter_loop_radius needs the filter with its accelerometer state')
    mode = linear_model.upright_model(plant, payload_q_m).common
    return spectral_radius(filter_loop_matrix(model, accel_plant(mode, plant, period_s),
                                              gains))


def filter_mass_range(params, schedule, estimator, q_points=3, bisections=12,
                      period_s=CONTROL_PERIOD_S):
    """
    Return the payload mass scales (low, high) over which `filter_loop_radius` < 1.

    The scale multiplies the payload mass of `params` in the plant only; the law
    (`schedule`) and `estimator` stay as they are. Bisected on [0.05, 1] and [1, 4]
    over `q_points` strokes; None for a side that is stable at its end.
    """
    strokes = np.linspace(0.0, params.actuator_stroke, int(q_points))

    def stable(scale):
        plant = params.replace(payload_mass=params.payload_mass * scale)
        return all(filter_loop_radius(estimator, plant, q, schedule.at(q), period_s) < 1.0
                   for q in strokes)

    if not stable(1.0):
        raise ValueError('the loop is unstable with the filter at the design mass')
    bounds = []
    for end in (0.05, 4.0):
        if stable(end):
            bounds.append(None)
            continue
        held, fell = 1.0, end
        for _ in range(int(bisections)):
            mid = 0.5 * (held + fell)
            held, fell = (mid, fell) if stable(mid) else (held, mid)
        bounds.append(held)
    return tuple(bounds)


def worst_radius(params, schedule, **kwargs):
    """Return (radius, mode, what, mass scale, Q m) of the worse mode of `worst_radii`."""
    mode, (radius, what, scale, q) = max(worst_radii(params, schedule, **kwargs).items(),
                                         key=lambda item: item[1][0])
    return radius, mode, what, scale, q


def parse_weight_settings(items):
    """
    Return DesignWeights with `NAME=VALUE` overrides (as `twowheel_gains --weight`).

    An unknown name or a value that is not a positive number is refused with the reason.
    """
    names = {f.name for f in dataclasses.fields(DesignWeights)}
    changes = {}
    for item in items or ():
        name, sep, text = str(item).partition('=')
        name = name.strip()
        if not sep or not name:
            raise ValueError(f'--weight wants NAME=VALUE, got {item!r}')
        if name not in names:
            raise ValueError(f'unknown design weight {name!r} (known: '
                             f'{", ".join(sorted(names))})')
        try:
            changes[name] = float(text)
        except ValueError:
            raise ValueError(f'design weight {name}: {text!r} is not a number') from None
    weights = DesignWeights(**changes)
    weights.validate()
    return weights


def weight_loop_params(params, items, period_s=CONTROL_PERIOD_S):
    """
    Return the loop parameters of the lqr gains designed with `--weight` items.

    Both schedules, as `twowheel_gains --weight` writes them: the tracking one and the
    recovery one designed from the same changed weights.
    """
    weights = parse_weight_settings(items)
    return schedules_to_params(
        design_schedule(params, weights=weights, period_s=period_s),
        design_recovery_schedule(params, weights=weights, period_s=period_s))


def schedule_params(schedule, recovery=None):
    """Return the balance_controller parameters that load this schedule (and recovery)."""
    return {'controller': 'lqr', **schedules_to_params(schedule, recovery)}


def _format_poles(poles, period_s):
    s = np.log(poles.astype(complex)) / period_s
    return ', '.join(f'{v.real:.1f}{v.imag:+.1f}j' for v in sorted(s, key=lambda v: v.real))


def _print_limit(args):
    """Print the sensing floor table of `sensing_limit` for each payload stroke asked."""
    try:
        params = load_vehicle_params(args.vehicle or default_vehicle_params_path())
        strokes = args.payload
        if strokes is None:
            strokes = [0.0, 0.5 * params.actuator_stroke, params.actuator_stroke]
        tables = [(q, sensing_limit.floor_table(params, q, args.period,
                                                design_gains(params, q, period_s=args.period)[0]))
                  for q in strokes]
    except ValueError as err:
        print(f'twowheel_gains: {err}', file=sys.stderr)
        return 2
    print(f'# vehicle: {params.source}; control period {args.period} s')
    for q, rows in tables:
        print('\n'.join(sensing_limit.format_floor_table(rows, q)))
    return 0


def _scale_text(scale, end):
    return f'{scale:.3f}' if scale is not None else f'{end} (and beyond)'


def main(argv=None):
    """Print the LQR gains and closed-loop poles over the stroke and write the YAML."""
    parser = argparse.ArgumentParser(
        prog='twowheel_gains',
        description='Design the LQR balance gains for a vehicle file, print them with '
                    'the closed-loop poles, and write a balance_controller parameter file.')
    parser.add_argument('--vehicle', default=None,
                        help='vehicle YAML (default: the package config/vehicle.yaml)')
    parser.add_argument('--points', type=int, default=7,
                        help='stroke points in the gain schedule (default 7)')
    parser.add_argument('--period', type=float, default=CONTROL_PERIOD_S,
                        help='control period in s (default 0.005)')
    parser.add_argument('--out', default=None,
                        help='write the ROS parameter YAML fragment here (default: stdout)')
    parser.add_argument('--weight', action='append', default=[], metavar='NAME=VALUE',
                        help='override an LQR design weight (gain_design.DesignWeights, '
                             'e.g. common_rate_v_per_s=30); repeatable')
    parser.add_argument('--payload-mass', type=float, default=None, metavar='KG',
                        help='design for this payload mass instead of the vehicle '
                             "file's (written as payload_mass_kg for every node, /**)")
    parser.add_argument('--limit', action='store_true',
                        help='print the LQG floor of the common wheel RMS and the tilt RMS '
                             'under the sensor models of the vehicle file (and quieter ones) '
                             'instead of designing gains')
    parser.add_argument('--payload', type=float, action='append', default=None,
                        metavar='Q_M', help='with --limit: payload stroke, m (repeatable; '
                                            'default: bottom, middle and top)')
    args = parser.parse_args(argv)
    if args.limit:
        return _print_limit(args)
    if args.payload is not None:
        parser.error('--payload goes with --limit')
    try:
        params = load_vehicle_params(args.vehicle or default_vehicle_params_path())
        if args.payload_mass is not None:
            payload_mass_spec(params).validate(args.payload_mass)
            params = params.replace(payload_mass=args.payload_mass)
        weights = parse_weight_settings(args.weight)
        schedule = design_schedule(params, args.points, weights, period_s=args.period)
        recovery = design_recovery_schedule(params, args.points, weights, args.period)
    except ValueError as err:
        print(f'twowheel_gains: {err}', file=sys.stderr)
        return 2
    print(f'# vehicle: {params.source}; control period {args.period} s')
    changed = {k: v for k, v in dataclasses.asdict(weights).items()
               if v != getattr(DesignWeights, k)}
    if changed:
        print(f'# design weights changed from the defaults: {changed}')
    margin = delay_margin_steps(args.period)
    for q, g in zip(schedule.q_points_m, schedule.gains):
        _, pc, pd = design_gains(params, q, weights, period_s=args.period)
        cc, cd = closed_loop_matrices(params, q, g, args.period)
        listed = ', '.join(f'{k}={v:.4g}' for k, v in g.as_dict().items())
        print(f'# Q = {q * 1000:.1f} mm: {listed}')
        print(f'#   common poles (1/s): {_format_poles(pc, args.period)}')
        print(f'#   differential poles (1/s): {_format_poles(pd, args.period)}')
        tc, td = md25_tick_radius(params, q, g, args.period)
        dc, dd = closed_loop_matrices(params, q, g, args.period, delay_steps=margin)
        print(f'#   spectral radius common {spectral_radius(cc):.4f}, '
              f'differential {spectral_radius(cd):.4f}; with the MD25 25 ms ticks '
              f'{tc:.4f}, {td:.4f}; with {margin} periods of pure delay '
              f'{spectral_radius(dc):.4f}, {spectral_radius(dd):.4f}')
    print(f'# worst spectral radius per mode over the stroke, payload mass x '
          f'{", ".join(f"{m:g}" for m in MASS_SCALES)}, the MD25 ticks and '
          f'0-{margin} periods of pure delay (>= 1: no margin):')
    for f in BLEND_FRACTIONS:
        blend = blend_schedule(schedule, recovery, f)
        cases = []
        radii = worst_radii(params, blend, period_s=args.period)
        for mode, (radius, what, scale, q) in radii.items():
            case = 'ticks' if what == 'ticks' else f'{what} periods of delay'
            cases.append(f'{mode} {radius:.4f} ({case}, mass x {scale:g}, '
                         f'Q = {q * 1000:.1f} mm){"" if radius < 1.0 else " NO MARGIN"}')
        label = {0.0: 'tracking gains', 1.0: 'recovery gains'}.get(f, f'blend {f:g}')
        print(f'#   {label}: {"; ".join(cases)}')
    low, high = filter_mass_range(params, schedule, TiltEstimator(params, args.period),
                                  period_s=args.period)
    print(f'# with the tilt filter in the loop (both designed for {params.payload_mass:g} kg '
          f'of payload; no ticks, no delay), the tracking gains keep the pitch mode stable '
          f'for a true payload mass x {_scale_text(low, "0.05")} to x '
          f'{_scale_text(high, "4")}')
    doc = {'balance_controller': {'ros__parameters': schedule_params(schedule, recovery)}}
    if args.payload_mass is not None:
        # Every node with a tilt filter must be told (the imu's filter matters most).
        doc = {'/**': {'ros__parameters': {'payload_mass_kg': float(args.payload_mass)}},
               **doc}
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as stream:
            stream.write(text)
        print(f'# wrote {args.out}')
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
