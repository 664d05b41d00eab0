"""
The schema of every `BalanceLoop` tunable, and the flat form of its gain schedules.

`loop_param_specs(vehicle, schedules)` returns one `ParamSpec` per tunable (name,
type, unit, range or choices, description), with its default for that vehicle:
limits that depend on the vehicle (the battery voltage, the stroke, the stepper's
top speed) are part of the range. `BalanceLoop.set_params` validates with these
entries, and the balance_controller node declares its parameters from them, so
`ros2 param describe balance_controller pd_tilt_kp` shows the same range and unit
that the loop enforces.

Gain schedules travel as flat lists: `gain_schedule_q_m` (the stroke points, m),
`lqr_<gain>` (the tracking gains, one per point) and `lqr_recovery_<gain>` (the
recovery gains). `schedules_to_params` flattens and `schedules_from_params`
parses them; nothing else does either.
"""

import math

from twowheel_ros.control import controllers
from twowheel_ros.control import supervisor
from twowheel_ros.control.estimator import ENCODER_NOISE_COUNTS
from twowheel_ros.control.estimator import EstimatorConfig
from twowheel_ros.control.estimator import INPUT_MODELS
from twowheel_ros.control.param_schema import ParamSpec
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.devices.md25 import output as md25_output

CONTROLLER_NAMES = ('paper_pd', 'lqr')
LQR_PREFIX = 'lqr_'
RECOVERY_PREFIX = 'lqr_recovery_'

# Paper PD gains (V/rad, V s/rad): a stable linear closed loop with up to 15 ms of
# output delay over the stroke. The wheel gain is negative: a balancing robot must
# first roll away from its target to lean toward it; the yaw loop makes the
# differential (steering) gain positive again.
PAPER_PD_DEFAULTS = {
    'pd_wheel_kp': -5.0,
    'pd_wheel_kd': -3.0,
    'pd_yaw_kp': 90.0,
    'pd_yaw_kd': 8.6,
    'pd_tilt_kp': 80.0,
    'pd_tilt_kd': 14.0,
}

# Bounds of any proportional / derivative gain: far beyond a stable design (12 V at
# 1000 V/rad is 0.7 deg of error) and low enough to catch a slipped exponent.
GAIN_BOUND = 1000.0

# Unit and range of each scheduled gain (controllers.ControllerGains).
_GAIN_UNITS = {
    'wheel_common_kp': ('V/rad', -GAIN_BOUND, GAIN_BOUND),
    'wheel_common_kd': ('V s/rad', -GAIN_BOUND, GAIN_BOUND),
    'wheel_diff_kp': ('V/rad', -GAIN_BOUND, GAIN_BOUND),
    'wheel_diff_kd': ('V s/rad', -GAIN_BOUND, GAIN_BOUND),
    'tilt_kp': ('V/rad', -GAIN_BOUND, GAIN_BOUND),
    'tilt_kd': ('V s/rad', -GAIN_BOUND, GAIN_BOUND),
    'common_alpha': ('1 per period', 0.01, 1.99),
    'diff_alpha': ('1 per period', 0.01, 1.99),
    'common_ff_v_per_rad_s': ('V s/rad', -GAIN_BOUND, GAIN_BOUND),
    'tilt_ff_rad_per_rad_s': ('s', -10.0, 10.0),
    'diff_ff_v_per_rad_s': ('V s/rad', -GAIN_BOUND, GAIN_BOUND),
    'wheel_diff_ki': ('V/(rad s)', 0.0, 10.0 * GAIN_BOUND),
}


# The lightest payload a design is made for: the vehicle file needs a positive mass.
PAYLOAD_MASS_MIN_KG = 0.001


def payload_mass_max_kg(vehicle):
    """Return the heaviest payload (kg) the actuator holds up with its upper part."""
    held = vehicle.actuator_thrust_limit / vehicle.gravity - vehicle.upper_mass
    return max(held, vehicle.payload_mass)


def payload_mass_spec(vehicle):
    """
    Return the spec of `payload_mass_kg`, the payload the designs are made for.

    The controller and both tilt filters of the graph (sca3000_imu's, the sim's) take
    this one parameter, so that a `/**` section of a parameter file tells them all.
    """
    return ParamSpec(
        'payload_mass_kg', vehicle.payload_mass,
        'payload mass the tilt filter (and the lqr gains of balance_controller) are '
        'designed for (default: payload.mass of the vehicle file; at most what the '
        'actuator holds up); a change is designed off the loop',
        'kg', PAYLOAD_MASS_MIN_KG, payload_mass_max_kg(vehicle))


def _gain_list_specs(prefix, schedule, what):
    flat = schedule.to_param_dict(prefix)
    specs = []
    for name in controllers.ControllerGains.field_names():
        unit, low, high = _GAIN_UNITS[name]
        specs.append(ParamSpec(
            prefix + name, flat[prefix + name],
            f'{what} gain {name} at each gain_schedule_q_m point', unit, low, high))
    return specs


def loop_param_specs(vehicle, schedules):
    """
    Return the ParamSpec of every BalanceLoop tunable, defaults for VehicleParams `vehicle`.

    `schedules` is (tracking GainSchedule, recovery GainSchedule): the default lqr
    gains (control_loop.default_params designs them from the vehicle).
    """
    schedule, recovery = schedules
    battery_v = vehicle.motor_battery_voltage
    stroke_m = vehicle.actuator_stroke
    top_payload_speed = vehicle.actuator_max_step_rate * vehicle.step_length_m
    ramp = md25_output.ramp_v_per_s(battery_v, md25_output.ACCEL_MAX)
    fraction = ('1', 0.0, 1.5)
    specs = [
        ParamSpec('controller', 'lqr', 'balance law: lqr (model-designed, gain-scheduled) '
                  'or paper_pd (the three PD loops of the paper)', choices=CONTROLLER_NAMES),
        payload_mass_spec(vehicle),
        ParamSpec('pd_wheel_kp', PAPER_PD_DEFAULTS['pd_wheel_kp'],
                  'paper_pd wheel angle gain (per wheel)', 'V/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_wheel_kd', PAPER_PD_DEFAULTS['pd_wheel_kd'],
                  'paper_pd wheel rate gain (per wheel)', 'V s/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_yaw_kp', PAPER_PD_DEFAULTS['pd_yaw_kp'],
                  'paper_pd heading gain', 'V/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_yaw_kd', PAPER_PD_DEFAULTS['pd_yaw_kd'],
                  'paper_pd heading rate gain', 'V s/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_tilt_kp', PAPER_PD_DEFAULTS['pd_tilt_kp'],
                  'paper_pd tilt gain', 'V/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_tilt_kd', PAPER_PD_DEFAULTS['pd_tilt_kd'],
                  'paper_pd tilt rate gain', 'V s/rad', -GAIN_BOUND, GAIN_BOUND),
        ParamSpec('pd_output_alpha', 1.0, 'paper_pd output stage per period (1 = none, the '
                  'paper)', '1 per period', 0.01, 1.99),
        ParamSpec('max_volts', battery_v, 'largest motor voltage commanded (at most the '
                  'battery voltage)', 'V', 0.1, battery_v),
        ParamSpec('ramp_v_per_s', ramp, 'output slew limit (default: the MD25 ramp at its '
                  'fastest acceleration setting)', 'V/s', 0.1, 1000.0),
        # The friction left over at rest makes a band of wheel angle, residual friction /
        # |common kp|, inside which the pitch mode rests and over which it rocks
        # (doc/decisions/friction-feedforward.md).
        ParamSpec('friction_ff_fraction', 0.8, 'lqr: share of the Coulomb friction voltage '
                  'fed forward in the pitch mode', *fraction),
        ParamSpec('friction_ff_mode', 'drive', 'lqr: sign of the pitch friction '
                  "feed-forward (drive: the direction of the law; slip: each wheel's "
                  'estimated slip, with hysteresis)',
                  choices=controllers.FRICTION_FF_MODES),
        ParamSpec('friction_band_v', controllers.ControllerLimits.friction_band_v,
                  "band of the law's output over which the friction feed-forward of a wheel "
                  'at rest ramps from one breakaway direction to the other (both laws, pitch '
                  'and yaw shares)', 'V', 0.001, 5.0),
        # Mode 'slip' (control/friction_compensation.py): the friction left while a wheel
        # slips damps the rocking, the friction left at rest makes the stick band
        # (doc/decisions/friction-feedforward.md).
        ParamSpec('friction_breakaway_fraction', 1.0, "mode 'slip': share of the Coulomb "
                  'friction voltage fed forward, the way the law pushes, while a wheel '
                  'sticks (friction_ff_fraction: while it slips)', *fraction),
        ParamSpec('friction_brake_fraction', 0.0, "mode 'slip': share of the Coulomb "
                  'friction voltage fed forward, in the direction of motion, while a wheel '
                  "slips against the law's push", *fraction),
        ParamSpec('friction_slip_on_rad_s', 0.3, "mode 'slip': estimated wheel rate "
                  'relative to the body at which a stuck wheel counts as slipping', 'rad/s',
                  0.0, 10.0),
        ParamSpec('friction_slip_off_rad_s', 0.1, "mode 'slip': estimated relative wheel "
                  'rate below which a slipping wheel counts as stuck again (at most '
                  'friction_slip_on_rad_s)', 'rad/s', 0.0, 10.0),
        # The MD25 applies a byte only at its 25 ms ticks: a sign change per tick is the
        # fastest square wave the motors see.
        ParamSpec('friction_dither_fraction', 0.0, 'share of the Coulomb friction voltage '
                  'added to both motors as a square wave that changes sign at every MD25 '
                  'tick (0 = none)', *fraction),
        # paper_pd keeps its former pitch share and mode, with which its paper scenarios
        # are checked on the rig.
        ParamSpec('pd_friction_ff_fraction', 0.6, 'paper_pd: share of the Coulomb friction '
                  'voltage fed forward in the pitch mode', *fraction),
        ParamSpec('pd_friction_ff_mode', 'state', 'paper_pd: sign of the pitch friction '
                  'feed-forward', choices=controllers.FRICTION_FF_MODES),
        # A larger yaw share made the yaw hunt, so it stays at the pitch share and lqr's
        # yaw integral holds the rest (doc/decisions/friction-feedforward.md).
        ParamSpec('diff_friction_ff_fraction', 0.6, 'share of the Coulomb friction voltage '
                  'fed forward in the yaw mode', *fraction),
        ParamSpec('diff_integral_limit_v', controllers.ControllerLimits.diff_integral_limit_v,
                  'bound of the share of the yaw integral in the output', 'V', 0.01, battery_v),
        # Half an encoder count: without it the integral walks the held yaw torque
        # through zero and the stuck wheels let the pitch mode rock
        # (doc/decisions/yaw-integral.md).
        ParamSpec('diff_integral_deadband_rad', math.radians(0.5),
                  'yaw error the yaw integral ignores while the wheels of a held heading '
                  'stick; past a held target by more, the integral is cleared', 'rad', 0.0, 0.1),
        ParamSpec('offset_compensation', 0.0, 'share of the estimated input offset '
                  'cancelled (0 = none)', '1', 0.0, 1.0),
        # Fully: the common mode then follows forward motion instead of being dragged
        # behind it (doc/decisions/control-to-the-sensing-limit.md).
        ParamSpec('accel_ff_fraction', 1.0, "share of the model's lean and voltage for the "
                  "reference's common acceleration that is fed forward", '1', 0.0, 1.0),
        # Off: the scenarios' steps are then scored as the paper fed them, and a shaped
        # step's heading still overshoots where the pitch rocking drags one wheel
        # (doc/decisions/control-to-the-sensing-limit.md).
        ParamSpec('shape_reference_steps', False, 'a jump of a trajectory is closed within '
                  'the cmd_vel accelerations instead of stepped'),
        ParamSpec('max_tilt_rad', math.radians(15.0), 'tilt beyond which the supervisor '
                  'stops the motors and latches', 'rad', 0.01, 1.5),
        ParamSpec('sensor_timeout_s', 0.1, 'age of encoder or tilt data that trips the '
                  'supervisor', 's', 0.001, 10.0),
        ParamSpec('max_tilt_var_rad2',
                  supervisor.tilt_var_after_accel_gap(vehicle, CONTROL_PERIOD_S),
                  'tilt variance of the estimate that trips the supervisor (default: what '
                  f'the filter reaches after {supervisor.ACCEL_GAP_HOLD_S:g} s without the '
                  'accelerometer)', 'rad^2', 1e-9, 1.0),
        ParamSpec('max_innovation_sigma', 6.0, 'accelerometer innovation (in sigmas) that '
                  'counts as implausible', 'sigma', 0.5, 1000.0),
        ParamSpec('reference_timeout_s', 0.5, 'age of a cmd_vel after which the robot brakes '
                  'to a stop', 's', 0.01, 60.0),
        ParamSpec('max_wheel_rate_rad_s', 10.0, 'bound of the wheel reference rate', 'rad/s',
                  0.01, 100.0),
        ParamSpec('payload_max_speed_m_s', top_payload_speed, 'payload target speed limit '
                  '(at most the top speed of the stepper)', 'm/s', 1e-6, top_payload_speed),
        ParamSpec('payload_max_accel_m_s2', 0.05, 'payload target acceleration limit',
                  'm/s^2', 1e-4, 10.0),
        ParamSpec('payload_kp_per_s', 20.0, 'payload loop gain', '1/s', 0.01, 1000.0),
        ParamSpec('cmd_vel_max_linear_m_s', 0.3, 'cmd_vel speed bound', 'm/s', 0.001, 5.0),
        ParamSpec('cmd_vel_max_angular_rad_s', 1.5, 'cmd_vel yaw rate bound', 'rad/s',
                  0.001, 20.0),
        ParamSpec('cmd_vel_max_linear_acc_m_s2', 0.05, 'cmd_vel acceleration bound',
                  'm/s^2', 0.001, 50.0),
        ParamSpec('cmd_vel_max_angular_acc_rad_s2', 1.0, 'cmd_vel yaw acceleration bound',
                  'rad/s^2', 0.001, 100.0),
        ParamSpec('cmd_vel_linear_jerk_per_s', 6.0,
                  'cmd_vel jerk bound, as a multiple of the acceleration bound '
                  '(about the pitch mode pole)', '1/s', 0.5, 100.0),
        ParamSpec('estimator_wheel_accel_noise', EstimatorConfig.wheel_accel_noise,
                  'tilt filter: wheel acceleration process noise', 'rad/s^2/sqrt(Hz)',
                  1e-6, 1e6),
        ParamSpec('estimator_tilt_accel_noise', EstimatorConfig.tilt_accel_noise,
                  'tilt filter: tilt acceleration process noise', 'rad/s^2/sqrt(Hz)',
                  1e-6, 1e6),
        ParamSpec('estimator_offset_walk_v', EstimatorConfig.offset_walk_v,
                  'tilt filter: input offset random walk', 'V/sqrt(s)', 1e-6, 1e6),
        ParamSpec('estimator_friction_feedforward', EstimatorConfig.friction_feedforward,
                  'tilt filter: predict with the Coulomb friction'),
        ParamSpec('estimator_accel_corrects_rate_offset',
                  EstimatorConfig.accel_corrects_rate_offset,
                  'tilt filter: the accelerometer update corrects the tilt rate and the '
                  'input offset too (false: only the model and the encoders do)'),
        ParamSpec('estimator_input_noise_v', EstimatorConfig.input_noise_v,
                  'tilt filter: noise on the volts it predicts with (what it does not know '
                  'of the applied volts)', 'V rms', 0.0, 12.0),
        ParamSpec('estimator_accel_noise_counts',
                  math.sqrt(vehicle.imu_noise_counts ** 2 + 1.0 / 12.0),
                  'tilt filter: accelerometer noise it assumes per sample (default: '
                  'imu.noise_counts and the code rounding)', 'counts rms', 1e-4, 1e3),
        ParamSpec('estimator_encoder_noise_counts', ENCODER_NOISE_COUNTS,
                  'tilt filter: encoder noise it assumes per sample', 'counts rms', 1e-4,
                  100.0),
        # The board applies a byte only at its next 25 ms tick, at a phase the loop
        # does not know (control/md25_input_model.py).
        ParamSpec('estimator_input_model', EstimatorConfig.input_model,
                  "tilt filter: the volts it predicts with: 'command' the byte of the last "
                  "command, 'md25_ticks' the MD25's expected output (bytes, ramp and 25 ms "
                  'ticks at an unknown phase)', choices=INPUT_MODELS),
        ParamSpec('estimator_input_spread_scale', EstimatorConfig.input_spread_scale,
                  "tilt filter, 'md25_ticks': factor on the rms of its expected volts' "
                  'error over the unknown tick phase, taken as input noise (1: the '
                  "model's own)", '1', 0.0, 100.0),
        ParamSpec('gain_schedule_q_m', list(schedule.q_points_m), 'lqr: payload stroke '
                  'points of the gain schedules (increasing)', 'm', 0.0, stroke_m),
        *_gain_list_specs(LQR_PREFIX, schedule, 'lqr tracking'),
        *_gain_list_specs(RECOVERY_PREFIX, recovery, 'lqr recovery'),
        # The tracking scenarios stay below the engage tilt, so they never use the
        # recovery gains (doc/decisions/recovery-mode.md).
        ParamSpec('recovery_gains', True, 'lqr: blend to the recovery gains at a large tilt'),
        ParamSpec('recovery_engage_tilt_rad', math.radians(3.0), 'lqr: tilt at which the '
                  'recovery gains take over (below max_tilt_rad)', 'rad', 0.001, 1.5),
        ParamSpec('recovery_release_tilt_rad', math.radians(1.0), 'lqr: tilt below which '
                  'the tracking gains come back (below the engage tilt)', 'rad', 0.001, 1.5),
        ParamSpec('recovery_release_s', 2.0, 'lqr: time over which the tracking gains come '
                  'back', 's', 0.01, 60.0),
        ParamSpec('trajectory_max_points', 50000, 'largest wheel trajectory accepted (points)',
                  'points', 1, 1000000),
        ParamSpec('trajectory_max_duration_s', 3600.0, 'longest wheel trajectory accepted '
                  '(time of its last point)', 's', 0.01, 1e6),
        ParamSpec('trajectory_max_position_rad', 2.0e4, 'largest |wheel angle| of a '
                  'trajectory point', 'rad', 1.0, 1e7),
        ParamSpec('trajectory_max_rate_rad_s', 100.0, 'largest |wheel rate| of a trajectory '
                  'point', 'rad/s', 0.1, 1e4),
        ParamSpec('trajectory_max_jump_rad', 20.0, 'largest distance of the first point of a '
                  'trajectory from the reference in force', 'rad', 0.01, 1e7),
    ]
    return tuple(specs)


def schedules_to_params(schedule, recovery=None):
    """Return the loop's gain parameters: the lqr_* lists (and the lqr_recovery_* ones)."""
    out = schedule.to_param_dict(LQR_PREFIX)
    if recovery is not None:
        out.update(recovery.to_param_dict(RECOVERY_PREFIX))
    return out


def schedule_param_names():
    """Return the names of the parameters that hold the two gain schedules."""
    names = ['gain_schedule_q_m']
    for prefix in (LQR_PREFIX, RECOVERY_PREFIX):
        names.extend(prefix + n for n in controllers.ControllerGains.field_names())
    return tuple(names)


def schedules_from_params(p):
    """
    Return (tracking GainSchedule, controllers.RecoveryMode or None) from tunables `p`.

    Both schedules are checked even while the recovery mode is off, so that turning
    it on cannot fail later. Raises ValueError naming the parameter and the reason.
    """
    try:
        schedule = controllers.GainSchedule.from_param_dict(p, LQR_PREFIX)
    except ValueError as err:
        raise ValueError(f'parameter gain schedule refused: {err}') from err
    try:
        recovery = controllers.GainSchedule.from_param_dict(p, RECOVERY_PREFIX)
    except ValueError as err:
        raise ValueError(f'parameter recovery gain schedule refused: {err} (twowheel_gains '
                         f'writes both schedules; or set recovery_gains false)') from err
    engage = p['recovery_engage_tilt_rad']
    release = p['recovery_release_tilt_rad']
    if not release < engage:
        raise ValueError(f'parameter recovery_release_tilt_rad ({release} rad) must be '
                         f'below recovery_engage_tilt_rad ({engage} rad)')
    if not engage < p['max_tilt_rad']:
        raise ValueError(f'parameter recovery_engage_tilt_rad ({engage} rad) must be '
                         f'below max_tilt_rad ({p["max_tilt_rad"]} rad), where the '
                         f'supervisor stops the motors')
    if not p['recovery_gains']:
        return schedule, None
    return schedule, controllers.RecoveryMode(recovery, engage, release,
                                              p['recovery_release_s'])
