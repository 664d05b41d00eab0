"""
Benchmark: how close `twowheel_commission` gets on simulated robots with known errors.

    .venv/bin/python bench/experiments/bench_commission.py [--sine-s S]

Prints, for three robots whose motor constants are moved by up to 30 % from the
default vehicle file (the prior), the relative error of each identified constant
(mean of both wheels) and its stated one-sigma; then commissions a robot with moved
constants and swapped motor channels (`all --sim --yes`, as the end-to-end test) and
prints the `sine` tracking (rms wheel error, deg, mean of seeds 1 and 2) with the
written files, with the robot's true vehicle file, and with the prior. No ROS.
"""

import argparse
import os
import sys
import tempfile

from twowheel_ros.commission import cli
from twowheel_ros.commission.balance_run import CalibratedIo
from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.commission.identify import prior_constants
from twowheel_ros.commission.identify import run_identify
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.commission.sim_settings import parse_sim_settings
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


def identify_errors(prior):
    """Print each case's identification errors and sigmas (percent)."""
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


def sine(sim_params, wiring, vehicle, calibration, duration_s):
    """Return the sine tracking rms (deg) of seeds 1 and 2 for one vehicle file."""
    values = []
    for seed in (1, 2):
        robot = open_sim_robot(sim_params, wiring, seed=seed)
        robot.operator.place('ground')
        io = CalibratedIo(robot, calibration, vehicle)
        result = run_scenario(build_scenario('sine', vehicle, duration_s=duration_s),
                              vehicle, plant_io=io)
        robot.close()
        values.append(result.metrics['tracking_rms_deg'])
    return values


def main():
    """Run both parts and print them."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--sine-s', type=float, default=10.0)
    args = parser.parse_args()
    prior = default_vehicle_params()
    print('identify: error against the simulated truth, mean of both wheels')
    identify_errors(prior)
    out = tempfile.mkdtemp(prefix='bench_commission_')
    argv = ['all', '--sim', '--yes', '--out', out, '--balance-s', '4']
    for item in E2E_SET:
        argv += ['--sim-set', item]
    with open(os.devnull, 'w') as quiet:
        stdout, sys.stdout = sys.stdout, quiet
        try:
            status = cli.main(argv)
        finally:
            sys.stdout = stdout
    print(f'commissioned ({" ".join(E2E_SET)}): exit {status}, files in {out}')
    sim_params, wiring, _ = parse_sim_settings(E2E_SET, prior)
    rows = (('written files', load_vehicle_params(os.path.join(out, 'vehicle.yaml')),
             load_calibration(os.path.join(out, 'calibration.yaml'))),
            ('true vehicle', sim_params, Calibration(left_channel=2)),
            ('prior vehicle', prior, Calibration(left_channel=2)))
    for label, vehicle, calibration in rows:
        values = sine(sim_params, wiring, vehicle, calibration, args.sine_s)
        print(f'sine {args.sine_s:g} s, {label:13s}: tracking rms '
              f'{", ".join(f"{v:.3f}" for v in values)} deg (mean '
              f'{sum(values) / len(values):.3f})')


if __name__ == '__main__':
    main()
