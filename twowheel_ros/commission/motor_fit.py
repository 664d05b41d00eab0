"""
Fitting the lifted-wheel motor model to encoder (and current) records.

Model of one wheel spinning free with the body held, at the output shaft:

    J w' + c w + tc sign(w) = k V,    k = Kt / Ra,  c = Kt Ke / Ra + b,
    Ra i = V - Ke w.

The encoders alone give the ratios J / k, c / k and tc / k (an equation-error least
squares on Gaussian-smoothed signals: the same linear smoothing of both sides keeps
the equation, and its derivatives come from the kernel's, not from differencing the
counts). The absolute scale needs the currents: with Kt = Ke (SI, one machine), the
electrical equation gives Ra and Ke, hence k and the rest. The applied voltage is
rebuilt from the bytes written through the MD25's 25 ms ramp (`Md25OutputStage`);
the ramp's tick phase against the samples is unknown and found by the best fit.
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.devices.md25.output import Md25OutputStage
from twowheel_ros.devices.md25.output import RAMP_TICK_S
from twowheel_ros.devices.md25.output import speed_to_volts

# Samples slower than this (rad/s) are left out: at rest the Coulomb friction sticks.
MIN_RATE_RAD_S = 1.5
SMOOTH_S = 0.02
# The MD25's current registers count 0.1 A.
CURRENT_STEP_A = 0.1


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A value and its one-sigma uncertainty (same unit)."""

    value: float
    sigma: float

    @property
    def relative(self):
        """Return sigma / |value| (inf for a zero value)."""
        return self.sigma / abs(self.value) if self.value else math.inf


def applied_volts(bytes_per_sample, sample_s, battery_v, accel, phase_s, substeps=5):
    """
    Return the mean MD25 output voltage over each sample for a ramp tick phase.

    Byte k is written at the start of sample k; the output moves by `accel` units
    toward it at every tick, ticks falling `phase_s` into the 25 ms period.
    """
    stage = Md25OutputStage(accel)
    dt = sample_s / substeps
    stage.advance(RAMP_TICK_S - phase_s - 1e-12 if phase_s > 0 else 0.0)
    out = np.empty(len(bytes_per_sample))
    for k, byte in enumerate(bytes_per_sample):
        stage.set_target(int(byte))
        total = 0.0
        for _ in range(substeps):
            stage.advance(dt)
            total += stage.output
        out[k] = speed_to_volts(total / substeps, battery_v)
    return out


def _kernels(sample_s, smooth_s=SMOOTH_S):
    sigma = smooth_s / sample_s
    half = int(math.ceil(4 * sigma))
    x = np.arange(-half, half + 1, dtype=float)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    # Derivatives of the kernel, in per-second units: d/dt of (g * p) = g' * p.
    g1 = -x / sigma ** 2 * g / sample_s
    g2 = (x ** 2 / sigma ** 4 - 1.0 / sigma ** 2) * g / sample_s ** 2
    return g, g1, g2, half


def _smooth(signal, kernel):
    return np.convolve(signal, kernel, mode='same')


def _lstsq(x, y, correlation_samples):
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ theta
    dof = max(1, len(y) - x.shape[1])
    var = float(resid @ resid) / dof
    cov = var * np.linalg.inv(x.T @ x) * correlation_samples
    return theta, np.sqrt(np.diag(cov)), resid


def _rate_of(angle, sample_s):
    g, g1, g2, half = _kernels(sample_s)
    return _smooth(angle, g1), _smooth(angle, g2), g, half


def _simulate_angle(volts, sample_s, j_k, c_k, tc_k, substeps=5):
    """Integrate the model in volt units (exact stick-slip) on the rebuilt voltage."""
    dt = sample_s / substeps
    w = 0.0
    angle = 0.0
    out = np.empty(len(volts))
    rates = np.empty(len(volts))
    denom = j_k + dt * c_k
    slip = dt * tc_k / denom
    for k, v in enumerate(volts):
        for _ in range(substeps):
            free = (j_k * w + dt * v) / denom
            w = 0.0 if abs(free) <= slip else free - math.copysign(slip, free)
            angle += dt * w
        out[k] = angle
        rates[k] = w
    return out, rates


@dataclasses.dataclass(frozen=True)
class RatioFit:
    """Encoder-only fit: J/k (V s^2/rad), c/k (V s/rad), tc/k (V), their sigmas."""

    ratios: tuple
    sigmas: tuple
    ramp_phase_s: float
    rms_residual_rad_s: float
    samples_used: int
    valid: np.ndarray
    volts: np.ndarray
    rate_rad_s: np.ndarray
    model_rate_rad_s: np.ndarray


def fit_ratios(counts, bytes_per_sample, sample_s, battery_v, accel, counts_per_rev,
               phase_step_s=1e-3):
    """
    Fit J/k, c/k and tc/k of one wheel from its counts (one per sample, + forward).

    counts[k] is read at the end of sample k. An equation-error least squares picks
    the ramp phase and a start; an output-error fit (the model integrated on the
    rebuilt voltage, compared as smoothed rates, so that the counts' quantisation is
    noise on the output and not on the regressors) gives the result.
    """
    from scipy.optimize import least_squares
    angle = np.asarray(counts, dtype=float) * (2.0 * math.pi / counts_per_rev)
    rate, acc, g, half = _rate_of(angle, sample_s)
    sign = np.sign(rate)
    use = np.abs(rate) > MIN_RATE_RAD_S
    use[:half + 1] = False
    use[-half - 1:] = False
    use &= np.abs(_smooth(sign, g)) > 0.999
    s_f = _smooth(sign, g)
    corr = 2.5 * SMOOTH_S / sample_s
    best = None
    for phase in np.arange(0.0, RAMP_TICK_S, phase_step_s):
        volts = applied_volts(bytes_per_sample, sample_s, battery_v, accel, phase)
        u = _smooth(volts, g)
        x = np.column_stack([acc, rate, s_f])[use]
        theta, _, resid = _lstsq(x, u[use], corr)
        score = float(resid @ resid)
        if best is None or score < best[0]:
            best = (score, phase, volts, theta)
    _, phase, volts, theta = best
    start = np.log(np.maximum(np.abs(theta), [1e-5, 1e-3, 1e-3]))
    mask = np.zeros(len(rate), dtype=bool)
    mask[half + 1:-half - 1] = True
    g1 = _kernels(sample_s)[1]

    def residual(log_theta):
        j_k, c_k, tc_k = np.exp(log_theta)
        model_angle, _ = _simulate_angle(volts, sample_s, j_k, c_k, tc_k)
        return (_smooth(model_angle, g1) - rate)[mask]

    sol = least_squares(residual, start, x_scale=1.0, diff_step=1e-3)
    theta = np.exp(sol.x)
    resid = sol.fun
    dof = max(1, len(resid) - 3)
    var = float(resid @ resid) / dof
    jac = sol.jac
    cov_log = var * np.linalg.inv(jac.T @ jac) * corr
    sigmas = theta * np.sqrt(np.diag(cov_log))
    _, model_rate = _simulate_angle(volts, sample_s, *theta)
    return RatioFit(tuple(float(v) for v in theta), tuple(float(v) for v in sigmas),
                    float(phase), float(np.sqrt(var)), int(mask.sum()), mask, volts, rate,
                    model_rate)


def fit_stall_resistance(volts, currents_a):
    """
    Return (Ra Estimate, intercept A) from a stalled motor: i = V / Ra (+ intercept).

    `volts` are the applied voltages, `currents_a` the board's magnitudes; only
    samples with the voltage settled (within 1 % of the next) are used.
    """
    volts = np.abs(np.asarray(volts, dtype=float))
    currents = np.abs(np.asarray(currents_a, dtype=float))
    settled = np.zeros(len(volts), dtype=bool)
    settled[:-1] = np.abs(np.diff(volts)) <= 0.01 * np.maximum(volts[:-1], 1e-9)
    settled &= volts > 0.3
    x = np.column_stack([volts, np.ones(len(volts))])[settled]
    theta, sig, _ = _lstsq(x, currents[settled], 1.0)
    ra = 1.0 / theta[0]
    return Estimate(ra, ra * sig[0] / theta[0]), float(theta[1])


def fit_back_emf(volts, rate_rad_s, currents_a, resistance_ohm, valid):
    """
    Return the Ke Estimate from running samples: Ke w = V - Ra i (i with w's sign).

    Only samples in `valid` (a mask: where the smoothed rate is defined) at a steady
    voltage and over 3 rad/s are used. The running currents span few register steps,
    so their rounding acts as a shared bias, not as noise: its uniform spread
    (CURRENT_STEP_A / sqrt(12)) goes into the sigma as one error on every sample.
    """
    volts = np.asarray(volts, dtype=float)
    rate = np.asarray(rate_rad_s, dtype=float)
    currents = np.abs(np.asarray(currents_a, dtype=float)) * np.sign(rate)
    use = (np.abs(rate) > 3.0) & np.asarray(valid, dtype=bool)
    use[1:-1] &= np.abs(np.diff(volts, 2)) < 1e-9
    y = (volts - resistance_ohm * currents)[use]
    x = rate[use][:, None]
    theta, sig, _ = _lstsq(x, y, 1.0)
    w = np.abs(rate[use])
    rounding = resistance_ohm * CURRENT_STEP_A / math.sqrt(12.0) * w.mean() / (w @ w / len(w))
    return Estimate(float(theta[0]), math.hypot(float(sig[0]), rounding))


def back_emf_from_damping(ratio_fit, resistance, viscous_prior, viscous_sigma):
    """
    Return the Ke Estimate from the encoders' c/k and Ra, with b from a prior (Kt = Ke).

    c / k = Ke + b Ra / Ke, so Ke = (c/k + sqrt((c/k)^2 - 4 b Ra)) / 2; the b term is
    a few percent of c/k on a geared DC motor, so a loose prior on b pins Ke closer
    than the MD25's 0.1 A current readings do.
    """
    ck = ratio_fit.ratios[1]
    ra = resistance.value

    def solve(b):
        disc = ck * ck - 4.0 * b * ra
        if disc < 0.0:
            raise ValueError(f'no back-EMF constant fits c/k = {ck:.4g} V s/rad with '
                             f'Ra = {ra:.3g} ohm and b = {b:.3g} N m s/rad')
        return 0.5 * (ck + math.sqrt(disc))

    ke = solve(viscous_prior)
    spread = abs(solve(max(0.0, viscous_prior - viscous_sigma))
                 - solve(viscous_prior + viscous_sigma)) / 2.0
    sigma = math.hypot(spread, ke * ratio_fit.sigmas[1] / ck,
                       (ck - ke) * resistance.relative)
    return Estimate(ke, sigma)


def combine(ratio_fit, resistance, back_emf):
    """
    Return the absolute constants from the ratios, Ra and Ke (Kt = Ke).

    Returns a dict of Estimates: torque_per_volt (Kt/Ra, N m/V), damping (Kt Ke/Ra + b,
    N m s/rad), coulomb (N m), inertia (kg m^2), resistance, back_emf, torque_constant,
    viscous (b).
    """
    ke = back_emf.value
    ra = resistance.value
    k = ke / ra
    rel_k = math.hypot(back_emf.relative, resistance.relative)
    out = {'torque_per_volt': Estimate(k, k * rel_k), 'resistance': resistance,
           'back_emf': back_emf, 'torque_constant': back_emf}
    for name, ratio, sigma in zip(('inertia', 'damping', 'coulomb'), ratio_fit.ratios,
                                  ratio_fit.sigmas):
        value = ratio * k
        out[name] = Estimate(value, abs(value) * math.hypot(sigma / ratio, rel_k))
    electrical = ke * k
    out['viscous'] = Estimate(out['damping'].value - electrical,
                              math.hypot(out['damping'].sigma, 2.0 * electrical * rel_k))
    return out
