"""
End to end: commission a miswired robot with moved constants, then balance it on `sine`.

`twowheel_commission all --sim --yes` on a simulated robot whose motor constants differ
from the vehicle file and whose motor channels are swapped; then the headless runner
balances the same robot with the written vehicle.yaml and calibration.yaml, and with
its true vehicle file (and the true wiring correction), over the same seeds. One
run's sine tracking scatters with the seed (the rocking in the motors' friction
band, which any change of the files reshuffles; doc/decisions/commissioning.md), less
over 30 s than over 10 s. So the medians of 30 s runs over five seeds are compared, the
files' allowed to exceed the truth's by twice the standard error of that
difference, computed from the runs' own scatter and printed on failure; the written
files must also beat the prior vehicle file by far.
"""

import math
import os
import statistics

import pytest

from twowheel_ros.commission import cli
from twowheel_ros.commission.balance_run import CalibratedIo
from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.commission.sim_settings import parse_sim_settings
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario

SIM_SET = ('motor.resistance=8.5', 'motor.torque_constant=0.41',
           'motor.back_emf_constant=0.41', 'motor.coulomb_friction=0.09',
           'motor.rotor_inertia=4.5e-4', 'wiring.swap_channels=true')
SEEDS = tuple(range(5))
SINE_S = 30.0
# The standard error of a median of n normal samples is this factor times s / sqrt(n).
MEDIAN_SE_FACTOR = math.sqrt(math.pi / 2.0)


# (kind, seed) -> tracking rms: each run is its own test item, so that no item runs
# long on a loaded machine; the comparison reuses them.
_RUNS = {}


def _sine_tracking(out, kind, seed):
    key = (kind, seed)
    if key not in _RUNS:
        prior = default_vehicle_params()
        sim_params, wiring, _ = parse_sim_settings(SIM_SET, prior)
        true_wiring = Calibration(left_channel=2)
        vehicle, calibration = {
            'files': (load_vehicle_params(out / 'vehicle.yaml'),
                      load_calibration(out / 'calibration.yaml')),
            'truth': (sim_params, true_wiring),
            'prior': (prior, true_wiring)}[kind]
        robot = open_sim_robot(sim_params, wiring, seed=seed)
        robot.operator.place('ground')
        io = CalibratedIo(robot, calibration, vehicle)
        result = run_scenario(build_scenario('sine', vehicle, duration_s=SINE_S), vehicle,
                              plant_io=io)
        robot.close()
        assert not result.metrics['fell'], key
        _RUNS[key] = result.metrics['tracking_rms_deg']
    return _RUNS[key]


def _median_se(values):
    return MEDIAN_SE_FACTOR * statistics.stdev(values) / math.sqrt(len(values))


@pytest.fixture(scope='module')
def commissioned(tmp_path_factory):
    out = tmp_path_factory.mktemp('commission')
    argv = ['all', '--sim', '--yes', '--out', str(out)]
    for item in SIM_SET:
        argv += ['--sim-set', item]
    assert cli.main(argv) == 0
    return out


def test_writes_every_output(commissioned):
    for name in ('calibration.yaml', 'vehicle.yaml', 'commission_params.yaml', 'report.md',
                 'identify.png', 'trim.png'):
        assert os.path.getsize(commissioned / name) > 0, name
    report = (commissioned / 'report.md').read_text()
    for title in ('Check', 'Polarity', 'IMU', 'Identify', 'Trim',
                  'Balance gains redesigned'):
        assert f'## {title}' in report
    assert '(FAILED)' not in report
    assert load_calibration(commissioned / 'calibration.yaml').left_channel == 2


@pytest.mark.parametrize('seed', SEEDS)
@pytest.mark.parametrize('kind', ('files', 'truth'))
def test_balances_sine(commissioned, kind, seed):
    assert 0.0 < _sine_tracking(commissioned, kind, seed) < 10.0


def test_balances_sine_as_well_as_with_the_true_vehicle_file(commissioned):
    with_files = [_sine_tracking(commissioned, 'files', seed) for seed in SEEDS]
    with_truth = [_sine_tracking(commissioned, 'truth', seed) for seed in SEEDS]
    # The prior is about twice as far off: one seed shows it.
    with_prior = _sine_tracking(commissioned, 'prior', SEEDS[0])
    allowance = 2.0 * math.hypot(_median_se(with_files), _median_se(with_truth))
    files = statistics.median(with_files)
    truth = statistics.median(with_truth)
    detail = (f'median over seeds {SEEDS}: files {files:.3f}, truth {truth:.3f} deg, '
              f'allowance {allowance:.3f} deg; runs: files {with_files}, truth '
              f'{with_truth}, prior {with_prior}')
    assert files <= truth + allowance, detail
    assert max(with_files) < 0.8 * with_prior, detail
