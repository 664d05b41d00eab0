"""
The sensing limit: the steady-state LQG floor of the pitch mode under the sensor models.

What a linear controller can reach at best, for a vehicle file and a payload stroke,
with the information its sensors give. The common (pitch) mode of `linear_model`
(voltage input with back-EMF) is extended by:

- the accelerometer's first-order low-pass as a state, driven by the specific force
  along the body x axis at the sensor, f_x = Rw c'' + r_s theta'' - g theta (the only
  axis with tilt information to first order);
- one control period of delay: the volts computed from the sample of t_k act over
  [t_{k+1}, t_{k+2}] (the last command is a state, and its rate is the design input, so
  a weight on it keeps the MD25 ramp);
- white measurement noise: the accelerometer's rms counts plus its code rounding
  (1/12 count^2), and each encoder's count^2 / 12 (the common mode averages two);
- white input noise: the MD25's speed-byte rounding of the applied volts,
  (V_battery / 127)^2 / 12, and an optional unknown input (torque) noise in volts.

The Kalman filter and the LQR are both steady state (`solve_discrete_are`); the closed
loop's covariance (`solve_discrete_lyapunov`) gives the RMS of the common wheel angle,
the tilt and the voltage rate. The LQR's wheel weight is scanned and the floor is the
lowest common-mode RMS whose voltage rate keeps 3 sigma inside the MD25 ramp.

With the MD25 stage the volts change only at the board's 25 ms ticks
(`tick_lqg_covariance`): the filter still takes every sample, the law is designed on
the tick interval and picks the volts one period before each tick, as the board takes
the command written in that period. That floor knows the ticks' phase, which the loop
does not. What stays outside a linear model: the floor (not rounding) of the encoder
counts, a deterministic error that white noise of the same variance stands for, and
Coulomb friction.
"""

import dataclasses
import math

import numpy as np
import scipy.linalg

from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.devices.md25 import output as md25_output
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.model import linear_model

# The scan of the LQR's wheel-angle weight (rad of excursion that costs 1).
WHEEL_WEIGHTS_RAD = tuple(float(w) for w in np.geomspace(3e-4, 0.3, 19))
# Bryson weights of the other states (rad, rad/s, V), as the tracking design's.
TILT_WEIGHT_RAD = 0.05
RATE_WEIGHT_RAD_S = 0.5
VOLTS_WEIGHT_V = 6.0
# The voltage rate may use this many sigma of the MD25 ramp.
RAMP_SIGMA = 3.0
# An input the model does not know (friction, slope, torque ripple), V rms, for one row.
UNKNOWN_INPUT_NOISE_V = 0.3


@dataclasses.dataclass(frozen=True)
class SensorSetting:
    """
    The noise sources of one floor: what each realism contributes, SI units.

    `accel_noise_counts` rms per axis (counts of the vehicle's SCA3000 variant), with
    `accel_quantise` adding the code rounding; `encoder_counts_per_rev` with
    `encoder_quantise` (off: exact fractional counts); `md25` the speed-byte rounding
    of the applied volts and the ramp as a limit on the voltage rate, with
    `md25_ticks` the volts changing only at the board's 25 ms ticks; `input_noise_v`
    an unknown input noise, V rms.
    """

    accel_noise_counts: float
    encoder_counts_per_rev: int
    accel_quantise: bool = True
    encoder_quantise: bool = True
    md25: bool = True
    md25_ticks: bool = True
    input_noise_v: float = 0.0


@dataclasses.dataclass(frozen=True)
class Floor:
    """The floor of one setting: RMS (deg, V/s) at the best wheel weight (rad)."""

    common_rms_deg: float
    tilt_rms_deg: float
    volts_rate_rms_v_s: float
    wheel_weight_rad: float
    ramp_v_per_s: float


def vehicle_setting(params, **changes):
    """Return the SensorSetting of the vehicle file's sensors, with `changes` applied."""
    return dataclasses.replace(SensorSetting(
        accel_noise_counts=params.imu_noise_counts,
        encoder_counts_per_rev=params.wheel_encoder_counts_per_rev),
                               **changes)


def _filtered_plant(params, payload_q_m, period_s):
    """
    Return (phi, gamma, c_meas, counts_per_g) of the pitch mode with the accel filter.

    State [c, theta, c', theta', f_filtered]; input: the volts, held over the period.
    Measurements: the common relative encoder angle c - theta (rad) and the filtered
    specific force (m/s^2).
    """
    mode = linear_model.upright_model(params, payload_q_m).common
    a, b = mode.a, mode.b
    part = variants.variant(params.imu_variant)
    counts_per_g, bandwidth_hz = part.counts_per_g, part.bandwidth_hz
    omega = 2.0 * math.pi * bandwidth_hz
    rw = params.wheel_radius
    rs = params.imu_height
    # f_x = Rw c'' + r_s theta'' - g theta, with the accelerations from x' = A x + B u.
    f_row = rw * a[2] + rs * a[3]
    f_row = f_row - np.array([0.0, params.gravity, 0.0, 0.0])
    f_in = rw * b[2, 0] + rs * b[3, 0]
    ac = np.zeros((5, 5))
    ac[:4, :4] = a
    ac[4, :4] = omega * f_row
    ac[4, 4] = -omega
    bc = np.zeros((5, 1))
    bc[:4] = b
    bc[4, 0] = omega * f_in
    phi5, gam5 = linear_model.discretise(ac, bc, period_s)
    c_meas = np.zeros((2, 5))
    c_meas[0, 0] = 1.0
    c_meas[0, 1] = -1.0
    c_meas[1, 4] = 1.0
    return phi5, gam5, c_meas, counts_per_g


def _pitch_plant(params, payload_q_m, period_s):
    """
    Return (phi, gamma, g_noise, c_meas, counts_per_g) of the delayed pitch mode.

    `_filtered_plant` with one period of delay: state [c, theta, c', theta',
    f_filtered, V_last]; input: the voltage rate (V/s).
    """
    phi5, gam5, c5, counts_per_g = _filtered_plant(params, payload_q_m, period_s)
    # Delay: V_last acts over the next period; the new V = V_last + T r is held a period.
    phi = np.zeros((6, 6))
    phi[:5, :5] = phi5
    phi[:5, 5:] = gam5
    phi[5, 5] = 1.0
    gam = np.zeros((6, 1))
    gam[5, 0] = period_s
    # The input noise rides on the applied volts.
    g_noise = np.zeros((6, 1))
    g_noise[:5] = gam5
    c_meas = np.zeros((2, 6))
    c_meas[:, :5] = c5
    return phi, gam, g_noise, c_meas, counts_per_g


def _noises(params, setting, counts_per_g):
    """Return (measurement covariance 2x2, input noise variance V^2)."""
    count_rad = 2.0 * math.pi / setting.encoder_counts_per_rev
    # Unquantised encoders still have a tiny floor so that the filter stays well posed.
    enc_var = count_rad ** 2 / 12.0 if setting.encoder_quantise else (1e-3 * count_rad) ** 2
    accel_counts_var = setting.accel_noise_counts ** 2
    if setting.accel_quantise:
        accel_counts_var += 1.0 / 12.0
    accel_var = max(accel_counts_var, 1e-6) * (params.gravity / counts_per_g) ** 2
    # The common mode is the mean of two independent wheels.
    rv = np.diag([enc_var / 2.0, accel_var])
    input_var = setting.input_noise_v ** 2
    if setting.md25:
        step_v = md25_output.speed_to_volts(1, params.motor_battery_voltage)
        input_var += step_v ** 2 / 12.0
    return rv, input_var


def _kalman(phi, g_noise, c_meas, rv, input_var):
    """Return (prior covariance P, gain L) of the steady-state filter, noise through g_noise."""
    # A small floor on the process noise keeps the filter's Riccati equation regular.
    qw = g_noise @ g_noise.T * max(input_var, 1e-12) + 1e-14 * np.eye(phi.shape[0])
    p = scipy.linalg.solve_discrete_are(phi.T, c_meas.T, qw, rv)
    return p, p @ c_meas.T @ np.linalg.inv(c_meas @ p @ c_meas.T + rv)


def lqg_covariance(phi, gam, g_noise, c_meas, rv, input_var, qmat, rmat):
    """
    Return (state covariance 6x6, voltage-rate variance) of the steady-state LQG loop.

    The filter is the current-estimate form: x^_k from the prediction and y_k; the law
    r_k = -K x^_k.
    """
    n = phi.shape[0]
    _, gain_l = _kalman(phi, g_noise, c_meas, rv, input_var)
    s = scipy.linalg.solve_discrete_are(phi, gam, qmat, rmat)
    gain_k = np.linalg.solve(rmat + gam.T @ s @ gam, gam.T @ s @ phi)
    lc = gain_l @ c_meas
    a_cl = np.block([[phi, -gam @ gain_k],
                     [lc @ phi, phi - gam @ gain_k - lc @ phi]])
    b_w = np.vstack([g_noise, lc @ g_noise])
    b_v = np.vstack([np.zeros((n, rv.shape[0])), gain_l])
    drive = b_w @ b_w.T * input_var + b_v @ rv @ b_v.T
    cov = scipy.linalg.solve_discrete_lyapunov(a_cl, drive)
    k_hat = np.hstack([np.zeros((1, n)), gain_k])
    rate_var = float((k_hat @ cov @ k_hat.T)[0, 0])
    return cov[:n, :n], rate_var


def _tick_lift(phi, gam, ticks):
    """Return (a_lift, b_lift): one tick interval of [x, V held] with the volts step as input."""
    n = phi.shape[0]
    power, g_tick = np.eye(n), np.zeros((n, 1))
    for _ in range(ticks):
        power, g_tick = phi @ power, phi @ g_tick + gam
    a_lift = np.block([[power, g_tick], [np.zeros((1, n)), np.ones((1, 1))]])
    return a_lift, np.vstack([g_tick, np.ones((1, 1))])


def _lift_gain(a_lift, b_lift, qmat, rmat):
    s = scipy.linalg.solve_discrete_are(a_lift, b_lift, qmat, rmat)
    return np.linalg.solve(rmat + b_lift.T @ s @ b_lift, b_lift.T @ s @ a_lift)


def tick_law_gain(phi, gam, ticks, qmat, rmat):
    """Return the tick law's gain K (1 x n+1): the volts step is -K [x at the tick, V held]."""
    return _lift_gain(*_tick_lift(phi, gam, ticks), qmat, rmat)


def tick_periods(period_s):
    """Return the control periods in one MD25 tick (ValueError unless a whole number)."""
    ticks = int(round(md25_output.RAMP_TICK_S / period_s))
    if ticks < 1 or abs(ticks * period_s - md25_output.RAMP_TICK_S) > 1e-9:
        raise ValueError(f'the MD25 tick {md25_output.RAMP_TICK_S} s must be a whole number '
                         f'of control periods {period_s} s')
    return ticks


def tick_law_radius(phi, gam, gain_k, ticks, delay_periods):
    """
    Return the spectral radius per tick interval of the tick law on the true state.

    The law is not told of the delay: in the period before each tick it predicts one
    period from the state it is given, which is `delay_periods` periods old, and the
    board takes the new volts at the tick. Below 1 the loop is stable.
    """
    n = phi.shape[0]
    d = int(delay_periods)
    size = n * (d + 1) + 2

    def step(z, phase):
        states = [z[i * n:(i + 1) * n] for i in range(d + 1)]
        volts, pending = z[-2], z[-1]
        if phase == 0:
            volts = pending
        if phase == ticks - 1:
            seen = phi @ states[d] + gam[:, 0] * volts
            pending = volts - float(gain_k[0] @ np.concatenate([seen, [volts]]))
        x_next = phi @ states[0] + gam[:, 0] * volts
        return np.concatenate([x_next] + states[:d] + [[volts, pending]])

    monodromy = np.eye(size)
    for phase in range(ticks):
        a = np.column_stack([step(col, phase) for col in np.eye(size)])
        monodromy = a @ monodromy
    return float(max(abs(np.linalg.eigvals(monodromy))))


def tick_lqg_covariance(phi, gam, c_meas, rv, input_var, ticks, qmat, rmat):
    """
    Return (state covariance 5x5, volts-step variance V^2) of the LQG loop on MD25 ticks.

    The board takes new volts only every `ticks` periods and holds them. The filter
    runs every period in the prior form, the applied volts known; the law picks the
    volts of the next interval from the estimate of the period before the tick,
    predicted to the tick (the command written in that period is the one the board
    takes). The law's design state is [x at the tick, the volts held over the last
    interval] and its input the volts step. The covariance is the mean over the
    periods of the interval: with the optimal filter the estimate and its error are
    uncorrelated, so each period's covariance is the law's part, the innovations taken
    since the tick and the filter's prior error.
    """
    n = phi.shape[0]
    p, gain_l = _kalman(phi, gam, c_meas, rv, input_var)
    s_innov = c_meas @ p @ c_meas.T + rv
    step_drive = phi @ gain_l @ s_innov @ gain_l.T @ phi.T
    powers, gams, drives = [np.eye(n)], [np.zeros((n, 1))], [np.zeros((n, n))]
    for _ in range(ticks):
        powers.append(phi @ powers[-1])
        gams.append(phi @ gams[-1] + gam)
        drives.append(phi @ drives[-1] @ phi.T + step_drive)
    a_lift, b_lift = _tick_lift(phi, gam, ticks)
    gain_k = _lift_gain(a_lift, b_lift, qmat, rmat)
    w_lift = np.zeros((n + 1, n + 1))
    w_lift[:n, :n] = drives[ticks]
    xhat = scipy.linalg.solve_discrete_lyapunov(a_lift - b_lift @ gain_k, w_lift)
    # The volts held over the interval: the last ones plus the step, -K z.
    held = np.zeros((1, n + 1))
    held[0, n] = 1.0
    held = held - gain_k
    mean = np.zeros((n, n))
    for j in range(ticks):
        m_j = np.hstack([powers[j], np.zeros((n, 1))]) + gams[j] @ held
        mean += m_j @ xhat @ m_j.T + drives[j] + p
    step_var = float((gain_k @ xhat @ gain_k.T)[0, 0])
    return mean / ticks, step_var


def _state_weights(weight_rad):
    """Return the LQR state weight of the floor's design for a wheel weight (rad)."""
    return np.diag([1.0 / weight_rad ** 2, 1.0 / TILT_WEIGHT_RAD ** 2,
                    1.0 / RATE_WEIGHT_RAD_S ** 2, 1.0 / RATE_WEIGHT_RAD_S ** 2, 0.0,
                    1.0 / VOLTS_WEIGHT_V ** 2])


def _lower_floor(best, cov, rate_rms, weight_rad, ramp_v_per_s):
    """Return the lower in common RMS of `best` (or None) and the design of `cov`."""
    floor = Floor(common_rms_deg=math.degrees(math.sqrt(cov[0, 0])),
                  tilt_rms_deg=math.degrees(math.sqrt(cov[1, 1])),
                  volts_rate_rms_v_s=rate_rms, wheel_weight_rad=weight_rad,
                  ramp_v_per_s=ramp_v_per_s)
    return floor if best is None or floor.common_rms_deg < best.common_rms_deg else best


@dataclasses.dataclass(frozen=True)
class TickLaw:
    """One design of the floor's tick law: its weight, gain, covariance and volts rate."""

    wheel_weight_rad: float
    gain_k: np.ndarray
    cov: np.ndarray
    rate_rms_v_s: float
    ramp_kept: bool


def tick_laws(params, payload_q_m, setting, period_s=CONTROL_PERIOD_S,
              wheel_weights_rad=WHEEL_WEIGHTS_RAD):
    """
    Return the tick laws of the floor's scan (a `TickLaw` per wheel weight that solves).

    The volts change only at the MD25's ticks; each law is designed per tick interval
    (the state costs of its periods, the step as the ramp's) and its covariance comes
    from `tick_lqg_covariance` on the setting's noise.
    """
    ticks = tick_periods(period_s)
    phi, gam, c_meas, counts_per_g = _filtered_plant(params, payload_q_m, period_s)
    rv, input_var = _noises(params, setting, counts_per_g)
    ramp = md25_output.ramp_v_per_s(params.motor_battery_voltage)
    tick_s = ticks * period_s
    laws = []
    for weight in wheel_weights_rad:
        qmat = ticks * _state_weights(weight)
        rmat = np.array([[1.0 / (ramp * tick_s) ** 2]])
        try:
            cov, step_var = tick_lqg_covariance(phi, gam, c_meas, rv, input_var, ticks,
                                                qmat, rmat)
        except (np.linalg.LinAlgError, ValueError):
            continue
        rate_rms = math.sqrt(max(step_var, 0.0)) / tick_s
        laws.append(TickLaw(wheel_weight_rad=weight,
                            gain_k=tick_law_gain(phi, gam, ticks, qmat, rmat), cov=cov,
                            rate_rms_v_s=rate_rms, ramp_kept=RAMP_SIGMA * rate_rms <= ramp))
    return laws


def _tick_floor(params, payload_q_m, setting, period_s, wheel_weights_rad):
    """Return the `Floor` of a setting whose volts change only at the MD25's ticks."""
    ramp = md25_output.ramp_v_per_s(params.motor_battery_voltage)
    best = None
    for law in tick_laws(params, payload_q_m, setting, period_s, wheel_weights_rad):
        if law.ramp_kept:
            best = _lower_floor(best, law.cov, law.rate_rms_v_s, law.wheel_weight_rad, ramp)
    if best is None:
        raise ValueError('no LQG design of the scan keeps the volts step inside the MD25 '
                         'ramp for this vehicle')
    return best


def sensing_floor(params, payload_q_m, setting, period_s=CONTROL_PERIOD_S,
                  wheel_weights_rad=WHEEL_WEIGHTS_RAD):
    """
    Return the `Floor` of the common wheel angle and the tilt for a SensorSetting.

    The lowest common-mode RMS over the scanned wheel weights whose voltage rate keeps
    RAMP_SIGMA sigma inside the MD25 ramp (without the MD25 stage, the fastest rate the
    scan's designs ask for is accepted). With the MD25 stage and its ticks, the law acts
    on the ticks (`tick_lqg_covariance`).
    """
    if setting.md25 and setting.md25_ticks:
        return _tick_floor(params, payload_q_m, setting, period_s, wheel_weights_rad)
    phi, gam, g_noise, c_meas, counts_per_g = _pitch_plant(params, payload_q_m, period_s)
    rv, input_var = _noises(params, setting, counts_per_g)
    ramp = md25_output.ramp_v_per_s(params.motor_battery_voltage)
    best = None
    for weight in wheel_weights_rad:
        qmat = _state_weights(weight)
        rmat = np.array([[1.0 / ramp ** 2]])
        try:
            cov, rate_var = lqg_covariance(phi, gam, g_noise, c_meas, rv, input_var, qmat,
                                           rmat)
        except (np.linalg.LinAlgError, ValueError):
            continue
        rate_rms = math.sqrt(max(rate_var, 0.0))
        if setting.md25 and RAMP_SIGMA * rate_rms > ramp:
            continue
        best = _lower_floor(best, cov, rate_rms, weight, ramp)
    if best is None:
        raise ValueError('no LQG design of the scan keeps the voltage rate inside the MD25 '
                         'ramp for this vehicle')
    return best


def _law_period_map(phi, gam, c_meas, gain_l, law_row, alpha, ticks, phase):
    """
    Return (A, B) of one period of the loop `law_covariance` steps, at tick `phase`.

    State [x (5), filter prior (5), the law's output stage, the board's volts, the
    command the board takes at the next tick]; noise [input (V), encoder, accelerometer].
    """
    n = phi.shape[0]
    size = 2 * n + 3

    def step(z, noise):
        x, prior = z[:n], z[n:2 * n]
        out, volts, pending = z[2 * n:]
        if phase == 0:
            volts = pending
        post = prior + gain_l @ (c_meas @ x + noise[1:] - c_meas @ prior)
        out = (1.0 - alpha) * out + alpha * (law_row @ post)
        if phase == ticks - 1:
            pending = out
        return np.concatenate([phi @ x + gam[:, 0] * (volts + noise[0]),
                               phi @ post + gam[:, 0] * volts, [out, volts, pending]])

    a = np.column_stack([step(col, np.zeros(3)) for col in np.eye(size)])
    b = np.column_stack([step(np.zeros(size), col) for col in np.eye(3)])
    return a, b


def law_covariance(phi, gam, c_meas, rv, input_var, law_row, alpha, ticks):
    """
    Return the mean state covariance (5x5) of a fixed law with the best filter.

    The loop's own law instead of the floor's: the volts before the output stage are
    `law_row` . x^ (x^ the steady-state Kalman filter's estimate of the sample, the
    applied volts known), and the stage moves `alpha` of the way to them each period.
    The board applies a new command at its ticks, every `ticks` periods (1: every
    period), the one written in the period before. The covariance at the start of an
    interval is the periodic steady state (a Lyapunov equation over the interval's
    map); the mean is over the interval's periods.
    """
    n = phi.shape[0]
    _, gain_l = _kalman(phi, gam, c_meas, rv, input_var)
    maps = [_law_period_map(phi, gam, c_meas, gain_l, law_row, alpha, ticks, j)
            for j in range(ticks)]
    noise = np.diag([input_var, rv[0, 0], rv[1, 1]])
    size = 2 * n + 3
    interval, driven = np.eye(size), np.zeros((size, size))
    for a, b in maps:
        interval = a @ interval
        driven = a @ driven @ a.T + b @ noise @ b.T
    if max(abs(np.linalg.eigvals(interval))) >= 1.0:
        raise ValueError('the law is unstable with this filter and these ticks')
    cov = scipy.linalg.solve_discrete_lyapunov(interval, driven)
    mean = np.zeros((n, n))
    for a, b in maps:
        cov = a @ cov @ a.T + b @ noise @ b.T
        mean += cov[:n, :n]
    return mean / ticks


def law_floor(params, payload_q_m, setting, gains, period_s=CONTROL_PERIOD_S):
    """
    Return (common RMS deg, tilt RMS deg) of the loop's pitch law with the best filter.

    `gains` are the law's ControllerGains at this stroke (`design_gains`); the law
    acts on the estimate of the current sample, one period late, and with the MD25's
    ticks only the command of the period before each tick reaches the motors. What
    the floor (`sensing_floor`) would lose with this law instead of its own.
    """
    phi, gam, c_meas, counts_per_g = _filtered_plant(params, payload_q_m, period_s)
    rv, input_var = _noises(params, setting, counts_per_g)
    ticks = tick_periods(period_s) if setting.md25 and setting.md25_ticks else 1
    law_row = np.array(gains.common_row() + [0.0])
    cov = law_covariance(phi, gam, c_meas, rv, input_var, law_row, gains.common_alpha, ticks)
    return math.degrees(math.sqrt(cov[0, 0])), math.degrees(math.sqrt(cov[1, 1]))


def floor_table(params, payload_q_m, period_s=CONTROL_PERIOD_S, gains=None):
    """
    Return [(label, SensorSetting, Floor, law)]: the vehicle's sensors and quieter ones.

    `law` is `law_floor` of `gains` (the loop's ControllerGains at this stroke) for the
    row, or None without gains or where that law is unstable.

    The vehicle file's sensors; the accelerometer at a third of its noise; encoders of
    four times the counts; both; the vehicle's sensors with an unknown input noise
    (friction, slope, torque ripple) of UNKNOWN_INPUT_NOISE_V; without the MD25's
    ticks (what they cost); and each noise source alone.
    """
    base = vehicle_setting(params)
    quiet = base.accel_noise_counts / 3.0
    fine = 4 * base.encoder_counts_per_rev
    rows = [
        ('vehicle file sensors', base),
        (f'accelerometer {quiet:.3g} counts rms', dataclasses.replace(
            base, accel_noise_counts=quiet)),
        (f'encoders {fine} counts/rev', dataclasses.replace(
            base, encoder_counts_per_rev=fine)),
        ('both', dataclasses.replace(base, accel_noise_counts=quiet,
                                     encoder_counts_per_rev=fine)),
    ]
    rows.append((f'with {UNKNOWN_INPUT_NOISE_V:g} V rms unknown input', dataclasses.replace(
        base, input_noise_v=UNKNOWN_INPUT_NOISE_V)))
    rows.append(('MD25 volts at every period, no ticks', dataclasses.replace(
        base, md25_ticks=False)))
    rows += [(label, setting) for label, setting in realism_settings(params)]
    table = []
    for label, setting in rows:
        law = None
        if gains is not None:
            try:
                law = law_floor(params, payload_q_m, setting, gains, period_s)
            except ValueError:
                law = None
        table.append((label, setting, sensing_floor(params, payload_q_m, setting, period_s),
                      law))
    return table


def realism_settings(params):
    """
    Return [(label, SensorSetting)] with each realism of the simulator alone, then all.

    The rows of the floor ladder: accelerometer noise, accelerometer code rounding,
    encoder counts, the MD25 stage (bytes and ramp), all of them.
    """
    none = SensorSetting(accel_noise_counts=0.0,
                         encoder_counts_per_rev=params.wheel_encoder_counts_per_rev,
                         accel_quantise=False, encoder_quantise=False, md25=False)
    return [
        ('accelerometer noise alone', dataclasses.replace(
            none, accel_noise_counts=params.imu_noise_counts)),
        ('accelerometer rounding alone', dataclasses.replace(none, accel_quantise=True)),
        ('encoder counts alone', dataclasses.replace(none, encoder_quantise=True)),
        ('MD25 stage alone', dataclasses.replace(none, md25=True)),
        ('all of them', vehicle_setting(params)),
    ]


def format_floor_table(rows, payload_q_m):
    """Return the lines that `twowheel_gains --limit` prints."""
    lines = [f'# LQG floor of the pitch mode at Q = {payload_q_m * 1000:.1f} mm '
             f'(one period of delay, accelerometer low-pass as a state, MD25 25 ms ticks)',
             f'# {"sensors":36s} {"common_deg":>10s} {"tilt_deg":>9s} '
             f'{"dV/dt_V_s":>10s} {"wheel_w_rad":>11s} {"law_common":>10s} '
             f'{"law_tilt":>9s}']
    for label, _, floor, law in rows:
        law_text = f'{"-":>10s} {"-":>9s}' if law is None else f'{law[0]:10.3f} {law[1]:9.3f}'
        lines.append(f'  {label:36s} {floor.common_rms_deg:10.3f} '
                     f'{floor.tilt_rms_deg:9.3f} {floor.volts_rate_rms_v_s:10.1f} '
                     f'{floor.wheel_weight_rad:11.4f} {law_text}')
    ramp = rows[0][2].ramp_v_per_s if rows else math.nan
    lines.append(f'# dV/dt: rms voltage rate; kept to 1/{RAMP_SIGMA:g} of the MD25 ramp '
                 f'({ramp:.0f} V/s) when the MD25 stage is on')
    lines.append("# law_*: the loop's own lqr gains at this stroke with the best filter, "
                 "instead of the floor's law")
    return lines
