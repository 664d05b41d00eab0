"""
Benchmark: how close `twowheel_commission` gets on simulated robots with known errors.

    .venv/bin/python bench/experiments/bench_commission.py [--part identify|e2e|swaps|trim]
        [--part trim-estimate] [--seeds 0-7] [--sine-s S]

`identify` prints, for three robots whose motor constants are moved by up to 30 % from
the default vehicle file (the prior), the relative error of each identified constant
(mean of both wheels) and its stated one-sigma, and what the MD25's running currents
give for Ke and b. `e2e` commissions a robot with moved constants and swapped motor
channels (`all --sim --yes`, as the end-to-end test) and prints the `sine` tracking
(rms wheel error, deg) per seed with the written files, the robot's true vehicle file
and the prior, with the median, mean and spread. `swaps` runs the true vehicle file
with each commissioned quantity put in, one at a time. `trim` runs the true vehicle
file with the balance trim off by a few hundredths of a degree. `trim-estimate` runs
the trim step on the end-to-end robot (true vehicle file and wiring) per seed, with
no centre-of-mass offset and with 3 mm, and prints the error of its Hann-weighted
mean, its stated sigma, and the error a plain mean of the run's second half would
have had on the same run. No ROS.
"""

import argparse
import math
import os
import statistics
import sys
import tempfile

from twowheel_ros.commission import cli
from twowheel_ros.commission.balance_run import CalibratedIo
from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.commission.identify import prior_constants
from twowheel_ros.commission.identify import run_identify
from twowheel_ros.commission.identify import viscous_from_currents
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.commission.sim_settings import parse_sim_settings
from twowheel_ros.commission.trim import run_trim
from twowheel_ros.commission.trim import TrimFailed
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario

# Factors on (Ra, Kt = Ke, Jm, b, tc).
CASES = {'prior': (1.0, 1.0, 1.0, 1.0, 1.0), 'weak': (1.3, 0.75, 1.3, 1.3, 0.7),
         'strong': (0.7, 1.3, 0.7, 0.7, 1.3)}
E2E_SET = ('motor.resistance=8.5', 'motor.torque_constant=0.41',
           'motor.back_emf_constant=0.41', 'motor.coulomb_friction=0.09',
           'motor.rotor_inertia=4.5e-4', 'wiring.swap_channels=true')
MOTOR_KEYS = ('motor_resistance', 'motor_torque_constant', 'motor_back_emf_constant',
              'motor_rotor_inertia', 'motor_viscous_friction', 'motor_coulomb_friction',
              'chassis_com_forward_offset')
TRIM_ERRORS_DEG = (-0.05, -0.02, 0.02, 0.05)


def identify_errors(prior):
    """Print each case's identification errors and sigmas (percent), and Ke, b from currents."""
    for name, (ra, kt, jm, b, tc) in CASES.items():
        sim = prior.replace(motor_resistance=prior.motor_resistance * ra,
                            motor_torque_constant=prior.motor_torque_constant * kt,
                            motor_back_emf_constant=prior.motor_back_emf_constant * kt,
                            motor_rotor_inertia=prior.motor_rotor_inertia * jm,
                            motor_viscous_friction=prior.motor_viscous_friction * b,
                            motor_coulomb_friction=prior.motor_coulomb_friction * tc)
        robot = open_sim_robot(sim)
        robot.md25.initialise(accel=10)
        ident = run_identify(robot, prior, Calibration())
        robot.close()
        truth = prior_constants(sim)
        cells = []
        for key in ('torque_per_volt', 'damping', 'coulomb', 'inertia', 'resistance',
                    'back_emf'):
            est = ident.mean[key]
            cells.append(f'{key} {100 * (est.value / truth[key] - 1):+.2f} % '
                         f'(sigma {100 * est.relative:.2f} %)')
        print(f'{name:7s}', '; '.join(cells))
        # What the running currents give: Ke = (V - Ra i) / w, then b = c - Ke^2 / Ra.
        b_values = viscous_from_currents(ident)
        for side, ke in ident.ke_from_currents.items():
            b_cur = b_values[side]
            ke_error = 100 * (ke.value / truth['back_emf'] - 1)
            print(f'        {side}: Ke from currents {ke_error:+.2f} % (sigma '
                  f'{100 * ke.relative:.2f} %); b from them {b_cur.value:.3g} +- '
                  f'{b_cur.sigma:.2g} N m s/rad (truth {truth["viscous"]:.3g}); b Ra/Ke is '
                  f'{100 * truth["viscous"] * truth["resistance"] / truth["back_emf"] ** 2:.1f}'
                  f' % of c/k')


def trim_estimates(sim_params, wiring, seeds):
    """Print the trim step's error per seed: Hann-weighted (used) and plain half mean."""
    print('trim step, 8 s in place, error against the static balance tilt (deg)')
    for offset_m in (0.0, 0.003):
        robot_params = sim_params.replace(chassis_com_forward_offset=offset_m)
        moment = sum(m * r for m, r, _, _, _ in robot_params.body_parts(0.0))
        balance_rad = -math.atan(robot_params.chassis_mass * offset_m / moment)
        used, plain, sigmas = [], [], []
        for seed in seeds:
            robot = open_sim_robot(robot_params, wiring, seed=seed)
            try:
                _, _, result, _ = run_trim(robot, robot_params, Calibration(left_channel=2))
            except TrimFailed as err:
                print(f'  offset {1000 * offset_m:.0f} mm seed {seed}: {err}')
                continue
            finally:
                robot.close()
            tilts = result['tilts_rad']
            used.append(math.degrees(result['trim_rad'] - balance_rad))
            plain.append(math.degrees(statistics.fmean(tilts[len(tilts) // 2:]) - balance_rad))
            sigmas.append(math.degrees(result['trim_sigma_rad']))
        for label, values in (('Hann after 1 s', used), ('plain second half', plain)):
            rms = math.sqrt(statistics.fmean(v * v for v in values))
            print(f'  offset {1000 * offset_m:.0f} mm, {label:17s}: rms {rms:.4f} | '
                  + ' '.join(f'{v:+.4f}' for v in values))
        print(f'  offset {1000 * offset_m:.0f} mm, stated sigma {statistics.fmean(sigmas):.4f}')


def sine(sim_params, wiring, vehicle, calibration, seeds, duration_s):
    """Return the sine tracking rms (deg) of each seed for one vehicle file."""
    values = []
    for seed in seeds:
        robot = open_sim_robot(sim_params, wiring, seed=seed)
        robot.operator.place('ground')
        io = CalibratedIo(robot, calibration, vehicle)
        result = run_scenario(build_scenario('sine', vehicle, duration_s=duration_s),
                              vehicle, plant_io=io)
        robot.close()
        values.append(math.inf if result.metrics['fell'] else
                      result.metrics['tracking_rms_deg'])
    return values


def print_row(label, values):
    """Print one row: per-seed values, median, mean, spread, standard error of the median."""
    spread = statistics.stdev(values) if len(values) > 1 else 0.0
    se = math.sqrt(math.pi / 2.0) * spread / math.sqrt(len(values))
    print(f'{label:34s} median {statistics.median(values):6.3f} mean '
          f'{statistics.mean(values):6.3f} sd {spread:5.3f} se(median) {se:5.3f} | '
          + ' '.join(f'{v:.3f}' for v in values), flush=True)


def commission(prior):
    """Run `all --sim --yes` on the end-to-end robot; return (vehicle, calibration)."""
    out = tempfile.mkdtemp(prefix='bench_commission_')
    argv = ['all', '--sim', '--yes', '--out', out]
    for item in E2E_SET:
        argv += ['--sim-set', item]
    with open(os.devnull, 'w') as quiet:
        stdout, sys.stdout = sys.stdout, quiet
        try:
            status = cli.main(argv)
        finally:
            sys.stdout = stdout
    print(f'commissioned ({" ".join(E2E_SET)}): exit {status}, files in {out}')
    calibration = load_calibration(os.path.join(out, 'calibration.yaml'))
    print(f'  trim {math.degrees(calibration.tilt_trim_rad):+.4f} deg, mounting pitch '
          f'{math.degrees(calibration.mounting_pitch_rad):+.4f} deg, offsets '
          f'{calibration.offset_mps2} m/s^2')
    return load_vehicle_params(os.path.join(out, 'vehicle.yaml')), calibration


def _seeds(text):
    if '-' in text:
        first, last = text.split('-')
        return tuple(range(int(first), int(last) + 1))
    return tuple(int(s) for s in text.split(','))


def main():
    """Run the chosen parts and print them."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--part', action='append',
                        choices=('identify', 'e2e', 'swaps', 'trim', 'trim-estimate'))
    parser.add_argument('--seeds', type=_seeds, default=tuple(range(8)))
    parser.add_argument('--sine-s', type=float, default=10.0)
    args = parser.parse_args()
    parts = args.part or ['identify', 'e2e']
    prior = default_vehicle_params()
    if 'identify' in parts:
        print('identify: error against the simulated truth, mean of both wheels')
        identify_errors(prior)
    sim_params, wiring, _ = parse_sim_settings(E2E_SET, prior)
    true_wiring = Calibration(left_channel=2)
    seeds, sine_s = args.seeds, args.sine_s
    print(f'sine {sine_s:g} s, tracking rms (deg), seeds {seeds[0]}..{seeds[-1]}')
    if 'e2e' in parts or 'swaps' in parts:
        proposed, calibration = commission(prior)
    if 'e2e' in parts:
        for label, vehicle, cal in (('written files', proposed, calibration),
                                    ('true vehicle', sim_params, true_wiring),
                                    ('prior vehicle', prior, true_wiring)):
            print_row(label, sine(sim_params, wiring, vehicle, cal, seeds, sine_s))
    if 'swaps' in parts:
        rows = [('true + calibration (all)', sim_params, calibration),
                ('true + trim only', sim_params,
                 true_wiring.replace(tilt_trim_rad=calibration.tilt_trim_rad)),
                ('true + imu correction only', sim_params,
                 calibration.replace(tilt_trim_rad=0.0)),
                ('written vehicle, true calibration', proposed, true_wiring)]
        for key in MOTOR_KEYS:
            rows.append((f'true + {key}', sim_params.replace(**{key: getattr(proposed, key)}),
                         true_wiring))
        for label, vehicle, cal in rows:
            print_row(label, sine(sim_params, wiring, vehicle, cal, seeds, sine_s))
    if 'trim-estimate' in parts:
        trim_estimates(sim_params, wiring, seeds)
    if 'trim' in parts:
        for error in (0.0,) + TRIM_ERRORS_DEG:
            cal = true_wiring.replace(tilt_trim_rad=math.radians(error))
            print_row(f'true vehicle, trim {error:+.2f} deg',
                      sine(sim_params, wiring, sim_params, cal, seeds, sine_s))


if __name__ == '__main__':
    main()
