"""The driver side's tilt filter told its payload mass: sca3000_imu and the sim's ImuIo."""

import importlib.util
import math
import os
import time

import pytest
from rclpy.parameter import Parameter
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.params_decl import descriptor
import yaml

PARAMS = default_vehicle_params()
HEAVY_KG = 1.5 * PARAMS.payload_mass
PERIOD_S = 0.005
_STUDY = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                      'bench', 'experiments', 'bench_imu_payload_mass.py')


def _imu_node(context, **values):
    from twowheel_ros.ros.sca3000_imu_node import Sca3000ImuNode
    values.setdefault('transport', 'emulator')
    return Sca3000ImuNode(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in values.items()])


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_the_imu_node_takes_the_controllers_payload_spec_and_builds_its_filter_for_it(
        ros_context):
    node = _imu_node(ros_context, payload_mass_kg=HEAVY_KG)
    try:
        assert node.io.estimator.params.payload_mass == HEAVY_KG
        # The robot itself (battery, sensors, stroke) stays the vehicle file's.
        assert node.io.estimator.params == PARAMS.replace(payload_mass=HEAVY_KG)
        spec = {s.name: s for s in BalanceLoop(PARAMS).param_specs}['payload_mass_kg']
        shown, want = node.describe_parameter('payload_mass_kg'), descriptor(spec)
        assert (shown.description, shown.additional_constraints) == (
            want.description, want.additional_constraints)
        assert shown.floating_point_range == want.floating_point_range
        for bad in (0.0, -1.0, math.nan, 10.0):
            result = node.set_parameters([Parameter('payload_mass_kg', value=bad)])[0]
            assert not result.successful and 'payload_mass_kg' in result.reason, bad
        assert node.get_parameter('payload_mass_kg').value == HEAVY_KG
        status = node.io.diagnostic(0.0)
        assert float(_values(status)['payload_mass_kg']) == HEAVY_KG
    finally:
        node.destroy_node()
    untold = _imu_node(ros_context)
    try:
        assert untold.io.estimator.params.payload_mass == PARAMS.payload_mass
    finally:
        untold.destroy_node()


def test_a_run_time_change_builds_the_filter_off_the_loop_and_carries_the_estimate(
        ros_context):
    node = _imu_node(ros_context)
    io = node.io
    stamp = conversions.stamp_from_ns(0)
    try:
        for k in range(20):
            io.sample(stamp, k * PERIOD_S, (0.01 * k, 0.01 * k), (1.0, 1.0), 0.0)
        old = io.estimator
        assert node.set_parameters([Parameter('payload_mass_kg', value=0.6)])[0].successful
        # Taken at once, designed elsewhere: the filter in force holds until it is ready.
        assert io.estimator is old and io.payload_mass_kg == PARAMS.payload_mass
        assert _values(io.diagnostic(0.0))['payload design'] == 'designing for 0.6 kg'
        before = io.estimate
        deadline = time.monotonic() + 300.0
        while io.payload_mass_kg != 0.6 and time.monotonic() < deadline:
            time.sleep(0.05)
            io._take_payload_filter()
        assert io.payload_mass_kg == 0.6
        assert io.estimator.period_s == old.period_s and io.estimator.config == old.config
        # The estimate goes on from where it was, not from a restart.
        assert io.estimator.last == before
        after = io.sample(stamp, 20 * PERIOD_S, (0.2, 0.2), (1.0, 1.0), 0.0)
        assert abs(after.theta_rad - before.theta_rad) < 0.01
        values = _values(io.diagnostic(0.0))
        assert float(values['payload_mass_kg']) == 0.6
        assert values['payload design'] == 'designed for 0.6 kg'
    finally:
        node.destroy_node()


def test_one_wildcard_section_tells_the_imu_node_and_the_controller(ros_context, tmp_path):
    from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
    from twowheel_ros.ros.sca3000_imu_node import Sca3000ImuNode
    path = tmp_path / 'payload.yaml'
    path.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'payload_mass_kg': HEAVY_KG}},
        '/**/sca3000_imu': {'ros__parameters': {'transport': 'emulator'}}}))
    args = ['--ros-args', '--params-file', str(path), '-r', '__ns:=/robot5']
    imu = Sca3000ImuNode(context=ros_context, use_global_arguments=False, cli_args=args)
    controller = BalanceControllerNode(context=ros_context, use_global_arguments=False,
                                       cli_args=args)
    try:
        assert imu.io.payload_mass_kg == HEAVY_KG
        assert controller.loop.estimator.params.payload_mass == HEAVY_KG
        assert controller.loop.params['payload_mass_kg'] == HEAVY_KG
    finally:
        imu.destroy_node()
        controller.destroy_node()


def _vehicle_file(tmp_path, payload_mass_kg):
    with open(default_vehicle_params_path()) as stream:
        data = yaml.safe_load(stream)
    data['payload']['mass'] = payload_mass_kg
    path = tmp_path / 'vehicle.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _raise_payload_on_the_sim(context, vehicle_file, imu_kg, loop_kg):
    """
    Balance the lockstep sim node on its imu/data estimate; raise the payload 30 mm at 0.5 s.

    The study's own run (bench/experiments/bench_imu_payload_mass.py) for 5 s: the
    sim's ImuIo told `imu_kg`, a BalanceLoop on the vehicle file told `loop_kg`.
    Return (worst true pitch in rad, tripped, final payload stroke in m).
    """
    spec = importlib.util.spec_from_file_location('bench_imu_payload_mass', _STUDY)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    return study.sim_run(vehicle_file, imu_kg, loop_kg, 5.0, context=context)


@pytest.mark.parametrize('imu_kg, loop_kg',
                         [(HEAVY_KG, HEAVY_KG), (HEAVY_KG, PARAMS.payload_mass)])
def test_the_sim_balances_a_heavier_payload_through_a_move_when_its_filter_is_told(
        ros_context, tmp_path, imu_kg, loop_kg):
    # The simulated robot carries 1.5x the file's payload; its filter told the mass, it
    # balances with the controller told too, and with the controller untold (the
    # filter's mass decides).
    worst_rad, tripped, payload_m = _raise_payload_on_the_sim(
        ros_context, _vehicle_file(tmp_path, HEAVY_KG), imu_kg, loop_kg)
    assert not tripped
    assert worst_rad < math.radians(5.0)
    assert payload_m > 0.02


def test_the_sim_rocks_when_only_the_controller_is_told(ros_context, tmp_path):
    # The filter on the file's payload while the robot carries 1.5x: the told gains
    # alone leave the body rocking ever wider.
    worst_rad, tripped, _ = _raise_payload_on_the_sim(
        ros_context, _vehicle_file(tmp_path, HEAVY_KG), PARAMS.payload_mass, HEAVY_KG)
    assert tripped or worst_rad > math.radians(8.0)


def test_the_sim_diagnostics_show_the_mass_in_force_and_a_return_drops_the_design(
        ros_context):
    from twowheel_ros.ros.sim_node import SimNode
    node = SimNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('payload_mass_kg', value=HEAVY_KG)])
    try:
        status = node.imu.diagnostic(0.0)
        assert float(_values(status)['payload_mass_kg']) == HEAVY_KG
        assert node.set_parameters([Parameter('payload_mass_kg', value=0.6)])[0].successful
        assert node.imu.payload_design_note == 'designing for 0.6 kg'
        # Back to the mass in force: the design in the making is dropped.
        assert node.set_parameters(
            [Parameter('payload_mass_kg', value=HEAVY_KG)])[0].successful
        assert node.imu._redesign.pending_kg is None
        assert node.imu.payload_mass_kg == HEAVY_KG
    finally:
        node.on_shutdown()
        node.destroy_node()
