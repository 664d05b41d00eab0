"""
Tilt estimation from the accelerometer, the encoders and the known motor volts.

No gyro: the SCA3000's f_x = s'' + r_s theta'' - g theta (upright, linearised) is
corrupted by the cart's own acceleration, so the tilt comes out of a Kalman filter
over the pitch-plane model of `linear_model`, driven by the voltages actually applied:

    x = [c, theta, c', theta', u_off, f_x]

c is the mean absolute wheel angle (rad), u_off an input offset (V) that absorbs
torques the model does not know, and f_x the accelerometer's x reading after its
first-order low-pass (the part's bandwidth). The known Coulomb friction enters as a
feed-forward voltage on the model input (doc/control.md, tilt filter: without it the
filter reads a false f_x as tilt and the robot falls). Measurements: the mean
encoder angle c - theta and f_x. A small second filter over [w, w', u_off,d] gives the
differential (yaw) mode from the encoder difference, where the tilt cancels.

A dropped sample (None), a saturated accelerometer axis or an innovation beyond the
gate skips that measurement's update; the variances then grow and report it.
"""

import bisect
import dataclasses
import math

import numpy as np

from twowheel_ros.control.md25_input_model import Md25InputModel
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.devices.sca3000.variants import COUNT_MAX
from twowheel_ros.model import linear_model

# The filter's encoder noise, counts rms: twice a count / sqrt(12). The quantisation
# error is no white noise: at the wheel rates of balancing a count lasts many samples,
# so its error repeats, and read as independent samples at one count / sqrt(12) it made
# the wheel-rate estimate chatter and, through the law's rate gains, the output ride
# the MD25 slew limit (doc/decisions/encoder-noise.md).
ENCODER_NOISE_COUNTS = 2.0 / math.sqrt(12.0)
INPUT_MODELS = ('command', 'md25_ticks')


def naive_tilt(fx, fz):
    """Return the tilt (rad) the specific force alone implies: atan2(-f_x, f_z)."""
    return math.atan2(-fx, fz)


@dataclasses.dataclass
class EstimatorConfig:
    """Tuning of the tilt filter; None means derived from the vehicle parameters."""

    # Accelerometer noise (m/s^2 rms per sample); default from imu.noise_counts.
    accel_noise_mps2: float = None
    # Low-pass bandwidth of the accelerometer (Hz); 0 disables the filter state.
    accel_bandwidth_hz: float = None
    # |f| at or above this (m/s^2) counts as saturated; default from the code limit.
    accel_saturation_mps2: float = None
    # Encoder measurement noise (rad rms); default ENCODER_NOISE_COUNTS counts of the
    # vehicle file's encoder.
    encoder_noise_rad: float = None
    # Continuous process noise: wheel and tilt acceleration model error (rad/s^2 per
    # sqrt(Hz)) and the input offset's random walk (V per sqrt(s)).
    wheel_accel_noise: float = 5.0
    tilt_accel_noise: float = 0.2
    offset_walk_v: float = 8.0
    # White noise on the volts the filter predicts with (V rms per period): what it
    # does not know of the applied volts (the MD25's tick phase); 0: none.
    input_noise_v: float = 0.0
    # The volts it predicts with: 'command' the volts of the bytes written, 'md25_ticks'
    # the MD25's expected output for them (bytes, ramp, ticks; md25_input_model.py),
    # with its variance over the unknown tick phase as further input noise.
    input_model: str = 'command'
    # That variance's standard deviation is taken times this (1: the model's own).
    input_spread_scale: float = 1.0
    friction_feedforward: bool = True
    # Relative wheel rate (rad/s) below which a wheel counts as at rest.
    friction_smoothing_rad_s: float = 0.02
    innovation_gate_sigma: float = 6.0
    # False: the accelerometer update leaves the tilt rate and the input offset to the
    # model and the encoders (its gain on them is zeroed), so that a push's body
    # acceleration cannot be read as an offset torque that tilts the body back.
    accel_corrects_rate_offset: bool = True
    # Stroke grid of precomputed models (points over [0, stroke]).
    q_grid_points: int = 9
    initial_tilt_std_rad: float = 0.05


@dataclasses.dataclass(frozen=True)
class TiltEstimate:
    """
    One estimate: tilt (rad), tilt rate (rad/s), their variances, and health.

    The wheel fields are the absolute wheel angles (encoder + tilt) and rates the
    filters give; `innovation_sigma` is the last accelerometer innovation in standard
    deviations (nan when none was used); `accel_used` says whether it was.
    """

    theta_rad: float
    rate_rad_s: float
    theta_var: float
    rate_var: float
    ok: bool
    wheel_l_rad: float = 0.0
    wheel_r_rad: float = 0.0
    wheel_l_rate: float = 0.0
    wheel_r_rate: float = 0.0
    input_offset_v: float = 0.0
    innovation_sigma: float = float('nan')
    accel_used: bool = False


def _solve_2x2(a, b):
    """Return x with a x = b for a 2x2 list `a`: Gaussian elimination, partial pivoting."""
    (a00, a01), (a10, a11) = a
    b0, b1 = b
    if abs(a10) > abs(a00):
        a00, a01, a10, a11, b0, b1 = a10, a11, a00, a01, b1, b0
    scale = a10 / a00
    x1 = (b1 - scale * b0) / (a11 - scale * a01)
    return [(b0 - a01 * x1) / a00, x1]


class _Kalman:
    """
    Discrete linear Kalman filter with scalar updates.

    It runs once or twice per control sample in both the sim and the controller, on
    3x3 and 6x6 matrices where numpy's per-call overhead is most of the cost, so it
    keeps the number of numpy calls low; every product is the one the textbook form
    gives, in the same order, so the numbers are the same bit for bit.
    """

    def __init__(self, x0, p0):
        self.x = np.array(x0, dtype=float)
        self.p = np.array(p0, dtype=float)
        self._eye = np.eye(len(self.x))

    def predict(self, phi, gam_col, u, qd):
        """Propagate one period: `gam_col` is the input column gam[:, 0]."""
        self.x = phi @ self.x + gam_col * u
        self.p = phi @ self.p @ phi.T + qd

    def update(self, h, y_pred_extra, y, r, gate_sigma, gain_mask=None):
        """
        Update with y = h x + extra; return the innovation in sigmas and whether used.

        `gain_mask` (0/1 per state) zeroes the gain on some states: a suboptimal gain,
        whose covariance the Joseph form still gives exactly.
        """
        p = self.p
        s = float(h @ p @ h + r)
        innov = y - (float(h @ self.x) + y_pred_extra)
        sigma = innov / math.sqrt(s)
        if gate_sigma is not None and abs(sigma) > gate_sigma:
            return sigma, False
        k = (p @ h) / s
        if gain_mask is not None:
            k = k * gain_mask
        self.x = self.x + k * innov
        # k[:, None] * v is np.outer(k, v), without its ravel and reshape calls.
        kcol = k[:, None]
        ikh = self._eye - kcol * h
        # Joseph form keeps P symmetric positive definite in float arithmetic.
        self.p = ikh @ p @ ikh.T + r * (kcol * k)
        return sigma, True


class TiltEstimator:
    """Kalman tilt estimator (module docstring) at a fixed update period."""

    def __init__(self, params, period_s, config=None):
        """Create for `params` (VehicleParams) updating every `period_s` seconds."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s must be positive, got {period_s}')
        self.params = params
        self.period_s = float(period_s)
        cfg = config if config is not None else EstimatorConfig()
        part = variants.variant(params.imu_variant)
        g = params.gravity
        counts_per_g = part.counts_per_g
        if cfg.accel_noise_mps2 is None:
            # Noise plus the 13-bit quantisation (one count / sqrt(12)).
            counts = math.sqrt(params.imu_noise_counts ** 2 + 1.0 / 12.0)
            cfg.accel_noise_mps2 = counts / counts_per_g * g
        if cfg.accel_bandwidth_hz is None:
            cfg.accel_bandwidth_hz = part.bandwidth_hz
        if cfg.accel_saturation_mps2 is None:
            cfg.accel_saturation_mps2 = (COUNT_MAX - 0.5) / counts_per_g * g
        if cfg.encoder_noise_rad is None:
            cfg.encoder_noise_rad = params.encoder_count_rad * ENCODER_NOISE_COUNTS
        for name in ('accel_noise_mps2', 'accel_saturation_mps2', 'encoder_noise_rad',
                     'wheel_accel_noise', 'tilt_accel_noise', 'offset_walk_v',
                     'friction_smoothing_rad_s', 'innovation_gate_sigma',
                     'initial_tilt_std_rad'):
            value = getattr(cfg, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'estimator {name} must be positive, got {value}')
        if cfg.input_model not in INPUT_MODELS:
            raise ValueError(f'estimator input_model must be one of {", ".join(INPUT_MODELS)}, '
                             f'got {cfg.input_model!r}')
        if not (math.isfinite(cfg.input_noise_v) and cfg.input_noise_v >= 0.0):
            raise ValueError(f'estimator input_noise_v must be >= 0, got {cfg.input_noise_v}')
        if not (math.isfinite(cfg.input_spread_scale) and cfg.input_spread_scale >= 0.0):
            raise ValueError(f'estimator input_spread_scale must be >= 0, got '
                             f'{cfg.input_spread_scale}')
        if not (math.isfinite(cfg.accel_bandwidth_hz) and cfg.accel_bandwidth_hz >= 0.0):
            raise ValueError(f'estimator accel_bandwidth_hz must be >= 0, got '
                             f'{cfg.accel_bandwidth_hz}')
        if int(cfg.q_grid_points) < 2:
            raise ValueError(f'estimator q_grid_points must be >= 2, got {cfg.q_grid_points}')
        self.config = cfg
        # The board keeps its output across a filter restart: the model is not reset.
        self._board = (Md25InputModel(self.period_s, params.motor_battery_voltage)
                       if cfg.input_model == 'md25_ticks' else None)
        self._friction_v = linear_model.friction_volts(params)
        self._q_grid = np.linspace(0.0, params.actuator_stroke, int(cfg.q_grid_points))
        self._common = [self._common_matrices(q) for q in self._q_grid]
        self._diff = [self._diff_matrices(q) for q in self._q_grid]
        self._full = []
        # e maps (left, right, tilt) rates to the wheels' rates relative to the body.
        e = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, -1.0]])
        for q in self._q_grid:
            model = linear_model.upright_model(params, q)
            minv = np.linalg.inv(model.mass)
            gmat = e @ minv @ model.input_matrix
            # Plain lists: the friction model runs on 3-vectors every period, where
            # float arithmetic costs a fraction of numpy's per-call overhead.
            self._full.append((minv.tolist(), (-model.stiffness).tolist(),
                               model.damping.tolist(), model.input_matrix.tolist(),
                               gmat.tolist()))
        # The stroke changes only while the payload moves: the models interpolated at
        # the last stroke (and the nearest grid model for the friction) are kept.
        self._grid_list = self._q_grid.tolist()
        self._models_q = None
        self._models = None
        self._full_q = None
        self._full_at_q = None
        self._h_enc_c = np.array([1.0, -1.0, 0.0, 0.0, 0.0, 0.0])
        self._h_enc_d = np.array([1.0, 0.0, 0.0])
        # The states the accelerometer update may correct: [c, theta, c', theta', u_off, f_x].
        self._accel_mask = (None if cfg.accel_corrects_rate_offset
                            else np.array([1.0, 1.0, 1.0, 0.0, 0.0, 1.0]))
        self.reset()

    # -- model matrices ---------------------------------------------------------------

    def _common_matrices(self, q):
        p = self.params
        cfg = self.config
        mode = linear_model.upright_model(p, q).common
        a4, b4 = mode.a, mode.b
        c_acc = p.wheel_radius * a4[2] + p.imu_height * a4[3]
        c_acc = c_acc + np.array([0.0, -p.gravity, 0.0, 0.0])
        d_acc = float(p.wheel_radius * b4[2, 0] + p.imu_height * b4[3, 0])
        a = np.zeros((6, 6))
        b = np.zeros((6, 1))
        a[:4, :4] = a4
        a[:4, 4] = b4[:, 0]
        b[:4, 0] = b4[:, 0]
        filtered = cfg.accel_bandwidth_hz > 0.0
        if filtered:
            w_f = 2.0 * math.pi * cfg.accel_bandwidth_hz
            a[5, :4] = w_f * c_acc
            a[5, 4] = w_f * d_acc
            a[5, 5] = -w_f
            b[5, 0] = w_f * d_acc
        phi, gam = linear_model.discretise(a, b, self.period_s)
        g_noise = np.zeros((6, 3))
        g_noise[2, 0] = cfg.wheel_accel_noise
        g_noise[3, 1] = cfg.tilt_accel_noise
        g_noise[4, 2] = cfg.offset_walk_v
        qd = g_noise @ g_noise.T * self.period_s + gam @ gam.T * cfg.input_noise_v ** 2
        if filtered:
            h_acc = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
            d_meas = 0.0
        else:
            h_acc = np.concatenate([c_acc, [d_acc, 0.0]])
            d_meas = d_acc
        return phi, gam, qd, h_acc, d_meas

    def common_model(self, payload_q_m):
        """
        Return the pitch filter's model at stroke Q (m): (phi, gamma, qd, h, r, d).

        h stacks its measurement rows (mean encoder angle, accelerometer x), r their
        variances and d the accelerometer row's feed-through of the volts: what a
        linear analysis of the filter in the loop needs (gain_design).
        """
        phi, gam, qd, h_acc, d_meas = self._common_matrices(
            min(max(float(payload_q_m), 0.0), self.params.actuator_stroke))
        cfg = self.config
        return (phi, gam[:, 0], qd, np.vstack([self._h_enc_c, h_acc]),
                np.array([0.5 * cfg.encoder_noise_rad ** 2, cfg.accel_noise_mps2 ** 2]), d_meas)

    def _diff_matrices(self, q):
        cfg = self.config
        mode = linear_model.upright_model(self.params, q).differential
        a = np.zeros((3, 3))
        b = np.zeros((3, 1))
        a[:2, :2] = mode.a
        a[:2, 2] = mode.b[:, 0]
        b[:2, 0] = mode.b[:, 0]
        phi, gam = linear_model.discretise(a, b, self.period_s)
        g_noise = np.zeros((3, 2))
        g_noise[1, 0] = cfg.wheel_accel_noise
        g_noise[2, 1] = cfg.offset_walk_v
        return phi, gam, (g_noise @ g_noise.T * self.period_s
                          + gam @ gam.T * cfg.input_noise_v ** 2)

    def _at_q(self, table, q):
        q = min(max(float(q), 0.0), self.params.actuator_stroke)
        grid = self._grid_list
        # bisect_left is np.searchsorted's default side, on the same floats.
        i = min(max(bisect.bisect_left(grid, q) - 1, 0), len(grid) - 2)
        f = (q - grid[i]) / (grid[i + 1] - grid[i])
        return tuple(x if isinstance(x, float) else (1.0 - f) * x + f * y
                     for x, y in zip(table[i], table[i + 1]))

    def _models_at(self, q):
        """Return the common and differential filter matrices at stroke q (m), cached."""
        if q != self._models_q:
            phi_c, gam_c, qd_c, h_acc, d_meas = self._at_q(self._common, q)
            phi_d, gam_d, qd_d = self._at_q(self._diff, q)
            self._models = ((phi_c, gam_c[:, 0], qd_c, h_acc, d_meas),
                            (phi_d, gam_d[:, 0], qd_d))
            self._models_q = q
        return self._models

    def _full_model_at(self, q):
        """Return the grid model nearest to stroke q (m), cached."""
        if q != self._full_q:
            self._full_at_q = self._full[int(np.argmin(np.abs(self._q_grid - q)))]
            self._full_q = q
        return self._full_at_q

    # -- public API ----------------------------------------------------------------------

    def reset(self, theta_rad=0.0, wheel_rel_rad=None):
        """Restart the filter at tilt `theta_rad` and the given relative wheel angles."""
        cfg = self.config
        rel_l, rel_r = wheel_rel_rad if wheel_rel_rad is not None else (0.0, 0.0)
        c = 0.5 * (rel_l + rel_r) + theta_rad
        x0 = [c, theta_rad, 0.0, 0.0, 0.0, -self.params.gravity * theta_rad]
        p0 = np.diag([cfg.encoder_noise_rad ** 2 + cfg.initial_tilt_std_rad ** 2,
                      cfg.initial_tilt_std_rad ** 2, 0.05, 0.05, 1.0, 1.0])
        self._kc = _Kalman(x0, p0)
        self._kd = _Kalman([0.5 * (rel_r - rel_l), 0.0, 0.0], np.diag([1e-4, 0.05, 1.0]))
        self._have_encoders = wheel_rel_rad is not None
        self.last = None

    def take_state(self, other):
        """Continue from the estimate of `other`, a filter of the same states on another model."""
        self._kc = _Kalman(other._kc.x, other._kc.p)
        self._kd = _Kalman(other._kd.x, other._kd.p)
        self._have_encoders = other._have_encoders
        if self._board is not None and other._board is not None:
            self._board = other._board
        self.last = other.last

    def _friction_inputs(self, volts, q):
        """
        Return the Coulomb friction as (common, differential) voltage equivalents.

        A Karnopp-style stick-slip model on the filter's own state: a slipping wheel
        gets -tc sign(w); a wheel that is (or would within this period come) at rest
        gets the torque that keeps it there, while that stays within tc.
        """
        if not self.config.friction_feedforward or self._friction_v <= 0.0:
            return 0.0, 0.0
        minv, neg_stiff, damp, inp, g = self._full_model_at(q)
        xc0, xc1, xc2, xc3, xc4 = self._kc.x.tolist()[:5]
        xd0, xd1, xd2 = self._kd.x.tolist()
        vel_l = xc2 - xd1
        vel_r = xc2 + xd1
        pos_l, pos_r = xc0 - xd0, xc0 + xd0
        drive_l, drive_r = volts[0] + (xc4 - xd2), volts[1] + (xc4 + xd2)
        # The generalised force -K pos - D vel + B drive, then M^-1 of it.
        force = [ks[0] * pos_l + ks[1] * pos_r + ks[2] * xc1
                 - (ds[0] * vel_l + ds[1] * vel_r + ds[2] * xc3)
                 + (bs[0] * drive_l + bs[1] * drive_r)
                 for ks, ds, bs in zip(neg_stiff, damp, inp)]
        acc = [ms[0] * force[0] + ms[1] * force[1] + ms[2] * force[2] for ms in minv]
        # e @ v with e = [[1, 0, -1], [0, 1, -1]]: the wheels relative to the body.
        w_rel = (vel_l - xc3, vel_r - xc3)
        a0 = (acc[0] - acc[2], acc[1] - acc[2])
        fv = self._friction_v
        period = self.period_s
        f = [0.0, 0.0]
        stuck = []
        for k in (0, 1):
            if abs(w_rel[k]) > self.config.friction_smoothing_rad_s:
                f[k] = -fv * math.copysign(1.0, w_rel[k])
                # Slipping, but would reach rest within the period: treat as sticking.
                w_end = w_rel[k] + period * (a0[k] + g[k][k] * f[k])
                if w_end * w_rel[k] < 0.0:
                    stuck.append(k)
            else:
                stuck.append(k)
        if stuck:
            rhs = [-a0[k] - (w_rel[k] / period) for k in stuck]
            if len(stuck) == 1:
                # One wheel sticks; the other slips and drives it through gmat.
                k = stuck[0]
                f_stick = [(rhs[0] - g[k][1 - k] * f[1 - k]) / g[k][k]]
            else:
                f_stick = _solve_2x2(g, rhs)
            for j, k in enumerate(stuck):
                if abs(f_stick[j]) <= fv:
                    f[k] = f_stick[j]
                else:
                    # Breaks away: friction opposes the drive at its full value.
                    f[k] = -fv * math.copysign(1.0, -f_stick[j])
        return 0.5 * (f[0] + f[1]), 0.5 * (f[1] - f[0])

    def update(self, accel_xz, wheel_rel_rad, applied_volts, payload_q_m, exact_volts=False):
        """
        Advance one period and fuse one sample; return a TiltEstimate.

        accel_xz: (f_x, f_z) specific force in the body frame (m/s^2) or None;
        wheel_rel_rad: (left, right) encoder angles relative to the body (rad) or None;
        applied_volts: (left, right) volts of the bytes written for the period that just
        ended (with input_model 'md25_ticks' the filter predicts with the MD25's
        expected output for them), or with `exact_volts` the volts really applied
        over it (a simulator without the MD25 stage);
        payload_q_m: the payload stroke (m), which selects the model.
        """
        cfg = self.config
        v_l, v_r = applied_volts
        v_l, v_r = float(v_l), float(v_r)
        if not (math.isfinite(v_l) and math.isfinite(v_r)):
            raise ValueError(f'applied_volts must be finite, got {applied_volts}')
        spread = None
        if self._board is not None and not exact_volts:
            v_l, v_r = self._board.period(v_l, v_r)
            scale2 = cfg.input_spread_scale ** 2
            spread = (scale2 * self._board.common_var_v2, scale2 * self._board.diff_var_v2)
        q = float(payload_q_m) if payload_q_m is not None else 0.0
        if not math.isfinite(q):
            q = 0.0
        (phi_c, gam_c, qd_c, h_acc, d_meas), (phi_d, gam_d, qd_d) = self._models_at(q)
        f_c, f_d = self._friction_inputs((v_l, v_r), q)
        u_c = 0.5 * (v_l + v_r) + f_c
        u_d = 0.5 * (v_r - v_l) + f_d
        if wheel_rel_rad is not None:
            rel_l, rel_r = wheel_rel_rad
            rel_l, rel_r = float(rel_l), float(rel_r)
        if wheel_rel_rad is not None and not self._have_encoders:
            # First encoder sample: anchor the wheel angles on it rather than on zero.
            self._kc.x[0] = 0.5 * (rel_l + rel_r) + self._kc.x[1]
            self._kd.x[0] = 0.5 * (rel_r - rel_l)
            self._have_encoders = True
        if spread is not None:
            # What the model does not know of this period's volts (the tick phase)
            # enters as noise through the input columns.
            qd_c = qd_c + spread[0] * np.outer(gam_c, gam_c)
            qd_d = qd_d + spread[1] * np.outer(gam_d, gam_d)
        self._kc.predict(phi_c, gam_c, u_c, qd_c)
        self._kd.predict(phi_d, gam_d, u_d, qd_d)
        enc_ok = False
        if wheel_rel_rad is not None:
            if math.isfinite(rel_l) and math.isfinite(rel_r):
                r_enc = 0.5 * cfg.encoder_noise_rad ** 2
                self._kc.update(self._h_enc_c, 0.0, 0.5 * (rel_l + rel_r), r_enc, None)
                self._kd.update(self._h_enc_d, 0.0, 0.5 * (rel_r - rel_l), r_enc, None)
                enc_ok = True
        accel_used = False
        sigma = float('nan')
        if accel_xz is not None:
            fx, fz = accel_xz
            fx, fz = float(fx), float(fz)
            sat = cfg.accel_saturation_mps2
            if math.isfinite(fx) and math.isfinite(fz) and abs(fx) < sat and abs(fz) < sat:
                sigma, accel_used = self._kc.update(h_acc, d_meas * u_c, fx,
                                                    cfg.accel_noise_mps2 ** 2,
                                                    cfg.innovation_gate_sigma,
                                                    self._accel_mask)
        pc = self._kc.p
        xc = self._kc.x.tolist()
        xd = self._kd.x.tolist()
        ok = (all(map(math.isfinite, xc)) and bool(np.isfinite(pc).all())
              and all(map(math.isfinite, xd)))
        est = TiltEstimate(
            theta_rad=xc[1], rate_rad_s=xc[3],
            theta_var=pc.item(1, 1), rate_var=pc.item(3, 3),
            ok=ok and (enc_ok or self._have_encoders),
            wheel_l_rad=xc[0] - xd[0], wheel_r_rad=xc[0] + xd[0],
            wheel_l_rate=xc[2] - xd[1], wheel_r_rate=xc[2] + xd[1],
            input_offset_v=xc[4], innovation_sigma=float(sigma),
            accel_used=accel_used)
        self.last = est
        return est
