"""
The headless closed loop: `twowheel_scenario` runs one scenario and scores it.

    twowheel_scenario --scenario NAME --controller {paper_pd,lqr} [--ideal-sensors]
                      [--seed N] [--out DIR] [--vehicle FILE] [--duration S]
                      [--command-delay-periods N]

One process, no ROS: the simulator, the sensor path, and the `BalanceLoop`
(estimator, supervisor, references, controller) at the 200 Hz control rate. One
control sample k, as in doc/architecture.md: the sensors are read at t_k; the loop
updates its estimator with them and with the volts applied over [t_{k-1}, t_k] and
computes the volts for [t_k, t_{k+1}]; the plant advances one control period (five
1 ms physics steps) with them.

Sensor paths (`--io`):

- `rig` (realistic, the default): the `SimRig` device emulators with the real
  drivers on their buses: `Md25Driver` (encoders in, speed bytes out, MD25 ramp),
  `Sca3000Driver` (accelerometer codes), `StepperLink` (payload position).
- `direct` (realistic): the same simulator sensor and output-stage models read
  directly, without the bus layer (a cross-check of the rig, and faster).
- `ideal` (`--ideal-sensors`): the simulator with every sensor realism off, volts
  applied directly (no MD25 ramp or byte quantisation), exact encoder angles.

Outputs in DIR: `metrics.json` (the keys of doc/scenarios.md, then extras:
`settled`, per-wheel tracking, `naive_tilt_rms_deg`, `real_time_factor`,
`trip_reason`, the push search's tries) and `run.csv` (the `run_log` time series;
its reference columns are the reference the loop followed, for `drive` the
cmd_vel script after the loop's acceleration and jerk shaping). `--true-tilt` gives the
controller the simulator's true tilt instead of its estimate, to tell estimator
errors from controller errors; such a run is marked `true_tilt_diagnosis` and is
not a score. The `push` scenario searches the largest impulse survived
by separate runs (doubling, then bisection); the files hold its best run.
Everything is seeded: the same arguments give the same numbers bit for bit.
"""

import argparse
import collections
import dataclasses
import math
import os
import sys
import time

from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import Measurement
from twowheel_ros.control.control_loop import measurement_from_counts
from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.control.estimator import TiltEstimate
from twowheel_ros.control.loop_params import CONTROLLER_NAMES
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.motion_profile import DEFAULT_MAX_ACCEL_STEPS_S2
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import PiecewiseWheelReference
from twowheel_ros.scenarios.catalogue import scenario_from_reference
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES
from twowheel_ros.scenarios.metrics import compute_metrics
from twowheel_ros.scenarios.metrics import write_metrics_json
from twowheel_ros.scenarios.reference_file import load_reference_file
from twowheel_ros.scenarios.run_log import RunLog
from twowheel_ros.sim.rig import SimRig
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator
import yaml

IO_KINDS = ('rig', 'direct', 'ideal')
PUSH_START_NS = 0.5
PUSH_MAX_NS = 20.0
PUSH_TOLERANCE_NS = 0.02


def _payload_height_m(params, q_m):
    """Distance of the payload's centre from the axle along the body axis, m."""
    return params.body_parts(q_m)[4][1]


class SimulatorIo:
    """Sensor and actuator path straight on the `Simulator` (ideal or direct)."""

    def __init__(self, params, seed, ideal, sim_config=None, plant=None):
        """
        Build the simulator; `ideal` switches every sensor realism off.

        `sim_config` (a SimConfig, realistic path only) replaces the default one, e.g.
        to switch single realisms off in a diagnosis; its seed is replaced by `seed`.
        `plant` (a PlantConfig) replaces the plant settings of either.
        """
        self.params = params
        self.ideal = bool(ideal)
        if sim_config is not None and self.ideal:
            raise ValueError('sim_config applies to the direct path only, not to ideal')
        config = (dataclasses.replace(sim_config, seed=seed) if sim_config is not None
                  else SimConfig(seed=seed, ideal=self.ideal))
        if plant is not None:
            config = dataclasses.replace(config, plant=plant)
        self.sim = Simulator(params, config)
        self._steps = None

    def read(self, t_s):
        """Return the Measurement of t_k."""
        sim = self.sim
        q_m = sim.plant.payload_steps * self.params.step_length_m
        extra = {'battery_v': sim.battery_v}
        if self.ideal:
            # Exact volts: the loop must not assume the MD25's byte quantisation here.
            extra['applied_volts'] = sim.applied_volts
        return measurement_from_counts(sim.encoder_counts(), sim.accel_counts(), q_m,
                                       self.params, **extra)

    def command(self, volts_l, volts_r, payload_target_m):
        """Apply the loop's volts for the next period and its payload target."""
        sim = self.sim
        if self.ideal:
            sim.set_motor_volts(volts_l, volts_r)
        else:
            vb = sim.battery_v
            sim.set_motor_speeds(volts_to_speed(volts_l, vb), volts_to_speed(volts_r, vb))
        steps = int(round(payload_target_m / self.params.step_length_m))
        if steps != self._steps:
            sim.set_payload_step_command(steps)
            self._steps = steps

    def set_disturbance(self, force_n, height_m):
        """Apply a horizontal push (N) at a height (m) from now on."""
        self.sim.set_disturbance(force_n, height_m)

    def advance(self, duration_s):
        """Advance the physics by one control period."""
        self.sim.advance(duration_s)

    def true_state(self):
        """Return the simulator's ground truth."""
        return self.sim.true_state()


class RigIo:
    """
    Realistic path through the device emulators and the real drivers (`SimRig`).

    Per control sample, like the hardware nodes: one latched encoder read, one
    accelerometer read (body frame, the driver's scaling), one stepper status poll;
    then the voltage command (speed bytes) and a stepper move when the target step
    changes.
    """

    def __init__(self, params, seed, plant=None):
        """Build the rig and bring up the three drivers on its buses."""
        self.params = params
        config = SimConfig(seed=seed)
        if plant is not None:
            config = dataclasses.replace(config, plant=plant)
        self.rig = SimRig(params, config)
        self.md25 = Md25Driver(Md25I2c(self.rig.md25_bus, name='sim rig'),
                               clock=self.rig.clock)
        self.md25.initialise(accel=ACCEL_MAX)
        self.imu = Sca3000Driver(self.rig.sca3000_spi, variant=params.imu_variant)
        self.imu.initialise()
        self.limits = MotionLimits.from_params(params, DEFAULT_MAX_ACCEL_STEPS_S2)
        self.link = StepperLink(self.rig.stepper_port)
        self.link.handshake()
        self.link.configure(self.limits.max_steps, self.limits.max_rate_steps_s,
                            self.limits.max_accel_steps_s2)
        self._count_rad = params.encoder_count_rad
        self._sent_steps = None

    def read(self, t_s):
        """Return the Measurement of t_k, read through the drivers."""
        left, right = self.md25.read_encoders()
        accel = self.imu.read_accel_body_mps2()
        status = self.link.status()
        return Measurement(
            wheel_rel_rad=(left * self._count_rad, right * self._count_rad),
            accel_mps2=tuple(accel), payload_q_m=status.position_steps * self.params.step_length_m,
            battery_v=self.md25.battery_v)

    def command(self, volts_l, volts_r, payload_target_m):
        """Write the voltages as speed bytes; move the stepper when its target changes."""
        self.md25.set_voltages(volts_l, volts_r)
        steps = int(round(payload_target_m / self.params.step_length_m))
        steps = min(max(steps, 0), self.limits.max_steps)
        if steps != self._sent_steps:
            self.link.move_to(steps, self.limits.max_rate_steps_s,
                              self.limits.max_accel_steps_s2)
            self._sent_steps = steps

    def set_disturbance(self, force_n, height_m):
        """Apply a horizontal push (N) at a height (m) from now on."""
        self.rig.simulator.set_disturbance(force_n, height_m)

    def advance(self, duration_s):
        """Advance the rig (physics and devices) by one control period."""
        self.rig.advance(duration_s)

    def true_state(self):
        """Return the simulator's ground truth."""
        return self.rig.true_state()


def make_io(kind, params, seed, sim_config=None, initial_tilt_rad=0.0):
    """
    Build the sensor path `kind` (one of IO_KINDS) for a vehicle and seed.

    `initial_tilt_rad` starts the body at that tilt, at rest (any path).
    """
    if sim_config is not None and kind != 'direct':
        raise ValueError(f'sim_config needs the direct sensor path, not {kind!r}')
    plant = None
    if initial_tilt_rad:
        base = sim_config.plant if sim_config is not None else PlantConfig()
        plant = dataclasses.replace(base, initial_theta_rad=float(initial_tilt_rad))
    if kind == 'ideal':
        return SimulatorIo(params, seed, ideal=True, plant=plant)
    if kind == 'direct':
        return SimulatorIo(params, seed, ideal=False, sim_config=sim_config, plant=plant)
    if kind == 'rig':
        return RigIo(params, seed, plant=plant)
    raise ValueError(f'unknown sensor path {kind!r} (known: {", ".join(IO_KINDS)})')


@dataclasses.dataclass
class RunResult:
    """One run: its log, metrics dict, whether the supervisor tripped, wall time (s)."""

    scenario: object
    log: RunLog
    metrics: dict
    tripped: bool
    trip_reason: str
    wall_s: float

    @property
    def real_time_factor(self):
        """Return simulated seconds per wall-clock second."""
        t = self.log.column('t_s')
        return float(t[-1]) / self.wall_s if self.wall_s > 0 and len(t) else math.nan


def _load_trajectory(loop, scenario, period_s):
    ref = scenario.wheel_reference
    if isinstance(ref, PiecewiseWheelReference):
        path = ref.path
        loop.set_trajectory(path.times_s, path.values, path.rates, start_time_s=0.0)
    else:
        times, pos, rate = ref.points(period_s, max(scenario.duration_s, ref.end_time_s))
        loop.set_trajectory(times, pos, rate, start_time_s=0.0)


def _with_true_tilt(meas, truth):
    oracle = TiltEstimate(theta_rad=truth.q[2], rate_rad_s=truth.qd[2], theta_var=1e-10,
                          rate_var=1e-10, ok=True)
    return dataclasses.replace(meas, tilt=oracle)


def _status_text(status):
    if status.get('tripped'):
        return 'tripped: ' + str(status.get('trip_reason', ''))
    if not status.get('enabled', True):
        return 'disabled'
    return 'ok'


def run_scenario(scenario, params, controller='lqr', io='rig', seed=0, loop_config=None,
                 stop_on_fall=False, true_tilt=False, sim_config=None, initial_tilt_rad=0.0,
                 plant_io=None, period_s=CONTROL_PERIOD_S, command_delay_periods=0):
    """
    Run one scenario closed loop and score it; return a `RunResult`.

    `io` is one of IO_KINDS; `loop_config` overrides BalanceLoop tunables. With
    `stop_on_fall` the run ends at the first roller contact after start-up or trip
    (the push search only needs to know that it fell). `true_tilt` hands the loop
    the simulator's true tilt and tilt rate instead of its estimate: a diagnosis
    that separates estimator errors from controller errors, never a score.
    `sim_config` (direct path only) replaces the simulator settings, for diagnoses
    that switch single realisms off (bench/experiments/bench_realism.py); `initial_tilt_rad`
    starts the body tilted, at rest. `plant_io`, a sensor path built by the caller
    (the methods of `RigIo`), replaces `io`: a robot whose physics differ from
    `params`, which the loop is designed from. `period_s` is the control period (the
    loop designs its gains for it; a whole number of the simulator's physics steps).
    `command_delay_periods` holds every command (volts and payload target) back that
    many extra control periods before it reaches the sensor path, as a loaded computer
    would; the loop is not told, so its estimator predicts with the undelayed volts.
    """
    if controller not in CONTROLLER_NAMES:
        raise ValueError(f'unknown controller {controller!r} (known: '
                         f'{", ".join(CONTROLLER_NAMES)})')
    period = float(period_s)
    delay = int(command_delay_periods)
    if delay != command_delay_periods or delay < 0:
        raise ValueError(f'command_delay_periods must be a whole number >= 0, '
                         f'got {command_delay_periods!r}')
    config = {'controller': controller}
    config.update(loop_config or {})
    loop = BalanceLoop(params, config, period_s=period)
    if plant_io is None:
        plant_io = make_io(io, params, seed, sim_config, initial_tilt_rad)
    if not scenario.cmd_vel_script:
        _load_trajectory(loop, scenario, period)
    cmd_start = scenario.cmd_vel_script[0].start_s if scenario.cmd_vel_script else None
    loop.enable(True)
    # Commands in flight: the motors stand still until the first delayed one arrives.
    pending = collections.deque([(0.0, 0.0, None)] * delay)
    log = RunLog()
    count = int(round(scenario.duration_s / period))
    wall0 = time.perf_counter()
    for k in range(count + 1):
        t = k * period
        meas = plant_io.read(t)
        if true_tilt:
            meas = _with_true_tilt(meas, plant_io.true_state())
        loop.set_payload_setpoint(scenario.payload_setpoint_m(t))
        cmd = None
        if cmd_start is not None and t >= cmd_start - 1e-9:
            cmd = scenario.cmd_vel(t)
            loop.set_cmd_vel(cmd[0], cmd[1], t)
        out = loop.step(t, meas)
        truth = plant_io.true_state()
        dist = scenario.disturbance_at(t)
        force = 0.0
        if dist is not None:
            force = dist.force_n
            height = (dist.height_m if dist.height_m is not None
                      else _payload_height_m(params, truth.q[3]))
            plant_io.set_disturbance(force, height)
        else:
            plant_io.set_disturbance(0.0, 0.0)
        status = out.status
        if 'ref_l_rad' in status:
            ref = (status['ref_l_rad'], status['ref_r_rad'], status['ref_l_rate'],
                   status['ref_r_rate'])
        else:
            s = scenario.wheel_setpoint(t)
            ref = (s.left_rad, s.right_rad, s.left_rate_rad_s, s.right_rate_rad_s)
        accel = meas.accel_mps2
        naive = naive_tilt(accel[0], accel[-1]) if accel is not None else None
        wheel = meas.wheel_rel_rad
        counts_scale = params.encoder_counts_per_rad
        log.append(
            t_s=t, ref_left_rad=ref[0], ref_right_rad=ref[1], ref_left_rate_rad_s=ref[2],
            ref_right_rate_rad_s=ref[3], true_left_rad=truth.q[0], true_right_rad=truth.q[1],
            true_theta_rad=truth.q[2], true_payload_m=truth.q[3],
            true_left_rate_rad_s=truth.qd[0], true_right_rate_rad_s=truth.qd[1],
            true_theta_rate_rad_s=truth.qd[2], true_payload_rate_m_s=truth.qd[3],
            enc_left_counts=None if wheel is None else wheel[0] * counts_scale,
            enc_right_counts=None if wheel is None else wheel[1] * counts_scale,
            est_theta_rad=status.get('tilt_rad'),
            est_theta_rate_rad_s=status.get('tilt_rate_rad_s'), naive_theta_rad=naive,
            volts_left=out.volts_l, volts_right=out.volts_r,
            payload_setpoint_m=scenario.payload_setpoint_m(t),
            payload_target_m=out.payload_target_m,
            cmd_linear_m_s=None if cmd is None else cmd[0],
            cmd_angular_rad_s=None if cmd is None else cmd[1],
            disturbance_force_n=force, on_roller=truth.on_roller,
            roller_contact_s=truth.roller_contact_s, energy_j=truth.electrical_energy_j,
            lost_steps=truth.lost_steps, status=_status_text(status))
        fallen = loop.supervisor.tripped or (truth.on_roller and t >= scenario.startup_s)
        if stop_on_fall and fallen:
            break
        if k < count:
            pending.append((out.volts_l, out.volts_r, out.payload_target_m))
            volts_l, volts_r, target_m = pending.popleft()
            # Until the first command arrives the payload stays where the loop found it.
            plant_io.command(volts_l, volts_r,
                             out.payload_target_m if target_m is None else target_m)
            plant_io.advance(period)
    wall = time.perf_counter() - wall0
    sensors = 'ideal' if io == 'ideal' else 'realistic'
    tripped = bool(loop.supervisor.tripped)
    metrics = compute_metrics(log, scenario, controller, sensors, seed,
                              supervisor_tripped=tripped)
    return RunResult(scenario, log, metrics, tripped, loop.supervisor.reason, wall)


def search_push(params, controller='lqr', io='rig', seed=0, loop_config=None,
                duration_s=None, tolerance_ns=PUSH_TOLERANCE_NS, run=None, true_tilt=False):
    """
    Find the largest push impulse survived; return (best RunResult or None, tried).

    Doubles the impulse from 0.5 N s until a run falls (up to 20 N s), then bisects
    between the last survived and the first fallen impulse down to `tolerance_ns`.
    Each try is a separate seeded run; `tried` lists (impulse_ns, fell). The best
    run's metrics carry `max_impulse_ns` and its `recovery_time_s`. `run` replaces
    `run_scenario` (same signature), for tests of the search itself; `true_tilt` as
    in `run_scenario`.
    """
    run = run_scenario if run is None else run
    tried = []

    def attempt(impulse):
        scenario = build_scenario('push', params, duration_s=duration_s, impulse_ns=impulse)
        result = run(scenario, params, controller, io, seed, loop_config, stop_on_fall=True,
                     true_tilt=true_tilt)
        tried.append((impulse, result.metrics['fell']))
        return result

    best = None
    low, high = 0.0, None
    impulse = PUSH_START_NS
    while impulse <= PUSH_MAX_NS:
        result = attempt(impulse)
        if result.metrics['fell']:
            high = impulse
            break
        best, low = result, impulse
        impulse *= 2.0
    capped = high is None
    if capped:
        high = low
    while high - low > tolerance_ns:
        mid = 0.5 * (low + high)
        result = attempt(mid)
        if result.metrics['fell']:
            high = mid
        else:
            best, low = result, mid
    if best is not None:
        best.metrics['max_impulse_ns'] = low
        best.metrics['push_impulses_tried_ns'] = [i for i, _ in tried]
        # Survived every impulse up to the cap: the true limit is higher.
        best.metrics['push_search_capped'] = capped
    return best, tried


def run_smallest_push(params, controller, io, seed, tried, duration_s=None, true_tilt=False,
                      loop_config=None):
    """
    Rerun, in full, the smallest impulse a search tried, for when none was survived.

    Its files show how the robot fell; `max_impulse_ns` is 0 (nothing survived).
    """
    smallest = min(impulse for impulse, _ in tried)
    scenario = build_scenario('push', params, duration_s=duration_s, impulse_ns=smallest)
    result = run_scenario(scenario, params, controller, io, seed, loop_config=loop_config,
                          true_tilt=true_tilt)
    result.metrics['max_impulse_ns'] = 0.0
    result.metrics['push_impulses_tried_ns'] = [i for i, _ in tried]
    return result


def parse_loop_settings(items):
    """
    Return the BalanceLoop overrides of `--set NAME=VALUE` items as a dict.

    VALUE is read as YAML (a number, true/false, a word, or a [list]); the names and
    values are checked by BalanceLoop itself, which refuses a bad one with the reason.
    """
    out = {}
    for item in items or ():
        name, sep, text = item.partition('=')
        if not sep or not name.strip():
            raise ValueError(f'--set wants NAME=VALUE, got {item!r}')
        if name.strip() == 'controller':
            raise ValueError('--set controller: choose the controller with --controller')
        try:
            out[name.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ValueError(f'--set {name.strip()}: {text!r} is not a value ({err})') from None
    return out


def _parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='twowheel_scenario',
        description='Run one scenario of scenarios.md closed loop, headless, and score it.')
    parser.add_argument('--scenario', required=True,
                        help=f'one of {", ".join(SCENARIO_NAMES)}, or "file" with '
                        '--reference-file')
    parser.add_argument('--controller', required=True, choices=CONTROLLER_NAMES)
    parser.add_argument('--ideal-sensors', action='store_true',
                        help='no quantisation, no noise, no MD25 ramp')
    parser.add_argument('--seed', type=int, default=0, help='simulator seed (default 0)')
    parser.add_argument('--out', default=None,
                        help='output folder (default: scenario_<name>_<controller>_<sensors>)')
    parser.add_argument('--vehicle', default=None, help='vehicle YAML (default: the '
                        'installed config/vehicle.yaml)')
    parser.add_argument('--duration', type=float, default=None,
                        help='run length override, s')
    parser.add_argument('--io', choices=('rig', 'direct'), default='rig',
                        help='realistic sensor path: the device emulators with the real '
                        'drivers (rig, default) or the simulator models read directly')
    parser.add_argument('--impulse', type=float, default=None,
                        help='push: run this one impulse (N s) instead of the search')
    parser.add_argument('--true-tilt', action='store_true',
                        help='diagnosis: give the controller the true tilt instead of the '
                        'estimate (marked in metrics.json)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='override a balance loop parameter (any balance_controller '
                        'tunable, e.g. friction_ff_fraction=0.8); repeatable')
    parser.add_argument('--initial-tilt', type=float, default=0.0, metavar='DEG',
                        help='start the body tilted by this many degrees, at rest '
                        '(default 0; not with the push search)')
    parser.add_argument('--command-delay-periods', type=int, default=0, metavar='N',
                        help='hold every command back N extra control periods (a loaded '
                        'computer; the loop is not told; default 0)')
    parser.add_argument('--reference-file', default=None,
                        help='CSV or YAML wheel reference (with --scenario file)')
    args = parser.parse_args(argv)
    if args.scenario not in SCENARIO_NAMES + ('file',):
        parser.error(f'unknown scenario {args.scenario!r} (known: '
                     f'{", ".join(SCENARIO_NAMES)}, file)')
    if (args.scenario == 'file') != (args.reference_file is not None):
        parser.error('--reference-file goes with --scenario file, and only with it')
    if args.seed < 0:
        parser.error(f'--seed must be non-negative, got {args.seed}')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f'--duration must be positive, got {args.duration}')
    if not (math.isfinite(args.initial_tilt) and abs(args.initial_tilt) < 15.0):
        parser.error(f'--initial-tilt must be within +-15 deg, got {args.initial_tilt}')
    if args.command_delay_periods < 0:
        parser.error(f'--command-delay-periods must be >= 0, got {args.command_delay_periods}')
    if args.initial_tilt and args.scenario == 'push' and args.impulse is None:
        parser.error('--initial-tilt needs one run: give the push an --impulse')
    return args


def main(argv=None):
    """Run the `twowheel_scenario` command; return the process exit code."""
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    try:
        params = (load_vehicle_params(args.vehicle) if args.vehicle
                  else default_vehicle_params())
        loop_config = parse_loop_settings(args.set)
        # Refuse a bad override before any run, with BalanceLoop's reason.
        BalanceLoop(params, dict(loop_config, controller=args.controller))
        io = 'ideal' if args.ideal_sensors else args.io
        sensors = 'ideal' if args.ideal_sensors else 'realistic'
        out_dir = args.out or f'scenario_{args.scenario}_{args.controller}_{sensors}'
        os.makedirs(out_dir, exist_ok=True)
        if args.scenario == 'push' and args.impulse is None:
            result, tried = search_push(params, args.controller, io, args.seed,
                                        loop_config=loop_config, duration_s=args.duration,
                                        true_tilt=args.true_tilt)
            if result is None:
                result = run_smallest_push(params, args.controller, io, args.seed, tried,
                                           duration_s=args.duration, true_tilt=args.true_tilt,
                                           loop_config=loop_config)
        else:
            if args.scenario == 'file':
                data = load_reference_file(args.reference_file)
                scenario = scenario_from_reference(os.path.basename(args.reference_file),
                                                   data.wheel_reference(), args.duration,
                                                   data.payload_setpoint(), params)
            else:
                kwargs = {} if args.impulse is None else {'impulse_ns': args.impulse}
                scenario = build_scenario(args.scenario, params, args.duration, **kwargs)
            result = run_scenario(scenario, params, args.controller, io, args.seed,
                                  loop_config=loop_config, true_tilt=args.true_tilt,
                                  initial_tilt_rad=math.radians(args.initial_tilt),
                                  command_delay_periods=args.command_delay_periods)
    except ValueError as err:
        print(f'twowheel_scenario: {err}', file=sys.stderr)
        return 2
    result.metrics['real_time_factor'] = result.real_time_factor
    result.metrics['true_tilt_diagnosis'] = bool(args.true_tilt)
    result.metrics['initial_tilt_deg'] = float(args.initial_tilt)
    result.metrics['loop_overrides'] = loop_config
    result.metrics['command_delay_periods'] = args.command_delay_periods
    if result.trip_reason:
        result.metrics['trip_reason'] = result.trip_reason
    write_metrics_json(os.path.join(out_dir, 'metrics.json'), result.metrics)
    result.log.write_csv(os.path.join(out_dir, 'run.csv'))
    m = result.metrics
    shown = ('fell', 'settling_time_s', 'overshoot_pct', 'tracking_rms_deg', 'common_rms_deg',
             'diff_rms_deg', 'heading_rms_deg', 'heading_settling_time_s',
             'heading_overshoot_pct', 'max_tilt_deg', 'rms_tilt_deg', 'estimator_rms_deg',
             'payload_max_error_mm', 'energy_j', 'max_impulse_ns', 'recovery_time_s')
    summary = ', '.join(f'{k}={_fmt(m[k])}' for k in shown if m.get(k) is not None)
    print(f'{m["scenario"]} {m["controller"]} {m["sensors"]} seed {m["seed"]}: {summary}')
    print(f'wrote {os.path.join(out_dir, "metrics.json")} and {os.path.join(out_dir, "run.csv")}')
    return 0


def _fmt(value):
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


if __name__ == '__main__':
    sys.exit(main())
