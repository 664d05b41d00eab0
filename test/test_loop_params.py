"""Tests of the tunables' schema (control/loop_params, control/param_schema), no ROS."""

import ast
import inspect
import math

import pytest

from twowheel_ros.control import control_loop
from twowheel_ros.control import controllers
from twowheel_ros.control import loop_params
from twowheel_ros.control import trajectory_intake
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.param_schema import ParamSpec
from twowheel_ros.control.param_schema import spec_table
from twowheel_ros.model.vehicle import default_vehicle_params


@pytest.fixture(scope='module')
def loop():
    return BalanceLoop(default_vehicle_params())


def _keys_read(source, dict_names):
    """Return the string keys read as d['key'] or d[prefix + 'key'] for d in dict_names."""
    keys = set()
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Subscript):
            continue
        target = node.value
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, 'id', None)
        if name not in dict_names:
            continue
        key = node.slice
        if isinstance(key, ast.Constant) and isinstance(key.value, str):
            keys.add(key.value)
        elif isinstance(key, ast.BinOp) and isinstance(key.right, ast.Constant):
            # p[pd + 'friction_ff_mode']: both the plain and the pd_ name are read.
            keys.update({key.right.value, 'pd_' + key.right.value})
    return keys


def test_every_tunable_the_loop_reads_has_a_schema_entry(loop):
    # The names come from the code that reads them, not from a typed list.
    read = _keys_read(inspect.getsource(control_loop), {'p', 'new', '_params'})
    read |= _keys_read(inspect.getsource(loop_params), {'p'})
    read |= _keys_read(inspect.getsource(trajectory_intake), {'p'})
    read |= _keys_read(inspect.getsource(controllers.GainSchedule), {'data'})
    for prefix in (loop_params.LQR_PREFIX, loop_params.RECOVERY_PREFIX):
        read |= {prefix + n for n in controllers.ControllerGains.field_names()}
    assert len(read) > 50
    names = {spec.name for spec in loop.param_specs}
    assert read - names == set(), 'read by the loop but not in the schema'
    assert names - read == set(), 'in the schema but never read by the loop'
    assert set(loop.params) == names


def test_every_entry_has_type_unit_range_and_description(loop):
    for spec in loop.param_specs:
        assert spec.description, spec.name
        assert spec.validate(spec.default) == spec.default, spec.name
        if spec.type_name in ('float', 'int', 'float_list'):
            assert spec.unit, spec.name
            assert spec.low is not None and spec.high is not None, spec.name
            assert spec.low <= min(_items(spec.default)) <= max(_items(spec.default)) \
                <= spec.high, spec.name
            assert spec.unit in spec.help_text() and spec.range_text() in spec.help_text()
        elif spec.type_name == 'str':
            assert spec.choices, spec.name


def _items(value):
    return value if isinstance(value, list) else [value]


def test_vehicle_limits_are_part_of_the_range():
    vehicle = default_vehicle_params().replace(motor_battery_voltage=9.0)
    table = spec_table(BalanceLoop(vehicle).param_specs)
    assert table['max_volts'].high == 9.0 and table['max_volts'].default == 9.0
    assert table['gain_schedule_q_m'].high == vehicle.actuator_stroke
    with pytest.raises(ValueError, match=r"'max_volts': 10.0 is above the maximum 9 "
                                         r'\(allowed: \[0.1, 9\] V\)'):
        table['max_volts'].validate(10.0)


@pytest.mark.parametrize('name, value', [
    ('pd_tilt_kp', 5e3), ('pd_tilt_kp', -math.inf), ('sensor_timeout_s', 0.0),
    ('max_tilt_rad', 10.0), ('payload_max_speed_m_s', 1.0), ('trajectory_max_points', -1),
    ('controller', 'pid'), ('lqr_tilt_kp', [70.0] * 6 + [math.nan]),
])
def test_a_refused_value_names_the_parameter_value_and_range(loop, name, value):
    before = loop.params
    with pytest.raises(ValueError) as info:
        loop.set_param(name, value)
    message = str(info.value)
    assert repr(name) in message
    spec = spec_table(loop.param_specs)[name]
    assert spec.range_text() in message
    shown = value[-1] if isinstance(value, list) else value
    assert repr(shown) in message or str(shown) in message
    assert loop.params == before


def test_schedules_are_parsed_only_when_a_schedule_input_changes(loop, monkeypatch):
    calls = []
    real = loop_params.schedules_from_params
    monkeypatch.setattr(loop_params, 'schedules_from_params',
                        lambda p: calls.append(1) or real(p))
    loop.set_params({'max_volts': 11.0, 'pd_tilt_kp': 70.0})
    assert calls == []
    gains = loop.params['lqr_tilt_kp']
    loop.set_params({'lqr_tilt_kp': [g * 1.01 for g in gains]})
    assert calls == [1]
    assert loop.controller.schedule.gains[0].tilt_kp == pytest.approx(gains[0] * 1.01)
    loop.set_params({'lqr_tilt_kp': gains, 'max_volts': 12.0})


def test_schedules_round_trip_through_the_flat_form(loop):
    schedule, recovery = loop_params.schedules_from_params(loop.params)
    flat = loop_params.schedules_to_params(schedule, recovery.schedule)
    assert set(flat) == set(loop_params.schedule_param_names())
    assert flat == {name: loop.params[name] for name in flat}


def test_param_spec_lists_and_strings():
    spec = ParamSpec('gains', [1.0, 2.0], 'gains', 'V/rad', -5.0, 5.0, min_items=2)
    assert spec.validate((1, 2.5)) == [1.0, 2.5]
    with pytest.raises(ValueError, match=r'item 1 = 9.0 is above the maximum 5'):
        spec.validate([1.0, 9.0])
    with pytest.raises(ValueError, match='fewer than 2 items'):
        spec.validate([1.0])
    with pytest.raises(ValueError, match='not a list of numbers'):
        spec.validate('1, 2')
    names = ParamSpec('axes', ['x', 'y'], 'axes')
    assert names.type_name == 'str_list' and names.validate(('y', 'x')) == ['y', 'x']
    with pytest.raises(ValueError, match='not a list of strings'):
        names.validate([1.0, 2.0])
    with pytest.raises(ValueError, match='listed twice'):
        spec_table([spec, spec])
