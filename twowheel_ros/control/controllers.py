"""
Balance controllers with the paper's loop structure: `PaperPd` and `Lqr`.

Both controllers share one law, written in the modes of `linear_model`: the common
(pitch) mode c = (dL + dR) / 2 and the differential (yaw) mode w = (dR - dL) / 2, with
wheel errors e_k = ref_k - d_k on the absolute wheel angles (encoder angle + tilt):

    V_pd,c = kp_c e_c + kd_c e_c' + kp_t (theta - theta_ff) + kd_t theta' + V_ff,c
    V_pd,w = kp_w e_w + kd_w e_w' + ki_w sum(T e_w) + V_ff,w
    V_L = V_c - V_w,  V_R = V_c + V_w

With kp_c = kp_w and kd_c = kd_w this is exactly the paper: a PD loop per wheel minus
a tilt PD (whose error is 0 - theta) subtracted from both. Each mode's output then
passes a first-order output stage V_k = V_{k-1} + alpha (V_pd - V_{k-1}) (alpha = 1:
none, the paper), then saturation to +-max volts and a rate limit that matches the
MD25 ramp. The output stage's state is the voltage actually sent, so saturation and
the rate limit cannot wind it up. `Lqr` uses the same law with gains designed from the
model (`gain_design`) and scheduled over the payload stroke Q, including the yaw
integral ki_w (V per rad s; `PaperPd` has none): it removes the yaw error that the
Coulomb friction left to the PD (doc/decisions/yaw-integral.md). The integral
is kept in volts, frozen in the direction the output limits cut, bounded, cleared by
`reset`, has a dead band while a held heading's wheels stick (`_integrate_diff`), and is
cleared when a held heading's wheels pass their target (`_clear_passed_diff_integral`).
`Lqr` also has a recovery mode: slower pitch gains that take over at a large tilt,
where the slew-limited tracking gains fall (`Lqr`, `RecoveryMode`).
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.control import friction_compensation
from twowheel_ros.control.rate_limit import slew
from twowheel_ros.devices.md25 import output as md25_output

FRICTION_FF_MODES = ('reference', 'state', 'drive', 'slip')
# Below this yaw reference rate (rad/s) the reference holds a heading, and the yaw
# integrator ignores the error inside its dead band.
DIFF_HOLD_RATE_RAD_S = 0.01

_GAIN_FIELDS = ('wheel_common_kp', 'wheel_common_kd', 'wheel_diff_kp', 'wheel_diff_kd',
                'tilt_kp', 'tilt_kd', 'common_alpha', 'diff_alpha',
                'common_ff_v_per_rad_s', 'tilt_ff_rad_per_rad_s', 'diff_ff_v_per_rad_s',
                'wheel_diff_ki')


@dataclasses.dataclass(frozen=True)
class ControllerGains:
    """
    Gains of the modal balance law (module docstring).

    Units: wheel kp in V/rad, kd in V s/rad (on absolute wheel-angle errors), the
    differential ki in V/(rad s) (on the yaw error's integral; 0 = none); tilt kp in
    V/rad, kd in V s/rad (on theta, positive = leaning forward); alphas dimensionless
    per control period in (0, 2) (1 = no output stage); feedforward per unit of the
    reference rate: V per rad/s and rad of steady tilt per rad/s.
    """

    wheel_common_kp: float
    wheel_common_kd: float
    wheel_diff_kp: float
    wheel_diff_kd: float
    tilt_kp: float
    tilt_kd: float
    common_alpha: float = 1.0
    diff_alpha: float = 1.0
    common_ff_v_per_rad_s: float = 0.0
    tilt_ff_rad_per_rad_s: float = 0.0
    diff_ff_v_per_rad_s: float = 0.0
    wheel_diff_ki: float = 0.0

    def __post_init__(self):
        """Validate: every gain finite, alphas in (0, 2)."""
        for name in _GAIN_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ValueError(f'gain {name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'gain {name} must be finite, got {value}')
        for name in ('common_alpha', 'diff_alpha'):
            value = getattr(self, name)
            if not 0.0 < value < 2.0:
                raise ValueError(f'gain {name} must be in (0, 2) (1 = no output stage), '
                                 f'got {value}')
        if self.wheel_diff_ki < 0.0:
            # A negative integral gain pushes the yaw error further: never stable.
            raise ValueError(f'gain wheel_diff_ki must be >= 0, got {self.wheel_diff_ki}')

    def as_dict(self):
        """Return the gains as a plain dict of floats."""
        return {name: float(getattr(self, name)) for name in _GAIN_FIELDS}

    @classmethod
    def from_dict(cls, data):
        """Build gains from a dict (unknown keys are an error)."""
        unknown = set(data) - set(_GAIN_FIELDS)
        if unknown:
            raise ValueError(f'unknown gain names: {", ".join(sorted(unknown))}')
        return cls(**{k: float(v) for k, v in data.items()})

    def replace(self, **changes):
        """Return a validated copy with some gains changed."""
        return dataclasses.replace(self, **changes)

    def common_row(self):
        """
        Return the pitch law before the output stage as a row on [c, theta, c', theta'].

        c is the mean absolute wheel angle; the law acts on the wheel errors (reference
        less angle), so a row on the state has the wheel gains negated.
        """
        return [-self.wheel_common_kp, self.tilt_kp, -self.wheel_common_kd, self.tilt_kd]

    @staticmethod
    def field_names():
        """Return the gain names in their fixed order."""
        return _GAIN_FIELDS

    def blend(self, other, fraction):
        """Return the linear interpolation (1 - f) self + f other."""
        f = float(fraction)
        return ControllerGains(**{n: (1.0 - f) * getattr(self, n) + f * getattr(other, n)
                                  for n in _GAIN_FIELDS})


class GainSchedule:
    """Gains tabulated over the payload stroke Q and interpolated linearly."""

    def __init__(self, q_points_m, gains):
        """Create from increasing stroke points (m) and one ControllerGains per point."""
        q = [float(v) for v in q_points_m]
        if len(q) < 1 or len(q) != len(gains):
            raise ValueError(f'a gain schedule needs one ControllerGains per stroke point, '
                             f'got {len(q)} points and {len(gains)} gains')
        if any(not math.isfinite(v) for v in q):
            raise ValueError(f'gain schedule stroke points must be finite, got {q}')
        if any(b <= a for a, b in zip(q, q[1:])):
            raise ValueError(f'gain schedule stroke points must increase strictly, got {q}')
        for g in gains:
            if not isinstance(g, ControllerGains):
                raise ValueError(f'gain schedule entries must be ControllerGains, got {g!r}')
        self.q_points_m = tuple(q)
        self.gains = tuple(gains)
        self._last = (None, None)

    def at(self, payload_q_m):
        """Return the gains at stroke `payload_q_m` (clamped to the table's ends)."""
        q = float(payload_q_m)
        if not math.isfinite(q):
            raise ValueError(f'payload_q_m must be finite, got {payload_q_m}')
        # The stroke only changes while the payload moves, and a control step asks for
        # the gains at its stroke twice (the law, the status): a blend costs ~12 us.
        last_q, last_gains = self._last
        if q == last_q:
            return last_gains
        pts = self.q_points_m
        if q <= pts[0]:
            gains = self.gains[0]
        elif q >= pts[-1]:
            gains = self.gains[-1]
        else:
            i = int(np.searchsorted(pts, q)) - 1
            f = (q - pts[i]) / (pts[i + 1] - pts[i])
            gains = self.gains[i].blend(self.gains[i + 1], f)
        self._last = (q, gains)
        return gains

    def to_param_dict(self, prefix='lqr_'):
        """Return the schedule as flat lists: {'gain_schedule_q_m': [...], prefix + name: ...}."""
        out = {'gain_schedule_q_m': list(self.q_points_m)}
        for name in _GAIN_FIELDS:
            out[prefix + name] = [float(getattr(g, name)) for g in self.gains]
        return out

    @classmethod
    def from_param_dict(cls, data, prefix='lqr_'):
        """Build from the flat form of `to_param_dict` (the gains named with `prefix`)."""
        if 'gain_schedule_q_m' not in data:
            raise ValueError('gain schedule: missing gain_schedule_q_m')
        q = list(data['gain_schedule_q_m'])
        gains = []
        for i in range(len(q)):
            values = {}
            for name in _GAIN_FIELDS:
                key = prefix + name
                if key not in data:
                    raise ValueError(f'gain schedule: missing {key}')
                if len(data[key]) != len(q):
                    raise ValueError(f'gain schedule: {key} has {len(data[key])} entries, '
                                     f'gain_schedule_q_m has {len(q)}')
                values[name] = float(data[key][i])
            gains.append(ControllerGains(**values))
        return cls(q, gains)


@dataclasses.dataclass
class ControllerLimits:
    """Output limits: max |volts| (V), slew rate (V/s), friction feedforward."""

    max_volts: float = 12.0
    ramp_v_per_s: float = md25_output.ramp_v_per_s(12.0)
    # Fraction of the known Coulomb friction voltage fed forward in the common (pitch)
    # and the differential (yaw) mode, the relative wheel rate (rad/s) above which a
    # wheel counts as slipping, and the band (V) of the law's output over which the
    # at-rest feedforward ramps (a hard sign chatters). The modes differ because a
    # wrong friction sign in pitch feeds the rocking, while in yaw the uncompensated
    # friction is what the yaw loop must hold (lqr: its yaw integral). Mode 'drive'
    # (`_friction_ff`) applies to the pitch share only; the yaw share follows 'state'.
    friction_ff_fraction: float = 0.0
    diff_friction_ff_fraction: float = 0.0
    friction_volts: float = 0.0
    friction_smoothing_rad_s: float = 0.2
    friction_band_v: float = 0.3
    friction_ff_mode: str = 'reference'
    # Mode 'slip' (friction_compensation): the share fed forward while a wheel is stuck
    # (friction_ff_fraction is the share while it slips), and the relative wheel rate
    # (rad/s) at which a wheel starts to count as slipping and below which it counts as
    # stuck again.
    friction_breakaway_fraction: float = 1.0
    # Mode 'slip': the share fed forward while a wheel slips against the law's push.
    friction_brake_fraction: float = 0.0
    friction_slip_on_rad_s: float = 0.3
    friction_slip_off_rad_s: float = 0.1
    # Share of the friction voltage added as a square wave that changes sign at every
    # MD25 tick (0 = none).
    friction_dither_fraction: float = 0.0
    # Fraction of the estimated input offset cancelled (a disturbance observer).
    offset_compensation: float = 0.0
    # Bound (V) on the yaw integrator's share of the law: it holds the uncompensated
    # friction (0.44 V at the loop's yaw share of 0.6) and little more, so a long blocked wheel
    # cannot store a large kick.
    diff_integral_limit_v: float = 1.5
    # Yaw error (rad) the integrator ignores: the part of |e_w| beyond it is integrated.
    diff_integral_deadband_rad: float = 0.0

    def validate(self):
        """Raise ValueError naming the limit that is out of range."""
        for name in ('max_volts', 'ramp_v_per_s', 'friction_smoothing_rad_s',
                     'friction_band_v', 'diff_integral_limit_v'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a positive finite number, got {value}')
        for name in ('friction_slip_on_rad_s', 'friction_slip_off_rad_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be >= 0, got {value}')
        if self.friction_slip_off_rad_s > self.friction_slip_on_rad_s:
            raise ValueError(f'friction_slip_off_rad_s ({self.friction_slip_off_rad_s}) must '
                             f'not exceed friction_slip_on_rad_s '
                             f'({self.friction_slip_on_rad_s})')
        for name in ('friction_ff_fraction', 'diff_friction_ff_fraction',
                     'friction_breakaway_fraction', 'friction_brake_fraction',
                     'friction_dither_fraction'):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.5):
                raise ValueError(f'{name} must be in [0, 1.5], got {value}')
        if self.friction_ff_mode not in FRICTION_FF_MODES:
            raise ValueError(f'friction_ff_mode must be one of {", ".join(FRICTION_FF_MODES)}, '
                             f'got {self.friction_ff_mode!r}')
        if not (math.isfinite(self.diff_integral_deadband_rad)
                and self.diff_integral_deadband_rad >= 0.0):
            raise ValueError(f'diff_integral_deadband_rad must be >= 0, '
                             f'got {self.diff_integral_deadband_rad}')
        if not (math.isfinite(self.friction_volts) and self.friction_volts >= 0.0):
            raise ValueError(f'friction_volts must be >= 0, got {self.friction_volts}')


@dataclasses.dataclass
class ControlInput:
    """One sample's references and state estimate (absolute wheel angles, rad, rad/s)."""

    ref_l_rad: float
    ref_r_rad: float
    ref_l_rate: float
    ref_r_rate: float
    wheel_l_rad: float
    wheel_r_rad: float
    wheel_l_rate: float
    wheel_r_rate: float
    tilt_rad: float
    tilt_rate: float
    # The estimator's input offset (V, common mode): torques the model does not know.
    input_offset_v: float = 0.0
    # Feedforward of the reference's common acceleration: the lean (rad) and the common
    # voltage (V) it needs beyond the rate terms of the gains.
    accel_ff_tilt_rad: float = 0.0
    accel_ff_v: float = 0.0


class ModalBalanceController:
    """The shared law; subclasses choose where the gains come from."""

    name = 'modal'
    # `Lqr`'s RecoveryMode and how far (0..1) the gains are blended toward it; class
    # defaults so that code reading them (the status, a gain change carrying the blend
    # over) needs no check for the law's kind.
    recovery = None
    recovery_fraction = 0.0

    def __init__(self, period_s, limits=None):
        """Create with the control period (s) and output limits."""
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s must be positive, got {period_s}')
        self.period_s = float(period_s)
        self.limits = limits if limits is not None else ControllerLimits()
        self.limits.validate()
        self._slip = (friction_compensation.SlipLatch(), friction_compensation.SlipLatch())
        self._dither = friction_compensation.TickDither(self.period_s)
        self.reset()
        self.last_terms = {}
        self.last_gains = None

    def gains_at(self, payload_q_m):
        """Return the ControllerGains in force at stroke Q."""
        raise NotImplementedError

    def integrates_yaw(self):
        """Return True if the law has a yaw integrator (a nonzero ki anywhere)."""
        return False

    def reset(self, volts_l=0.0, volts_r=0.0, diff_integral_v=0.0):
        """Reset the output stage to the given voltages (V) and the yaw integrator (V)."""
        self._v_common = 0.5 * (volts_l + volts_r)
        self._v_diff = 0.5 * (volts_r - volts_l)
        self._last_out = (float(volts_l), float(volts_r))
        self.diff_integral_v = float(diff_integral_v)
        for latch in self._slip:
            latch.reset()
        self._dither.reset()

    def _friction_ff(self, w_rel, v_wheel, ref_rate, mode):
        """
        Return the Coulomb friction feedforward for one wheel (V, at full friction).

        `compute` scales its common and differential parts by their fractions.

        Mode 'reference': fv sign of the reference wheel rate (smoothed), a pure
        feedforward that cannot destabilise the loop. Mode 'state' uses that too while
        the reference moves faster than the slip threshold; otherwise, for a wheel at
        rest (|w_rel| below the threshold) it adds fv in the direction the law pushes
        (ramped over a small band), so a stuck wheel answers as if friction-free, and
        while the wheel slips it cancels fv sign(w_rel). Mode 'drive' never looks at
        the reference: at rest it pushes the law's way like 'state'; slipping, it adds
        fv in the law's direction while the law drives the motion and nothing while it
        brakes it (the friction then brakes too). So it never opposes the law and flips
        by fv, not 2 fv, when the wheel reverses. The reference sign is wrong for the
        pitch mode whenever the body must first lean against the motion: to start
        backward the wheels first roll forward, and a backward feedforward then holds
        them stuck while the body falls back. In a turn the two wheels' reference signs
        cancel in the pitch share, which then gets no friction feedforward at all
        (doc/decisions/friction-feedforward.md).
        """
        lim = self.limits
        fv = lim.friction_volts
        if fv <= 0.0:
            return 0.0
        # A wheel commanded to move faster than the slip threshold: friction opposes
        # the commanded motion, so 'state' uses the reference sign (robust for the
        # yaw share while turning); near rest, and always for 'drive', the law decides.
        if mode == 'reference' or (mode == 'state'
                                   and abs(ref_rate) > lim.friction_smoothing_rad_s):
            return fv * math.tanh(ref_rate / lim.friction_smoothing_rad_s)
        slipping = abs(w_rel) > lim.friction_smoothing_rad_s
        if slipping and mode == 'state':
            return math.copysign(fv, w_rel)
        if slipping and w_rel * v_wheel < 0.0:
            return 0.0
        return fv * _clamp(v_wheel / lim.friction_band_v, -1.0, 1.0)

    def _slip_ff(self, w_l, w_r, v_l, v_r):
        """Return mode 'slip''s pitch friction feed-forward (V, shares applied) per wheel."""
        lim = self.limits
        return [friction_compensation.slip_feedforward_v(
                    latch.update(w_rel, lim.friction_slip_on_rad_s,
                                 lim.friction_slip_off_rad_s),
                    v_law, lim.friction_volts, lim.friction_band_v,
                    lim.friction_ff_fraction, lim.friction_breakaway_fraction,
                    lim.friction_brake_fraction)
                for latch, w_rel, v_law in zip(self._slip, (w_l, w_r), (v_l, v_r))]

    def gains_for(self, inp, payload_q_m):
        """Return the gains the law uses for input `inp` at stroke Q (`Lqr` blends)."""
        return self.gains_at(payload_q_m)

    def compute(self, inp, payload_q_m):
        """Return (volts_l, volts_r) for one control period."""
        g = self.gains_for(inp, payload_q_m)
        self.last_gains = g
        lim = self.limits
        e_l = inp.ref_l_rad - inp.wheel_l_rad
        e_r = inp.ref_r_rad - inp.wheel_r_rad
        ed_l = inp.ref_l_rate - inp.wheel_l_rate
        ed_r = inp.ref_r_rate - inp.wheel_r_rate
        e_c = 0.5 * (e_l + e_r)
        e_w = 0.5 * (e_r - e_l)
        ed_c = 0.5 * (ed_l + ed_r)
        ed_w = 0.5 * (ed_r - ed_l)
        ref_c_rate = 0.5 * (inp.ref_l_rate + inp.ref_r_rate)
        ref_w_rate = 0.5 * (inp.ref_r_rate - inp.ref_l_rate)
        tilt_err = (inp.tilt_rad - g.tilt_ff_rad_per_rad_s * ref_c_rate
                    - inp.accel_ff_tilt_rad)
        v_wheel_c = g.wheel_common_kp * e_c + g.wheel_common_kd * ed_c
        v_tilt = g.tilt_kp * tilt_err + g.tilt_kd * inp.tilt_rate
        v_pd_c = (v_wheel_c + v_tilt + g.common_ff_v_per_rad_s * ref_c_rate
                  + inp.accel_ff_v - lim.offset_compensation * inp.input_offset_v)
        v_pd_w = (g.wheel_diff_kp * e_w + g.wheel_diff_kd * ed_w
                  + g.diff_ff_v_per_rad_s * ref_w_rate + self.diff_integral_v)
        # Friction feedforward from the law's own output, inside the output stage, so
        # its switching is smoothed by the stage and the slew limit.
        w_l = inp.wheel_l_rate - inp.tilt_rate
        w_r = inp.wheel_r_rate - inp.tilt_rate
        mode = lim.friction_ff_mode
        if mode == 'slip':
            ff_c = 0.5 * sum(self._slip_ff(w_l, w_r, v_pd_c - v_pd_w, v_pd_c + v_pd_w))
        else:
            ff_l = self._friction_ff(w_l, v_pd_c - v_pd_w, inp.ref_l_rate, mode)
            ff_r = self._friction_ff(w_r, v_pd_c + v_pd_w, inp.ref_r_rate, mode)
            ff_c = lim.friction_ff_fraction * 0.5 * (ff_l + ff_r)
        if mode in ('drive', 'slip'):
            # 'drive' and 'slip' are pitch-mode rules: the yaw share keeps the 'state' one.
            ff_l = self._friction_ff(w_l, v_pd_c - v_pd_w, inp.ref_l_rate, 'state')
            ff_r = self._friction_ff(w_r, v_pd_c + v_pd_w, inp.ref_r_rate, 'state')
        ff_w = lim.diff_friction_ff_fraction * 0.5 * (ff_r - ff_l)
        v_pd_c += ff_c
        v_pd_w += ff_w
        vc = self._v_common + g.common_alpha * (v_pd_c - self._v_common)
        vw = self._v_diff + g.diff_alpha * (v_pd_w - self._v_diff)
        dither = 0.0
        if lim.friction_dither_fraction > 0.0:
            dither = (lim.friction_dither_fraction * lim.friction_volts
                      * self._dither.next_sign())
        want_l = vc - vw + dither
        want_r = vc + vw + dither
        prev_l, prev_r = self._last_out
        step = lim.ramp_v_per_s * self.period_s
        out_l = _clamp(slew(prev_l, want_l, step), -lim.max_volts, lim.max_volts)
        out_r = _clamp(slew(prev_r, want_r, step), -lim.max_volts, lim.max_volts)
        self._last_out = (out_l, out_r)
        # The output stage's state is what was really sent: saturation and the slew
        # limit cannot wind it up.
        self._v_common = 0.5 * (out_l + out_r) - dither
        self._v_diff = 0.5 * (out_r - out_l)
        # The dead band only while the heading is held and both wheels stick: there
        # integrating a sub-band error would walk the held torque through zero
        # (stick-slip hunting); a wheel that moves has no friction to hold, and an
        # integral frozen there would leave a steady error of up to the band.
        stuck = max(abs(w_l), abs(w_r)) < lim.friction_smoothing_rad_s
        holding = abs(ref_w_rate) < DIFF_HOLD_RATE_RAD_S
        band = lim.diff_integral_deadband_rad if stuck and holding else 0.0
        if holding:
            self._clear_passed_diff_integral(e_w)
        self._integrate_diff(g.wheel_diff_ki * self.period_s * (e_w - _clamp(e_w, -band, band)),
                             0.5 * (want_r - want_l) - self._v_diff)
        self.last_terms = {
            'error_l_rad': e_l, 'error_r_rad': e_r, 'error_common_rad': e_c,
            'error_diff_rad': e_w, 'v_wheel_common': v_wheel_c, 'v_tilt': v_tilt,
            'v_pd_common': v_pd_c, 'v_pd_diff': v_pd_w,
            'friction_ff_l': ff_c - ff_w, 'friction_ff_r': ff_c + ff_w,
            'saturated': bool(out_l != want_l or out_r != want_r),
            'diff_integral_v': self.diff_integral_v,
            'recovery_fraction': self.recovery_fraction,
        }
        return out_l, out_r

    def _clear_passed_diff_integral(self, e_w):
        """
        Clear the yaw integral once a held heading's wheels have passed their target.

        Called only while the heading is held. The integral grew on the way to the target
        and pushes toward it; an error beyond the dead band on the other side means the
        wheels went past, and a push the same way, amplified by the friction feedforward
        that follows the law's direction, only drives them further while the pitch mode
        moves them. The integral starts again from the error it now sees, on the side the
        wheels must be held (doc/decisions/yaw-integral.md).
        """
        if (e_w * self.diff_integral_v < 0.0
                and abs(e_w) > self.limits.diff_integral_deadband_rad):
            self.diff_integral_v = 0.0

    def _integrate_diff(self, increment_v, clipped_v):
        """
        Add one period's yaw integral (V) unless the output stage clipped that way.

        The law used the integral up to the previous period (the design's I_k). It is
        kept in volts, so a scheduled ki changes only its growth, never its output.
        Anti-windup: a period whose differential output was cut by the slew or voltage
        limit (`clipped_v`, wanted minus sent, V) does not integrate in the direction
        of the cut, and the integral is bounded by `diff_integral_limit_v`; `reset`
        (enable, disable, estop, supervisor trip) clears it. A new trajectory keeps it:
        it holds the friction the wheels need, which a new reference does not change,
        and a jump of the reference saturates the output, which stops the integration.
        """
        if increment_v == 0.0 or clipped_v * increment_v > 0.0 and abs(clipped_v) > 1e-12:
            return
        bound = self.limits.diff_integral_limit_v
        self.diff_integral_v = _clamp(self.diff_integral_v + increment_v, -bound, bound)


def _clamp(value, low, high):
    return min(max(value, low), high)


@dataclasses.dataclass(frozen=True)
class RecoveryMode:
    """
    `Lqr`'s recovery gains and when they are in force.

    schedule: the recovery GainSchedule; engage_rad: the estimated |tilt| (rad) at which
    they take over at once; release_rad: the |tilt| below which they hand back to the
    tracking gains, linearly over release_s seconds.
    """

    schedule: GainSchedule
    engage_rad: float
    release_rad: float
    release_s: float

    def __post_init__(self):
        """Validate: 0 < release < engage < pi/2, release_s > 0."""
        if not isinstance(self.schedule, GainSchedule):
            raise ValueError(f'recovery schedule must be a GainSchedule, got {self.schedule!r}')
        for name in ('engage_rad', 'release_rad', 'release_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'recovery {name} must be a positive number, got {value!r}')
        if not self.release_rad < self.engage_rad < math.pi / 2:
            raise ValueError(f'recovery needs release_rad < engage_rad < pi/2, got '
                             f'{self.release_rad} and {self.engage_rad}')


class PaperPd(ModalBalanceController):
    """
    The paper's loops with fixed gains: a PD per wheel, a yaw PD, a tilt PD.

    Each wheel's PD acts on its own absolute-angle error (wheel_common_kp/kd of the
    gains, the same for both wheels); the yaw PD acts on the yaw error
    e_phi = Rw (e_R - e_L) / H and adds to the right wheel and subtracts from the left
    (the paper steers through the two wheel loops from the measured yaw); the tilt PD
    is subtracted from both. In modal form the differential gain is therefore the
    wheel gain plus the yaw gain times 2 Rw / H.
    """

    name = 'paper_pd'

    def __init__(self, gains, period_s, limits=None, yaw_kp=0.0, yaw_kd=0.0,
                 yaw_lever=0.5):
        """Create with ControllerGains, yaw gains (V/rad, V s/rad), lever 2 Rw / H."""
        super().__init__(period_s, limits)
        self.set_gains(gains, yaw_kp, yaw_kd, yaw_lever)

    def set_gains(self, gains, yaw_kp=0.0, yaw_kd=0.0, yaw_lever=0.5):
        """Replace the gains; the differential ones follow from wheel and yaw gains."""
        if not isinstance(gains, ControllerGains):
            raise ValueError(f'PaperPd gains must be ControllerGains, got {gains!r}')
        for name, value in (('yaw_kp', yaw_kp), ('yaw_kd', yaw_kd), ('yaw_lever', yaw_lever)):
            if not math.isfinite(value):
                raise ValueError(f'PaperPd {name} must be finite, got {value}')
        self.yaw_kp = float(yaw_kp)
        self.yaw_kd = float(yaw_kd)
        self.gains = gains.replace(
            wheel_diff_kp=gains.wheel_common_kp + yaw_kp * yaw_lever,
            wheel_diff_kd=gains.wheel_common_kd + yaw_kd * yaw_lever,
            diff_alpha=gains.common_alpha)

    def gains_at(self, payload_q_m):
        """Return the fixed gains (the paper does not schedule)."""
        return self.gains

    def integrates_yaw(self):
        """Return True if the gains carry a yaw integral (the paper's have none)."""
        return self.gains.wheel_diff_ki != 0.0


class Lqr(ModalBalanceController):
    """
    The same law with model-designed gains scheduled over Q, and a recovery mode.

    The MD25's slew limit (38 V/s) makes a large tilt a relay oscillation for the
    tracking gains: the output rides the slew limit, reverses too late, and each swing
    is larger, until the fall (doc/decisions/recovery-mode.md). A second
    schedule (`recovery`, designed for slower voltage moves: `gain_design`
    RECOVERY_WEIGHTS) recovers from there but tracks worse. So the law switches to it
    when the estimated |tilt| reaches `recovery.engage_rad`, keeps it through the
    recovery's swings, and blends back to the tracking gains over `release_s` once
    |tilt| stays below `release_rad`. The switch is latched rather than a blend by the
    tilt itself because the recovery must keep its gains through the swing back across
    upright, where a tilt-driven blend would hand back mid-swing. Every fixed blend keeps
    the design's stability margins (test_gain_design.py); the switch itself is not part
    of that check, and the closed-loop tests from a large tilt cover it.
    """

    name = 'lqr'

    def __init__(self, schedule, period_s, limits=None, recovery=None):
        """Create with a GainSchedule and optionally a `RecoveryMode`."""
        super().__init__(period_s, limits)
        self.set_schedule(schedule, recovery)

    def set_schedule(self, schedule, recovery=None):
        """Replace the gain schedule (and the recovery mode); the mode starts off."""
        if not isinstance(schedule, GainSchedule):
            raise ValueError(f'Lqr needs a GainSchedule, got {schedule!r}')
        if recovery is not None:
            if not isinstance(recovery, RecoveryMode):
                raise ValueError(f'Lqr recovery must be a RecoveryMode or None, '
                                 f'got {recovery!r}')
            if recovery.schedule.q_points_m != schedule.q_points_m:
                raise ValueError('the recovery schedule must use the stroke points of the '
                                 'gain schedule')
        self.schedule = schedule
        self.recovery = recovery
        self.recovery_fraction = 0.0

    def reset(self, *args, **kwargs):
        """Reset the output stage and integrators (see the base class); recovery off."""
        super().reset(*args, **kwargs)
        self.recovery_fraction = 0.0

    def gains_at(self, payload_q_m):
        """Return the scheduled (tracking) gains at stroke Q."""
        return self.schedule.at(payload_q_m)

    def gains_for(self, inp, payload_q_m):
        """Return the gains in force: the tracking ones blended by the recovery mode."""
        gains = self.schedule.at(payload_q_m)
        mode = self.recovery
        if mode is None:
            return gains
        tilt = abs(inp.tilt_rad)
        f = self.recovery_fraction
        if tilt >= mode.engage_rad:
            f = 1.0
        elif tilt < mode.release_rad:
            f = max(0.0, f - self.period_s / mode.release_s)
        self.recovery_fraction = f
        return gains if f == 0.0 else gains.blend(mode.schedule.at(payload_q_m), f)

    def integrates_yaw(self):
        """Return True if any entry of the schedule has a yaw integral gain."""
        return any(g.wheel_diff_ki != 0.0 for g in self.schedule.gains)
