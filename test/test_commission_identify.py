"""identify against the simulated robot with moved motor constants, through the drivers."""

import pytest

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.identify import check_plausible
from twowheel_ros.commission.identify import IdentifyFailed
from twowheel_ros.commission.identify import prior_constants
from twowheel_ros.commission.identify import proposed_motor
from twowheel_ros.commission.identify import run_identify
from twowheel_ros.commission.identify import viscous_from_currents
from twowheel_ros.commission.motor_fit import Estimate
from twowheel_ros.commission.robot import open_sim_robot
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.model.vehicle import default_vehicle_params

PRIOR = default_vehicle_params()
# Every motor constant moved by 25-30 % from the prior, both ways; the first is the
# case where the damping term the prior's b stands for weighs most (larger b and Ra,
# smaller Ke).
MOVED = (
    {'motor_resistance': 1.3, 'motor_torque_constant': 0.75,
     'motor_back_emf_constant': 0.75, 'motor_rotor_inertia': 1.3,
     'motor_viscous_friction': 1.3, 'motor_coulomb_friction': 0.7},
    {'motor_resistance': 0.7, 'motor_torque_constant': 1.3,
     'motor_back_emf_constant': 1.3, 'motor_rotor_inertia': 0.7,
     'motor_viscous_friction': 0.7, 'motor_coulomb_friction': 1.3},
)


@pytest.fixture(scope='module', params=MOVED, ids=('weaker', 'stronger'))
def identified(request):
    sim = PRIOR.replace(**{k: getattr(PRIOR, k) * f for k, f in request.param.items()})
    robot = open_sim_robot(sim)
    robot.md25.initialise(accel=ACCEL_MAX)
    try:
        return sim, run_identify(robot, PRIOR, Calibration())
    finally:
        robot.close()


@pytest.mark.parametrize('name, tolerance', [
    ('torque_per_volt', 0.05), ('damping', 0.05), ('coulomb', 0.05), ('inertia', 0.10),
    ('resistance', 0.05)])
def test_recovers_the_moved_constants(identified, name, tolerance):
    sim, ident = identified
    truth = prior_constants(sim)[name]
    for side in ('left', 'right'):
        value = ident.wheels[side][name].value
        assert abs(value / truth - 1.0) < tolerance, (side, name, value, truth)
    # The prior is far off: the test would fail if the prior came back.
    assert abs(prior_constants(PRIOR)[name] / truth - 1.0) > 2 * tolerance or name == 'inertia'


def test_running_currents_give_ke_but_do_not_resolve_b(identified):
    sim, ident = identified
    truth = prior_constants(sim)
    for side, ke in ident.ke_from_currents.items():
        assert abs(ke.value - truth['back_emf']) < 3.0 * ke.sigma, (side, ke)
        assert ke.relative < 0.1
        b = viscous_from_currents(ident)[side]
        assert abs(b.value - truth['viscous']) < 3.0 * b.sigma, (side, b)
        # The 0.1 A steps leave b undetermined to a good part of itself.
        assert b.sigma > 0.25 * truth['viscous'], (side, b)


def test_uncertainties_cover_the_error(identified):
    sim, ident = identified
    truth = prior_constants(sim)
    for name in ('torque_per_volt', 'damping', 'coulomb', 'inertia'):
        est = ident.mean[name]
        assert 0.0 < est.sigma
        assert abs(est.value - truth[name]) < 4.0 * est.sigma + 0.01 * truth[name], name


def test_proposed_vehicle_file_values(identified):
    sim, ident = identified
    changes = proposed_motor(PRIOR, ident)
    proposed = PRIOR.replace(**changes)
    assert abs(proposed.motor_resistance / sim.motor_resistance - 1.0) < 0.05
    assert abs(proposed.motor_rotor_inertia / sim.motor_rotor_inertia - 1.0) < 0.15
    assert proposed.motor_torque_constant == proposed.motor_back_emf_constant


def test_implausible_results_are_refused(identified):
    _, ident = identified
    prior = prior_constants(PRIOR)
    far = dict(ident.wheels['left'])
    far['coulomb'] = Estimate(prior['coulomb'] * 5.0, 0.001)
    bad = type(ident)({'left': far, 'right': ident.wheels['right']}, ident.mean,
                      ident.ke_from_currents, ident.ratio_fits, ident.stall_intercepts_a,
                      ident.stall)
    with pytest.raises(IdentifyFailed, match='Coulomb tc.*x the prior'):
        check_plausible(bad, prior)
    apart = dict(ident.wheels['right'])
    apart['inertia'] = Estimate(ident.wheels['left']['inertia'].value * 1.4, 1e-6)
    bad = type(ident)({'left': ident.wheels['left'], 'right': apart}, ident.mean,
                      ident.ke_from_currents, ident.ratio_fits, ident.stall_intercepts_a,
                      ident.stall)
    with pytest.raises(IdentifyFailed, match='left .* and right .* differ'):
        check_plausible(bad, prior)
