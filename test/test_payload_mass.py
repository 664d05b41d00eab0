"""The loop told its payload mass: the design it builds, and the rig balancing on it."""

import math

import numpy as np
import pytest

from twowheel_ros.control import gain_design
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.control.loop_params import payload_mass_max_kg
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import catalogue
from twowheel_ros.scenarios.runner import RigIo
from twowheel_ros.scenarios.runner import run_scenario

PARAMS = default_vehicle_params()
RAISE_AT_S = 0.5
RUN_S = 3.0


@pytest.fixture(scope='module')
def light_loop():
    return BalanceLoop(PARAMS, {'payload_mass_kg': 0.5 * PARAMS.payload_mass})


def test_the_default_is_the_vehicle_files_mass_and_the_parameter_is_read_only():
    spec = {s.name: s for s in BalanceLoop(PARAMS).param_specs}['payload_mass_kg']
    assert spec.default == PARAMS.payload_mass
    assert spec.unit == 'kg' and spec.read_only
    assert spec.high == pytest.approx(payload_mass_max_kg(PARAMS))
    for bad in (0.0, -0.5, math.nan, 10.0):
        with pytest.raises(ValueError, match='payload_mass_kg'):
            spec.validate(bad)


def test_a_told_mass_redesigns_the_gains_and_the_filter_model(light_loop):
    light = PARAMS.replace(payload_mass=0.5 * PARAMS.payload_mass)
    designed = gain_design.design_schedule(light)
    got = light_loop.params
    assert got['lqr_tilt_kp'] == pytest.approx([g.tilt_kp for g in designed.gains])
    assert got['lqr_tilt_kp'] != BalanceLoop(PARAMS).params['lqr_tilt_kp']
    assert light_loop.design.payload_mass == light.payload_mass
    assert light_loop.estimator.params.payload_mass == light.payload_mass
    # The robot itself (battery, stroke, sensors) stays the vehicle file's.
    assert light_loop.vehicle is PARAMS


def test_gains_given_with_the_mass_are_kept():
    gains = BalanceLoop(PARAMS).params['lqr_tilt_kp']
    own = [1.1 * k for k in gains]
    loop = BalanceLoop(PARAMS, {'payload_mass_kg': 0.3, 'lqr_tilt_kp': own})
    assert loop.params['lqr_tilt_kp'] == pytest.approx(own)
    assert loop.estimator.params.payload_mass == 0.3


def test_through_the_filter_the_design_mass_decides_the_stability():
    # With the true state the gains hold at half the payload (worst_radii); through a
    # filter built on the file's mass they do not, through one built on the true mass
    # they do.
    light = PARAMS.replace(payload_mass=0.5 * PARAMS.payload_mass)
    gains = gain_design.design_schedule(PARAMS).at(0.0)
    nominal = gain_design.filter_loop_radius(TiltEstimator(PARAMS, 5e-3), light, 0.0, gains)
    told = gain_design.filter_loop_radius(TiltEstimator(light, 5e-3), light, 0.0, gains)
    assert nominal > 1.0
    assert told < 1.0


def _raise_payload_run(factor, told):
    """Raise the payload 30 mm on the rig of a robot with `factor` x the file's payload."""
    real = PARAMS.replace(payload_mass=factor * PARAMS.payload_mass)
    scenario = catalogue.Scenario(
        'payload mass', RUN_S, catalogue.PiecewiseWheelReference([0.0, RUN_S], [0.0, 0.0],
                                                                 [0.0, 0.0]),
        catalogue.PiecewiseLinear([0.0, RAISE_AT_S, RAISE_AT_S + 1e-4], [0.0, 0.0, 0.03]))
    config = {'payload_mass_kg': real.payload_mass} if told else None
    return run_scenario(scenario, PARAMS, io='rig', plant_io=RigIo(real, 0), loop_config=config)


@pytest.mark.parametrize('factor', [0.5, 1.5])
def test_the_rig_balances_through_a_payload_move_when_told_its_payload(factor):
    result = _raise_payload_run(factor, told=True)
    theta = np.asarray(result.log.column('true_theta_rad'))
    assert not result.tripped, result.trip_reason
    assert np.max(np.abs(theta)) < math.radians(5.0)
    assert result.log.column('true_payload_m')[-1] > 0.01


def test_the_rig_falls_with_half_the_payload_when_not_told():
    result = _raise_payload_run(0.5, told=False)
    theta = np.asarray(result.log.column('true_theta_rad'))
    assert result.tripped or np.max(np.abs(theta)) > math.radians(15.0)


def test_the_node_takes_the_mass_at_start_shows_its_gains_and_refuses_it_later(ros_context):
    from rclpy.parameter import Parameter

    from twowheel_ros.ros.balance_controller_node import BalanceControllerNode

    mass = 0.5 * PARAMS.payload_mass
    node = BalanceControllerNode(context=ros_context, use_global_arguments=False,
                                 parameter_overrides=[Parameter('payload_mass_kg', value=mass)])
    try:
        assert node.loop.estimator.params.payload_mass == mass
        shown = node.get_parameter('lqr_tilt_kp').value
        assert list(shown) == pytest.approx(node.loop.params['lqr_tilt_kp'])
        assert list(shown) != pytest.approx(BalanceLoop(PARAMS).params['lqr_tilt_kp'])
        result = node.set_parameters([Parameter('payload_mass_kg', value=0.4)])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.loop.design.payload_mass == mass
    finally:
        node.destroy_node()
