"""The loop told its payload mass: the design it builds, and the rig balancing on it."""

import math

import numpy as np
import pytest
import yaml

from twowheel_ros.control import gain_design  # noqa: I100
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import design_for_payload
from twowheel_ros.control.control_loop import Measurement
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


def test_the_default_is_the_vehicle_files_mass_within_what_the_actuator_holds():
    spec = {s.name: s for s in BalanceLoop(PARAMS).param_specs}['payload_mass_kg']
    assert spec.default == PARAMS.payload_mass
    assert spec.unit == 'kg'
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


def _stepped_loop(steps):
    loop = BalanceLoop(PARAMS)
    loop.enable(True)
    for k in range(steps):
        loop.step(k * loop.period_s, STILL)
    return loop


STILL = Measurement(wheel_rel_rad=(0.01, 0.01), accel_mps2=(-0.2, 0.0, 9.8), payload_q_m=0.0)


def test_a_design_made_elsewhere_switches_a_running_loop_without_a_filter_restart():
    loop = _stepped_loop(20)
    design = design_for_payload(PARAMS, 0.3, loop.params, loop.period_s)
    tuned = loop.params['estimator_tilt_accel_noise']
    loop.set_param('estimator_tilt_accel_noise', 0.3)
    with pytest.raises(ValueError, match='other tilt filter settings'):
        loop.adopt_payload_design(design)
    assert loop.design is PARAMS
    loop = _stepped_loop(20)
    twin = _stepped_loop(20)
    before = loop.estimate
    loop.adopt_payload_design(design)
    assert loop.params == BalanceLoop(PARAMS, {'payload_mass_kg': 0.3}).params
    assert loop.params['estimator_tilt_accel_noise'] == tuned
    assert loop.estimator is design.estimator and loop.design.payload_mass == 0.3
    assert loop.estimator.last == before
    # The estimate goes on from where it was, near the unswitched loop's, not restarted
    # from the accelerometer alone.
    tilt = loop.step(20 * loop.period_s, STILL).status['tilt_rad']
    unswitched = twin.step(20 * twin.period_s, STILL).status['tilt_rad']
    twin.restart_estimate()
    restarted = twin.step(21 * twin.period_s, STILL).status['tilt_rad']
    assert abs(tilt - unswitched) < 0.2 * abs(unswitched - restarted)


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


def test_the_node_designs_at_start_and_a_run_time_change_off_the_loop(ros_context):
    import time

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
        # At run time the parameter is taken at once and the design made elsewhere: the
        # old one holds until the node takes the new one between two steps.
        assert node.set_parameters([Parameter('payload_mass_kg', value=0.75)])[0].successful
        assert node.loop.design.payload_mass == mass
        deadline = time.monotonic() + 300.0
        while node.loop.design.payload_mass != 0.75 and time.monotonic() < deadline:
            time.sleep(0.05)
            node._take_payload_design()
        assert node.loop.design.payload_mass == 0.75
        assert node.loop.estimator.params.payload_mass == 0.75
        heavy = BalanceLoop(PARAMS, {'payload_mass_kg': 0.75}).params['lqr_tilt_kp']
        assert list(node.get_parameter('lqr_tilt_kp').value) == pytest.approx(heavy)
        assert node.loop.params['lqr_tilt_kp'] == pytest.approx(heavy)
    finally:
        node.destroy_node()


def test_switching_design_while_balancing_on_the_rig_keeps_the_body_up():
    # 1.5x the payload: on the file's design the body rocks ever wider and falls within
    # the run; told at 1 s, between two steps, it balances through the payload move.
    heavy = PARAMS.replace(payload_mass=1.5 * PARAMS.payload_mass)
    io = RigIo(heavy, 0)
    loop = BalanceLoop(PARAMS)
    design = design_for_payload(PARAMS, heavy.payload_mass, loop.params, loop.period_s)
    loop.enable(True)
    worst_rad = 0.0
    for k in range(int(round(5.0 / loop.period_s))):
        t_s = k * loop.period_s
        if t_s >= RAISE_AT_S:
            loop.set_payload_setpoint(0.03)
        out = loop.step(t_s, io.read(t_s))
        if k == int(round(1.0 / loop.period_s)):
            loop.adopt_payload_design(design)
        worst_rad = max(worst_rad, abs(io.true_state().q[2]))
        io.command(out.volts_l, out.volts_r, out.payload_target_m)
        io.advance(loop.period_s)
    assert not loop.supervisor.tripped, loop.supervisor.reason
    assert worst_rad < math.radians(5.0)
    assert io.true_state().q[3] > 0.02


def test_a_design_that_fails_in_the_worker_is_reported_with_its_reason():
    import time

    from twowheel_ros.control.payload_redesign import PayloadRedesign

    redesign = PayloadRedesign()
    try:
        # The vehicle file refuses a negative mass: the worker's error comes back.
        redesign.submit(PARAMS, -1.0, BalanceLoop(PARAMS).params, 5e-3)
        assert redesign.pending_kg == -1.0
        deadline = time.monotonic() + 300.0
        with pytest.raises(RuntimeError, match='payload of -1 kg failed: .*positive'):
            while time.monotonic() < deadline:
                redesign.take()
                time.sleep(0.05)
        assert redesign.pending_kg is None and redesign.take() is None
    finally:
        redesign.close()


def test_twowheel_gains_tells_every_node_the_payload_mass_and_refuses_one_out_of_range(
        tmp_path, capsys):
    out = tmp_path / 'gains.yaml'
    assert gain_design.main(['--payload-mass', '0.9', '--out', str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    # The imu's filter must be told as well as the controller: one section for all.
    assert doc['/**']['ros__parameters'] == {'payload_mass_kg': 0.9}
    assert 'payload_mass_kg' not in doc['balance_controller']['ros__parameters']
    assert gain_design.main(['--payload-mass', '9']) == 2
    assert 'payload_mass_kg' in capsys.readouterr().err
