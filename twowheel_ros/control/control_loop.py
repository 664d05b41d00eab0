"""
BalanceLoop: estimator, supervisor, references and controller for one robot.

The one object that both the `balance_controller` node and the headless runner call,
once per control period, in the order of doc/architecture.md: the estimator fuses the
sample of t_k with the volts this loop applied during [t_{k-1}, t_k], the supervisor
checks it, the references are sampled at t_k and the controller computes the volts
for [t_k, t_{k+1}].

Wheel references (trajectories, cmd_vel) are absolute wheel angles relative to the
pose at the first step after `enable(True)`. Every tunable is in `params` (name ->
value, the defaults in `default_params`); `set_param` / `set_params` validate and
refuse a bad value with ValueError naming it and the reason, changing nothing.
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.control import controllers
from twowheel_ros.control import gain_design
from twowheel_ros.control import loop_params
from twowheel_ros.control import references
from twowheel_ros.control import supervisor
from twowheel_ros.control import trajectory_intake
from twowheel_ros.control.estimator import EstimatorConfig
from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.control.loop_params import loop_param_specs
from twowheel_ros.control.param_schema import spec_table
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.devices.md25 import output as md25_output
from twowheel_ros.devices.md25.output import RAMP_TICK_S as MD25_TICK_S
from twowheel_ros.devices.sca3000 import variants
from twowheel_ros.model import kinematics
from twowheel_ros.model import linear_model


@dataclasses.dataclass
class Measurement:
    """
    One control sample's sensor data (None = not available this sample).

    wheel_rel_rad: (left, right) encoder angles relative to the body (rad);
    accel_mps2: specific force in the body frame, (f_x, f_y, f_z) or (f_x, f_z), m/s^2;
    payload_q_m: the payload stroke (m). Each *_stamp_s is the sample's own time (s);
    None means t_s of the step. tilt: an external TiltEstimate that replaces the
    internal tilt (the ROS graph's imu/data). applied_volts: the volts really applied
    during the last period, when known (else the loop uses what it commanded).
    """

    wheel_rel_rad: tuple = None
    accel_mps2: tuple = None
    payload_q_m: float = None
    wheel_stamp_s: float = None
    accel_stamp_s: float = None
    payload_stamp_s: float = None
    tilt: object = None
    tilt_stamp_s: float = None
    applied_volts: tuple = None
    battery_v: float = None


def measurement_from_counts(encoder_counts, accel_counts, payload_q_m, params, **stamps):
    """
    Build a Measurement from raw encoder counts (l, r) and accelerometer counts.

    encoder_counts are in the vehicle file's counts per revolution, or None;
    accel_counts is (cx, cy, cz) in the variant's counts/g or None. Extra keyword
    arguments (stamps, battery_v) are passed to Measurement.
    """
    wheel = None
    if encoder_counts is not None:
        scale = params.encoder_count_rad
        wheel = (encoder_counts[0] * scale, encoder_counts[1] * scale)
    accel = None
    if accel_counts is not None:
        scale = params.gravity / variants.variant(params.imu_variant).counts_per_g
        accel = tuple(c * scale for c in accel_counts)
    return Measurement(wheel_rel_rad=wheel, accel_mps2=accel, payload_q_m=payload_q_m,
                       **stamps)


@dataclasses.dataclass
class LoopOutput:
    """The loop's command for the next period: volts, payload target (m), status."""

    volts_l: float
    volts_r: float
    payload_target_m: float
    status: dict


def _designed_schedules(params, period_s):
    return (gain_design.design_schedule(params, period_s=period_s),
            gain_design.design_recovery_schedule(params, period_s=period_s))


def design_vehicle(params, payload_mass_kg):
    """Return vehicle `params` with the payload mass the loop is designed for (kg)."""
    if payload_mass_kg == params.payload_mass:
        return params
    return params.replace(payload_mass=float(payload_mass_kg))


def estimator_config(vehicle, p):
    """Return the EstimatorConfig of loop tunables `p` for vehicle `vehicle`."""
    counts_per_g = variants.variant(vehicle.imu_variant).counts_per_g
    return EstimatorConfig(
        accel_noise_mps2=p['estimator_accel_noise_counts'] / counts_per_g * vehicle.gravity,
        encoder_noise_rad=p['estimator_encoder_noise_counts'] * vehicle.encoder_count_rad,
        wheel_accel_noise=p['estimator_wheel_accel_noise'],
        tilt_accel_noise=p['estimator_tilt_accel_noise'],
        offset_walk_v=p['estimator_offset_walk_v'],
        input_noise_v=p['estimator_input_noise_v'],
        input_model=p['estimator_input_model'],
        input_spread_scale=p['estimator_input_spread_scale'],
        friction_feedforward=p['estimator_friction_feedforward'],
        accel_corrects_rate_offset=p['estimator_accel_corrects_rate_offset'])


# Filled in from the vehicle by TiltEstimator, never by the loop's tunables.
_VEHICLE_FILLED_FIELDS = ('accel_bandwidth_hz', 'accel_saturation_mps2')


def _estimator_key(cfg, design):
    # The settings a built filter depends on: every field a tunable can set, so that a
    # field added to EstimatorConfig rebuilds the filter without being listed here.
    return tuple(getattr(cfg, field.name) for field in dataclasses.fields(cfg)
                 if field.name not in _VEHICLE_FILLED_FIELDS) + (design.payload_mass,)


@dataclasses.dataclass
class PayloadDesign:
    """What the loop is built on for one payload mass (`design_for_payload`)."""

    payload_mass_kg: float
    # The lqr_* and lqr_recovery_* parameters designed for it.
    gain_params: dict
    # A TiltEstimator on the design vehicle, with the loop's filter settings.
    estimator: object
    # gain_design.motion_feedforward_table of the design vehicle.
    feedforward: tuple


def design_for_payload(vehicle, payload_mass_kg, loop_values, period_s=CONTROL_PERIOD_S):
    """
    Return the PayloadDesign for a payload mass (kg) and loop tunables `loop_values`.

    Seconds of CPU: made off the loop (it pickles, for a process of its own), then
    handed to `BalanceLoop.adopt_payload_design`.
    """
    design = design_vehicle(vehicle, payload_mass_kg)
    return PayloadDesign(
        float(payload_mass_kg),
        loop_params.schedules_to_params(*_designed_schedules(design, period_s)),
        TiltEstimator(design, period_s, estimator_config(vehicle, loop_values)),
        gain_design.motion_feedforward_table(design))


def loop_specs(params, period_s=CONTROL_PERIOD_S):
    """Return the ParamSpec of every BalanceLoop tunable for vehicle `params`."""
    return loop_param_specs(params, _designed_schedules(params, period_s))


def default_params(params, period_s=CONTROL_PERIOD_S):
    """Return every tunable of BalanceLoop with its default for vehicle `params`."""
    return {spec.name: spec.default for spec in loop_specs(params, period_s)}


# Each derivative of the reference beyond the acceleration is bounded by the one before
# times this (rad/s): about the pitch mode's real pole, beyond which the feedforward
# series does not converge.
FEEDFORWARD_BANDWIDTH_RAD_S = 6.0

_GAIN_PARAMS = frozenset(loop_params.schedule_param_names())
# The tunables the gain schedules and the recovery mode are built from.
_SCHEDULE_INPUTS = _GAIN_PARAMS | {
    'recovery_gains', 'recovery_engage_tilt_rad', 'recovery_release_tilt_rad',
    'recovery_release_s', 'max_tilt_rad'}


class BalanceLoop:
    """Estimator + supervisor + references + controller at the control period."""

    def __init__(self, params, config=None, period_s=CONTROL_PERIOD_S):
        """Create for VehicleParams `params`; `config` overrides defaults (name -> value)."""
        self.vehicle = params
        self.period_s = float(period_s)
        self._specs = spec_table(loop_specs(params, self.period_s))
        self._params = {name: spec.default for name, spec in self._specs.items()}
        self._schedules = loop_params.schedules_from_params(self._params)
        self._friction_volts = linear_model.friction_volts(params)
        self.trajectory = references.TrajectoryFollower()
        self.cmd_vel = references.CmdVelShaper(params)
        self.blend = references.ReferenceBlend()
        # The model the law and the filter are built on: the file's, but for the payload
        # mass the loop is told (payload_mass_kg).
        self.design = params
        self._ff_q, self._ff_tilt, self._ff_volts = gain_design.motion_feedforward_table(params)
        self._ff_derivs = None
        self._ff_at_q = None
        self._ff_at = None
        # The stepper reaches whole steps only: the last one inside the stroke.
        self._reachable_stroke_m = params.stroke_steps * params.step_length_m
        self.payload = references.PayloadLimiter(self._reachable_stroke_m, 0.01, 0.05)
        self.supervisor = supervisor.Supervisor()
        self._last_volts = (0.0, 0.0)
        self._build_all()
        if config:
            self.set_params(config)
        self._enabled = False
        self._estopped = False
        self._need_origin = True
        self._origin = (0.0, 0.0)
        self._source = 'hold'
        self._hold_ref = (0.0, 0.0)
        self._last_volts = (0.0, 0.0)
        self._stamps = {}
        self._initialised = False
        self._traj_start_pending = False
        self._last_traj_ref = None
        self._setpoint_given = False
        self._last_t_s = None
        self.estimate = None

    # -- parameters ----------------------------------------------------------------------

    @property
    def params(self):
        """Return a copy of every tunable (name -> value)."""
        return dict(self._params)

    def set_param(self, name, value):
        """Set one tunable; raise ValueError with the reason if it is refused."""
        self.set_params({name: value})

    @property
    def param_specs(self):
        """Return the ParamSpec of every tunable (loop_params), defaults for this vehicle."""
        return tuple(self._specs.values())

    def set_params(self, changes):
        """
        Set several tunables atomically (all validated before any is applied).

        Raises ValueError naming the parameter, the value and its range; nothing changes.
        A new `payload_mass_kg` redesigns the lqr schedules for it (unless the same
        change sets them) and the tilt filter's model: seconds of CPU, not for the
        loop's own thread while it balances.
        """
        new = dict(self._params)
        for name, value in changes.items():
            spec = self._specs.get(name)
            if spec is None:
                raise ValueError(f'unknown parameter {name!r}')
            new[name] = spec.validate(value)
        design = self.design
        changed = set(changes)
        if new['payload_mass_kg'] != self._params['payload_mass_kg']:
            design = design_vehicle(self.vehicle, new['payload_mass_kg'])
            if not changed & _GAIN_PARAMS:
                new.update(loop_params.schedules_to_params(
                    *_designed_schedules(design, self.period_s)))
                changed |= _GAIN_PARAMS
        # Cross-checks that need the whole set; the schedules are parsed only when a
        # parameter they depend on changed.
        schedules = self._schedules
        if changed & _SCHEDULE_INPUTS:
            schedules = loop_params.schedules_from_params(new)
        pd_gains = self._pd_gains_from(new)
        self._limits_from(new)
        self._params = new
        self._schedules = schedules
        if design is not self.design:
            self.design = design
            self._ff_q, self._ff_tilt, self._ff_volts = \
                gain_design.motion_feedforward_table(design)
            self._ff_at_q = None
        self._build_all(schedules, pd_gains)

    @staticmethod
    def _pd_gains_from(p):
        return controllers.ControllerGains(
            wheel_common_kp=p['pd_wheel_kp'], wheel_common_kd=p['pd_wheel_kd'],
            wheel_diff_kp=p['pd_wheel_kp'], wheel_diff_kd=p['pd_wheel_kd'],
            tilt_kp=p['pd_tilt_kp'], tilt_kd=p['pd_tilt_kd'],
            common_alpha=p['pd_output_alpha'], diff_alpha=p['pd_output_alpha'])

    def adopt_payload_design(self, design):
        """
        Switch to a `PayloadDesign` made off the loop (`design_for_payload`).

        The gains, the tilt filter's model and the motion feed-forward change for the
        design's payload mass; the filter's estimate carries over. Costs a parse of the
        schedules, not their design. Raises ValueError, changing nothing, when the
        design was made for other filter settings than the loop has now.
        """
        if _estimator_key(design.estimator.config, design.estimator.params) != \
                _estimator_key(estimator_config(self.vehicle, self._params),
                               design.estimator.params):
            raise ValueError('the payload design was made for other tilt filter settings '
                             'than the loop has now')
        new = dict(self._params, payload_mass_kg=design.payload_mass_kg, **design.gain_params)
        schedules = loop_params.schedules_from_params(new)
        self._params = new
        self._schedules = schedules
        self.design = design.estimator.params
        self._ff_q, self._ff_tilt, self._ff_volts = design.feedforward
        self._ff_at_q = None
        self._build_all(schedules, estimator=design.estimator)

    def _limits_from(self, p):
        """Return the validated ControllerLimits of tunables `p` (ValueError: refused)."""
        pd = 'pd_' if p['controller'] == 'paper_pd' else ''
        limits = controllers.ControllerLimits(
            max_volts=p['max_volts'], ramp_v_per_s=p['ramp_v_per_s'],
            friction_ff_fraction=p[pd + 'friction_ff_fraction'],
            diff_friction_ff_fraction=p['diff_friction_ff_fraction'],
            friction_ff_mode=p[pd + 'friction_ff_mode'],
            friction_breakaway_fraction=p['friction_breakaway_fraction'],
            friction_brake_fraction=p['friction_brake_fraction'],
            friction_slip_on_rad_s=p['friction_slip_on_rad_s'],
            friction_slip_off_rad_s=p['friction_slip_off_rad_s'],
            friction_dither_fraction=p['friction_dither_fraction'],
            friction_band_v=p['friction_band_v'],
            offset_compensation=p['offset_compensation'],
            diff_integral_limit_v=p['diff_integral_limit_v'],
            diff_integral_deadband_rad=p['diff_integral_deadband_rad'],
            friction_volts=self._friction_volts)
        try:
            limits.validate()
        except ValueError as err:
            raise ValueError(f'parameters refused: {err}') from err
        return limits

    def _build_all(self, schedules=None, pd_gains=None, estimator=None):
        p = self._params
        schedules = schedules if schedules is not None else self._schedules
        pd_gains = pd_gains if pd_gains is not None else self._pd_gains_from(p)
        limits = self._limits_from(p)
        old = getattr(self, 'controller', None)
        if p['controller'] == 'paper_pd':
            ctl = controllers.PaperPd(
                pd_gains, self.period_s, limits, yaw_kp=p['pd_yaw_kp'], yaw_kd=p['pd_yaw_kd'],
                yaw_lever=2.0 * kinematics.yaw_per_wheel(self.vehicle))
        else:
            ctl = controllers.Lqr(schedules[0], self.period_s, limits, recovery=schedules[1])
        if old is not None:
            # Keep the output stage and the yaw integral (V, within the new bound)
            # continuous across a gain change; a law without a yaw integrator (paper_pd,
            # ki = 0) would hold the carried volts forever, so it starts from none.
            bound = limits.diff_integral_limit_v
            carried = min(max(old.diff_integral_v, -bound), bound) if ctl.integrates_yaw() \
                else 0.0
            ctl.reset(*self._last_volts, diff_integral_v=carried)
            # A parameter change mid-recovery must not hand the swing back to the
            # tracking gains at once, which the latch exists to prevent.
            if ctl.recovery is not None:
                ctl.recovery_fraction = old.recovery_fraction
        self.controller = ctl
        self.supervisor.config = supervisor.SupervisorConfig(
            max_tilt_rad=p['max_tilt_rad'], sensor_timeout_s=p['sensor_timeout_s'],
            max_tilt_var_rad2=p['max_tilt_var_rad2'],
            max_innovation_sigma=p['max_innovation_sigma'])
        self.supervisor.config.validate()
        self.cmd_vel.set_limits(p['cmd_vel_max_linear_m_s'], p['cmd_vel_max_angular_rad_s'],
                                p['cmd_vel_max_linear_acc_m_s2'],
                                p['cmd_vel_max_angular_acc_rad_s2'], p['reference_timeout_s'],
                                jerk_per_s=p['cmd_vel_linear_jerk_per_s'])
        self.payload.set_limits(p['payload_max_speed_m_s'], p['payload_max_accel_m_s2'],
                                p['payload_kp_per_s'])
        est_cfg = estimator_config(self.vehicle, p)
        key = _estimator_key(est_cfg, self.design)
        if getattr(self, '_estimator_key', None) == key:
            return
        if estimator is not None:
            if self._initialised:
                # The same states on another model: the estimate goes on, no restart.
                estimator.take_state(self.estimator)
            self.estimator = estimator
        else:
            self.estimator = TiltEstimator(self.design, self.period_s, est_cfg)
            self._initialised = False
        self._estimator_key = key

    # -- commands ------------------------------------------------------------------------

    @property
    def enabled(self):
        """Return True while the loop drives the motors."""
        return self._enabled and not self._estopped and not self.supervisor.tripped

    def enable(self, on):
        """Enable (references re-anchored at the present pose, latch cleared) or disable."""
        on = bool(on)
        if on and not self._enabled or on and (self._estopped or self.supervisor.tripped):
            self.supervisor.reset()
            self._estopped = False
            self._need_origin = True
            self.controller.reset(0.0, 0.0)
            self._source = 'trajectory' if self.trajectory.active else 'hold'
        if not on:
            self.controller.reset(0.0, 0.0)
        self._enabled = on

    def estop(self):
        """Stop the motors and latch until enable(True)."""
        self._estopped = True
        self.controller.reset(0.0, 0.0)

    def set_trajectory(self, times_s, positions_rad, rates_rad_s=None, start_time_s=None):
        """
        Follow a wheel trajectory: times (m,) s, positions (m, 2) rad, rates (m, 2).

        Positions are absolute wheel angles relative to the pose at enable; times count
        from `start_time_s` (default: the next step's time). Raises ValueError naming
        the bound (trajectory_max_*) a trajectory breaks; the one in force stays.
        """
        ref_t_s = 0.0 if self._last_t_s is None else self._last_t_s
        trajectory_intake.check_bounds(
            times_s, positions_rad, rates_rad_s,
            trajectory_intake.TrajectoryLimits.from_params(self._params),
            self._current_ref(ref_t_s))
        start = 0.0 if start_time_s is None else start_time_s
        self.trajectory.load(times_s, positions_rad, rates_rad_s, start)
        self._traj_start_pending = start_time_s is None
        self._source = 'trajectory'
        # A new trajectory starts where the reference is, at its rate (ReferenceBlend).
        self.blend.restart()
        self._last_traj_ref = None

    def set_cmd_vel(self, linear_m_s, angular_rad_s, t_s):
        """Drive by body speed (m/s) and yaw rate (rad/s), received at time t_s."""
        if self._source != 'cmd_vel':
            self.cmd_vel.reset(*self.blend.last)
            self.blend.hand_over()
        self.cmd_vel.set_command(linear_m_s, angular_rad_s, t_s)
        self._source = 'cmd_vel'

    def set_payload_setpoint(self, q_m):
        """Request payload height q_m (m, within the stroke); the loop rate-limits it."""
        q = float(q_m)
        stroke = self.vehicle.actuator_stroke
        if not math.isfinite(q) or q < -1e-9 or q > stroke + 1e-9:
            raise ValueError(f'payload setpoint {q_m} m is outside the stroke [0, {stroke}] m')
        self.payload.set_setpoint(min(max(q, 0.0), self._reachable_stroke_m))
        self._setpoint_given = True

    # -- the control step ----------------------------------------------------------------

    def _current_ref(self, t_s):
        # The reference the wheels follow now: the blend's output, whatever its source.
        del t_s
        left_rad, right_rad = self.blend.last[:2]
        return left_rad, right_rad

    def _reference(self, t_s):
        if self._source == 'trajectory' and self.trajectory.active:
            if self._traj_start_pending:
                self.trajectory.start_time_s = t_s
                self._traj_start_pending = False
            ref = self.trajectory.sample(t_s)
            self._hold_ref = (ref[0], ref[1])
            if self._jumped(ref):
                # A jump is blended like a new source: from where the reference was.
                self.blend.restart()
            self._last_traj_ref = ref
        elif self._source == 'cmd_vel':
            self._last_traj_ref = None
            ref = self.cmd_vel.step(t_s, self.period_s)
            self._hold_ref = (ref[0], ref[1])
        else:
            ref = (self._hold_ref[0], self._hold_ref[1], 0.0, 0.0)
        ref = self.blend.step(ref, self.period_s, self.cmd_vel.wheel_acc_limits())
        limit = self._params['max_wheel_rate_rad_s']
        return (ref[0], ref[1], min(max(ref[2], -limit), limit),
                min(max(ref[3], -limit), limit))

    def predict_missed(self, halves, battery_v=None):
        """
        Advance the estimator over control periods whose samples never came complete.

        `halves`: one (wheel_rel_rad or None, specific force (fx, fy, fz) or None) per
        lost period, in order, whatever of its sample did arrive. The filter advances
        one period per step; stepping on sample stamps, a lost sample is a period
        without a step, and the motor board held the last command through it.
        """
        if not self._initialised:
            return
        battery = battery_v if battery_v is not None else self.vehicle.motor_battery_voltage
        held = tuple(md25_output.quantised_volts(v, battery) for v in self._last_volts)
        q = self.payload.target_m if math.isfinite(self.payload.target_m) else 0.0
        for wheels, accel in halves:
            accel_xz = None if accel is None else (accel[0], accel[-1])
            if accel_xz is not None and not all(math.isfinite(v) for v in accel_xz):
                accel_xz = None
            if wheels is not None and not all(math.isfinite(v) for v in wheels):
                wheels = None
            self.estimate = self.estimator.update(accel_xz, wheels, held, q)

    def restart_estimate(self):
        """Start the estimator afresh on the next sample, as on the first (after a long gap)."""
        self._initialised = False

    def _jumped(self, ref):
        """
        Return True if the trajectory jumped since the last period and jumps are shaped.

        A jump: a wheel moved farther than its rates over the period explain by more than
        the reference rate bound allows in a period (a step, a repeated knot).
        """
        last = self._last_traj_ref
        if last is None or not self._params['shape_reference_steps']:
            return False
        slack = self._params['max_wheel_rate_rad_s'] * self.period_s
        return any(abs(ref[i] - last[i] - 0.5 * (ref[i + 2] + last[i + 2]) * self.period_s)
                   > slack for i in (0, 1))

    def _applied_volts(self, m):
        if m.applied_volts is not None:
            return tuple(float(v) for v in m.applied_volts)
        battery = m.battery_v if m.battery_v is not None else self.vehicle.motor_battery_voltage
        # The MD25 applies whole speed bytes: feed the estimator what it really gets.
        return tuple(md25_output.quantised_volts(v, battery) for v in self._last_volts)

    def step(self, t_s, measurement):
        """Run one control period at time t_s with a Measurement; return a LoopOutput."""
        m = measurement
        t_s = float(t_s)
        self._last_t_s = t_s
        accel_xz = None
        if m.accel_mps2 is not None:
            a = m.accel_mps2
            accel_xz = (a[0], a[-1])
        q_meas = m.payload_q_m if m.payload_q_m is not None else self.payload.target_m
        if not self._initialised and m.wheel_rel_rad is not None:
            theta0 = 0.0
            if accel_xz is not None and all(math.isfinite(v) for v in accel_xz):
                theta0 = naive_tilt(*accel_xz)
            self.estimator.reset(theta0, m.wheel_rel_rad)
            self._initialised = True
            # Start the payload loop where the payload is; keep a setpoint already asked.
            self.payload.reset(q_meas if math.isfinite(q_meas) else 0.0,
                               keep_setpoint=self._setpoint_given)
        applied = self._applied_volts(m)
        finite_q = q_meas if math.isfinite(q_meas) else 0.0
        wheel_ok = m.wheel_rel_rad is not None and all(math.isfinite(v)
                                                       for v in m.wheel_rel_rad)
        accel_ok = accel_xz is not None and all(math.isfinite(v) for v in accel_xz)
        est = self.estimator.update(accel_xz if accel_ok else None,
                                    m.wheel_rel_rad if wheel_ok else None,
                                    applied, finite_q,
                                    exact_volts=m.applied_volts is not None)
        if m.tilt is not None:
            est = dataclasses.replace(est, theta_rad=m.tilt.theta_rad,
                                      rate_rad_s=m.tilt.rate_rad_s,
                                      theta_var=m.tilt.theta_var, rate_var=m.tilt.rate_var,
                                      ok=est.ok and m.tilt.ok)
        self.estimate = est
        # Track the newest sample time of each sensor stream.
        if m.wheel_rel_rad is not None:
            self._stamps['encoders'] = m.wheel_stamp_s if m.wheel_stamp_s is not None else t_s
        if m.accel_mps2 is not None:
            self._stamps['accelerometer'] = (m.accel_stamp_s if m.accel_stamp_s is not None
                                             else t_s)
        if m.tilt is not None:
            self._stamps['tilt'] = m.tilt_stamp_s if m.tilt_stamp_s is not None else t_s
        if m.payload_q_m is not None:
            self._stamps['payload'] = (m.payload_stamp_s if m.payload_stamp_s is not None
                                       else t_s)
        status = {'controller': self.controller.name, 'time_s': t_s, 'source': self._source}
        if not (self._enabled and not self._estopped):
            self._last_volts = (0.0, 0.0)
            self.controller.reset(0.0, 0.0)
            status.update(self._status_estimate(est), enabled=False,
                          estopped=self._estopped, tripped=self.supervisor.tripped,
                          trip_reason=self.supervisor.reason)
            return LoopOutput(0.0, 0.0, self.payload.target_m, status)
        stamps = {name: self._stamps.get(name) for name in ('encoders', 'accelerometer')}
        if m.tilt is not None:
            stamps = {'encoders': self._stamps.get('encoders'), 'tilt': self._stamps['tilt']}
        values = {'wheel_rel_rad': m.wheel_rel_rad, 'accel_mps2': m.accel_mps2,
                  'payload_q_m': m.payload_q_m, 'applied_volts': applied}
        safe = self.supervisor.check(t_s, est, stamps, values)
        if self._need_origin:
            self._origin = (est.wheel_l_rad, est.wheel_r_rad)
            self._hold_ref = (0.0, 0.0)
            # Anchored at the present pose: whatever reference is set starts from there.
            self.blend.reset(0.0, 0.0)
            self.blend.restart()
            self._ff_derivs = None
            self._last_traj_ref = None
            self._need_origin = False
        if not safe:
            self._last_volts = (0.0, 0.0)
            self.controller.reset(0.0, 0.0)
            status.update(self._status_estimate(est), enabled=True, estopped=False,
                          tripped=True, trip_reason=self.supervisor.reason)
            return LoopOutput(0.0, 0.0, self.payload.target_m, status)
        ref = self._reference(t_s)
        ff_tilt, ff_v = self._accel_feedforward(ref, finite_q)
        inp = controllers.ControlInput(
            ref_l_rad=ref[0], ref_r_rad=ref[1], ref_l_rate=ref[2], ref_r_rate=ref[3],
            wheel_l_rad=est.wheel_l_rad - self._origin[0],
            wheel_r_rad=est.wheel_r_rad - self._origin[1],
            wheel_l_rate=est.wheel_l_rate, wheel_r_rate=est.wheel_r_rate,
            tilt_rad=est.theta_rad, tilt_rate=est.rate_rad_s,
            input_offset_v=est.input_offset_v, accel_ff_tilt_rad=ff_tilt, accel_ff_v=ff_v)
        volts_l, volts_r = self.controller.compute(inp, finite_q)
        if not (math.isfinite(volts_l) and math.isfinite(volts_r)):
            self.supervisor.trip(t_s, f'non-finite controller output ({volts_l}, {volts_r})')
            volts_l, volts_r = 0.0, 0.0
            self.controller.reset(0.0, 0.0)
        self._last_volts = (volts_l, volts_r)
        target = self.payload.step(self.period_s)
        status.update(self._status_estimate(est), enabled=True, estopped=False,
                      tripped=self.supervisor.tripped, trip_reason=self.supervisor.reason,
                      ref_l_rad=ref[0], ref_r_rad=ref[1], ref_l_rate=ref[2],
                      ref_r_rate=ref[3], wheel_l_rad=inp.wheel_l_rad,
                      wheel_r_rad=inp.wheel_r_rad,
                      payload_setpoint_m=self.payload.setpoint_m,
                      accel_ff_tilt_rad=ff_tilt, accel_ff_v=ff_v,
                      gains=self.controller.last_gains.as_dict())
        status.update(self.controller.last_terms)
        return LoopOutput(volts_l, volts_r, target, status)

    def _feedforward_at(self, payload_q_m):
        """Return the series' (tilt, volts) coefficients at the stroke, kept until it moves."""
        if payload_q_m != self._ff_at_q:
            q = self._ff_q
            self._ff_at = (
                [float(np.interp(payload_q_m, q, self._ff_tilt[:, k])) for k in range(3)],
                [float(np.interp(payload_q_m, q, self._ff_volts[:, k])) for k in range(3)])
            self._ff_at_q = payload_q_m
        return self._ff_at

    def _accel_feedforward(self, ref, payload_q_m):
        """
        Return (lean rad, volts) that carry the pitch mode along the common reference.

        The model's series (`gain_design.motion_feedforward_common`) on the reference's
        acceleration, jerk and snap, taken as backward differences of its common rate
        and each bounded (the acceleration by the cmd_vel common acceleration, each
        further derivative by that times the series' bandwidth): a corner of a ramp gets
        the feedforward of the bound, not a one-period spike. The law has no lean-rate
        reference, so the lean's rate enters through its tilt-rate gain; and the volts
        lead by what the output stage and the MD25 hold them back. In friction modes
        'drive' and 'slip', the friction share the law does not feed forward while the
        wheels slip is added in the direction the reference moves the wheels against the
        body.
        """
        rate_c = 0.5 * (ref[2] + ref[3])
        last = self._ff_derivs
        limit = self.cmd_vel.wheel_acc_limits()[0]
        if last is None:
            derivs = [rate_c, 0.0, 0.0, 0.0]
        else:
            derivs = [rate_c]
            bound = limit
            for k in range(1, 4):
                d = (derivs[k - 1] - last[k - 1]) / self.period_s
                derivs.append(min(max(d, -bound), bound))
                bound *= FEEDFORWARD_BANDWIDTH_RAD_S
        self._ff_derivs = derivs
        fraction = self._params['accel_ff_fraction']
        if last is None or fraction == 0.0:
            return 0.0, 0.0
        tilt_per, volts_per = self._feedforward_at(payload_q_m)
        acc, jerk, snap = derivs[1:]
        g = self.controller.gains_at(payload_q_m)
        tilt = tilt_per[0] * acc + tilt_per[1] * jerk + tilt_per[2] * snap
        tilt_rate = (g.tilt_ff_rad_per_rad_s * acc + tilt_per[0] * jerk
                     + tilt_per[1] * snap)
        volts = volts_per[0] * acc + volts_per[1] * jerk + volts_per[2] * snap
        volts_rate = (g.common_ff_v_per_rad_s * acc + volts_per[0] * jerk
                      + volts_per[1] * snap)
        # The output stage passes V_pd with a lag of (1/alpha - 1) periods; the volts of
        # a period act, on average, half a period and half an MD25 tick later.
        lead_s = (self.period_s * (1.0 / g.common_alpha - 0.5) + 0.5 * MD25_TICK_S)
        volts += lead_s * volts_rate - g.tilt_kd * tilt_rate
        # The Coulomb friction the moving reference meets: in modes 'drive' and 'slip' the
        # law feeds its pitch share forward, the reference's motion the rest, in its own
        # direction (the other modes already follow the reference's sign while it moves).
        lim = self.controller.limits
        if lim.friction_ff_mode in ('drive', 'slip'):
            volts += ((1.0 - lim.friction_ff_fraction) * lim.friction_volts
                      * math.tanh((rate_c - tilt_rate) / lim.friction_smoothing_rad_s))
        return fraction * tilt, fraction * volts

    @staticmethod
    def _status_estimate(est):
        return {'tilt_rad': est.theta_rad, 'tilt_rate_rad_s': est.rate_rad_s,
                'tilt_var': est.theta_var, 'tilt_rate_var': est.rate_var,
                'estimator_ok': est.ok, 'accel_used': est.accel_used,
                'input_offset_v': est.input_offset_v}
