"""
twowheel_commission: from a wired robot to a balancing one.

    twowheel_commission [all|check|polarity|imu|trim|identify] [--vehicle FILE]
        [--out DIR] [--yes] [--calibration FILE] [--balance-s S]
        [--imu-poses POSE,...]
        [--sim [--sim-vehicle FILE] [--sim-set KEY=VALUE ...] [--seed N]]
        [--i2c-bus DEV] [--md25-address ADDR] [--spi-bus N] [--spi-device N]
        [--stepper-port DEV]

Talks to the robot through the project's drivers (on the simulated robot's emulated
devices with `--sim`), tells the operator what to do with the robot at each stage
(press Enter when done; `--yes` runs without asking), and writes into `--out`
(default `commissioning-<date>`): calibration.yaml, a proposed vehicle.yaml,
commission_params.yaml and report.md (see doc/commissioning.md). `all` runs check,
polarity, imu, identify and trim in that order; a failed step stops the session
with its reason and the files written so far. Exit status 0 when every step passed,
1 when one failed, 2 for a usage error.
"""

import argparse
import datetime
import math
import os
import sys

from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.commission.check import CheckFailed
from twowheel_ros.commission.check import run_check
from twowheel_ros.commission.identify import IdentifyFailed
from twowheel_ros.commission.identify import LABELS
from twowheel_ros.commission.identify import prior_constants
from twowheel_ros.commission.identify import proposed_motor
from twowheel_ros.commission.identify import run_identify
from twowheel_ros.commission.identify import UNITS
from twowheel_ros.commission.identify import viscous_from_currents
from twowheel_ros.commission.imu_calibration import EXTRA_POSES
from twowheel_ros.commission.imu_calibration import ImuCalibrationFailed
from twowheel_ros.commission.imu_calibration import run_imu
from twowheel_ros.commission.operators import ConsoleOperator
from twowheel_ros.commission.plots import plot_identification
from twowheel_ros.commission.plots import plot_trim
from twowheel_ros.commission.polarity import PolarityFailed
from twowheel_ros.commission.polarity import run_polarity
from twowheel_ros.commission.records import Findings
from twowheel_ros.commission.records import Section
from twowheel_ros.commission.records import write_all
from twowheel_ros.commission.robot import open_hardware_robot
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.commission.sim_settings import parse_sim_settings
from twowheel_ros.commission.trim import run_trim
from twowheel_ros.commission.trim import TrimFailed
from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.sca3000.driver import Sca3000Error
from twowheel_ros.devices.stepper.driver import StepperError
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.model.vehicle import load_vehicle_params

STEPS = ('check', 'polarity', 'imu', 'identify', 'trim')
# A step that raises one of these fails with its message (ValueError: a fit or a record
# that cannot be made); anything else is a bug and propagates.
FAILURES = (CheckFailed, PolarityFailed, ImuCalibrationFailed, IdentifyFailed, TrimFailed,
            Md25Error, Sca3000Error, StepperError, OSError, ValueError)


def bring_up(robot):
    """Initialise the drivers that a step needs, when `check` has not done it."""
    if robot.md25.mode is None:
        robot.md25.initialise(accel=ACCEL_MAX)
    if not robot.imu.initialised:
        robot.imu.initialise()
    if getattr(robot.stepper, 'protocol_version', None) is None:
        robot.stepper.handshake()


def step_check(robot, findings, args):
    """Run `check`; return its report section."""
    lines = run_check(robot, findings.prior, args.md25_address)
    return Section('Check: devices on their buses', lines)


def step_polarity(robot, findings, args):
    """Run `polarity`; update the calibration."""
    bring_up(robot)
    findings.calibration, lines = run_polarity(robot, findings.prior, findings.calibration)
    return Section('Polarity: wheels, encoders, accelerometer axes', lines)


def step_imu(robot, findings, args):
    """Run `imu`; update the calibration and the vehicle file's imu keys."""
    bring_up(robot)
    findings.calibration, fit, lines = run_imu(robot, findings.prior, findings.calibration,
                                               args.imu_poses)
    ox, oy, oz = fit['offset_mps2']
    findings.vehicle_changes.update(imu_offset_x=ox, imu_offset_y=oy, imu_offset_z=oz,
                                    imu_mounting_pitch=fit['mounting_pitch_rad'])
    for axis in fit['scale_fitted']:
        findings.vehicle_changes[f'imu_scale_{"xyz"[axis]}'] = fit['scale'][axis]
    return Section('IMU: offsets, scales and mounting pitch', lines)


def step_identify(robot, findings, args):
    """Run `identify`; update the vehicle file's motor keys."""
    bring_up(robot)
    prior = findings.proposed()
    ident = run_identify(robot, prior, findings.calibration)
    before = prior_constants(prior)
    lines = ['| quantity | left | right | vehicle file (mean) | prior |', '|---|---|---|---|---|']
    for name in ('torque_per_volt', 'damping', 'coulomb', 'inertia', 'resistance',
                 'back_emf'):
        cells = [f'{ident.wheels[s][name].value:.4g} +- {ident.wheels[s][name].sigma:.2g}'
                 for s in ('left', 'right')]
        mean = ident.mean[name]
        lines.append(f'| {LABELS[name]} ({UNITS[name]}) | {cells[0]} | {cells[1]} | '
                     f'{mean.value:.4g} +- {mean.sigma:.2g} | {before[name]:.4g} |')
    ke = ', '.join(f'{s} {e.value:.4g} +- {e.sigma:.2g}'
                   for s, e in ident.ke_from_currents.items())
    b_cur = ', '.join(f'{s} {b.value:.3g} +- {b.sigma:.2g}'
                      for s, b in viscous_from_currents(ident).items())
    notes = [f'Ke from the running currents (cross-check, 0.1 A readings): {ke} V s/rad',
             f'b from those currents would be {b_cur} N m s/rad against the prior '
             f'{prior.motor_viscous_friction:.3g}: the 0.1 A steps do not resolve it, so the '
             f'vehicle file gets b = (Kt Ke/Ra + b) - Ke^2/Ra with Ke from the damping and '
             f'the prior b; Kt = Ke (one machine, SI units)',
             'ramp tick phase found: ' + ', '.join(
                 f'{s} {1000 * f.ramp_phase_s:.0f} ms' for s, f in ident.ratio_fits.items()),
             'rms rate residual: ' + ', '.join(
                 f'{s} {f.rms_residual_rad_s:.3f} rad/s' for s, f in ident.ratio_fits.items())]
    findings.vehicle_changes.update(proposed_motor(prior, ident))
    section = Section('Identify: motor constants (wheels lifted)', notes, table=lines)
    path = os.path.join(args.out, 'identify.png')
    section.figures.append(plot_identification(ident, ident.stall, path))
    return section


def step_trim(robot, findings, args):
    """Run `trim`; update the calibration and the vehicle file's COM offset."""
    bring_up(robot)
    vehicle = findings.proposed()
    findings.calibration, changes, result, lines = run_trim(
        robot, vehicle, findings.calibration, args.balance_s)
    findings.vehicle_changes.update(changes)
    section = Section('Trim: balance point', lines)
    section.figures.append(plot_trim(result, os.path.join(args.out, 'trim.png')))
    return section


RUNNERS = {'check': step_check, 'polarity': step_polarity, 'imu': step_imu,
           'identify': step_identify, 'trim': step_trim}


def _extra_poses(text):
    poses = tuple(p.strip() for p in text.split(',') if p.strip())
    for pose in poses:
        if pose not in EXTRA_POSES:
            raise argparse.ArgumentTypeError(f'unknown pose {pose!r} (known: '
                                             f'{", ".join(EXTRA_POSES)})')
    if len(set(poses)) != len(poses):
        raise argparse.ArgumentTypeError(f'a pose is repeated in {text!r}')
    return poses


def _parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='twowheel_commission',
        description='Commission a twowheel robot: bus checks, polarity, accelerometer '
                    'calibration, motor identification and balance trim.')
    parser.add_argument('step', nargs='?', default='all', choices=('all',) + STEPS)
    parser.add_argument('--vehicle', default=None,
                        help='vehicle file in use, the prior (default: the package one)')
    parser.add_argument('--out', default=None,
                        help='output folder (default: commissioning-<UTC date and time>)')
    parser.add_argument('--yes', action='store_true',
                        help='do not ask: assume the robot is placed as each step says')
    parser.add_argument('--calibration', default='',
                        help='start from this calibration.yaml (an earlier session)')
    parser.add_argument('--balance-s', type=float, default=8.0,
                        help='length of the trim balancing run, s (default 8)')
    parser.add_argument('--imu-poses', type=_extra_poses, default=(), metavar='POSE,...',
                        help='extra still poses for imu, to fit the accelerometer scales: '
                             + ', '.join(EXTRA_POSES) + ' (default none)')
    parser.add_argument('--sim', action='store_true',
                        help='commission the simulated robot through the same drivers')
    parser.add_argument('--sim-vehicle', default=None,
                        help='vehicle file of the simulated robot (default: --vehicle)')
    parser.add_argument('--sim-set', action='append', default=[], metavar='KEY=VALUE',
                        help='how the simulated robot differs (doc/commissioning.md); '
                             'repeatable')
    parser.add_argument('--seed', type=int, default=0, help='simulator seed (default 0)')
    parser.add_argument('--i2c-bus', default='/dev/i2c-1')
    parser.add_argument('--md25-address', type=lambda s: int(s, 0), default=0x58,
                        help='7-bit MD25 address (default 0x58)')
    parser.add_argument('--spi-bus', type=int, default=0)
    parser.add_argument('--spi-device', type=int, default=0)
    parser.add_argument('--stepper-port', default='/dev/ttyACM0')
    args = parser.parse_args(argv)
    if (args.sim_vehicle or args.sim_set) and not args.sim:
        parser.error('--sim-vehicle and --sim-set need --sim')
    if not math.isfinite(args.balance_s) or not 1.0 <= args.balance_s <= 60.0:
        parser.error('--balance-s must be within 1..60 s')
    return args


def main(argv=None, read=input):
    """Run the session; return the exit status."""
    args = _parse_args(argv)
    prior_path = os.path.abspath(args.vehicle or default_vehicle_params_path())
    if args.out is None:
        now = datetime.datetime.now(datetime.timezone.utc)
        args.out = f'commissioning-{now.strftime("%Y%m%d-%H%M%S")}'
    operator = ConsoleOperator(yes=args.yes, read=read)
    try:
        prior = load_vehicle_params(prior_path)
        calibration = load_calibration(args.calibration)
        if args.sim:
            sim_base = load_vehicle_params(args.sim_vehicle) if args.sim_vehicle else prior
            sim_params, wiring, rig = parse_sim_settings(args.sim_set, sim_base)
            robot = open_sim_robot(sim_params, wiring, rig, seed=args.seed)
            # The simulated robot places itself; the console still shows each pose.
            robot.operator.console = operator
        else:
            robot = open_hardware_robot(prior, operator, args.i2c_bus, args.md25_address,
                                        args.spi_bus, args.spi_device, args.stepper_port)
    except (ValueError, OSError) as err:
        print(f'twowheel_commission: {err}', file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    findings = Findings(prior, calibration=calibration)
    steps = STEPS if args.step == 'all' else (args.step,)
    status = 0
    try:
        for step in steps:
            operator.say(f'== {step}')
            try:
                section = RUNNERS[step](robot, findings, args)
            except FAILURES as err:
                robot.stop_motors()
                operator.say(f'{step} FAILED: {err}')
                findings.sections.append(Section(step, [str(err)], ok=False))
                status = 1
                break
            findings.sections.append(section)
            for line in section.table + section.lines:
                operator.say(f'  {line}')
    except KeyboardInterrupt:
        operator.say('aborted: motors stopped')
        status = 1
    finally:
        robot.close()

    def confirm(path):
        return operator.confirm(f'overwrite the vehicle file in use, {path}?', default=False)

    paths = write_all(findings, args.out, prior_path, confirm_overwrite=confirm)
    for name, path in paths.items():
        operator.say(f'wrote {name}: {path}')
    return status


if __name__ == '__main__':
    sys.exit(main())
