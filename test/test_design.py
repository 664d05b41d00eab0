"""
Tests of the static design calculations (paper section III) and `twowheel_design`.

The expected numbers are worked by hand for the default vehicle in the comments.
"""

import json
import math

import pytest

from twowheel_ros.model import design
from twowheel_ros.model.vehicle import default_vehicle_params


@pytest.fixture(scope='module')
def params():
    return default_vehicle_params()


def test_default_vehicle_by_hand(params):
    r = design.static_design(params, 0.0)
    # theta_o = atan((0.05 - 0.015) / 0.10) - atan(0 / 0.10) = atan(0.35)
    #         = 0.336675 rad = 19.290 deg; sin = 0.35 / sqrt(1.1225) = 0.330350,
    #         cos = 1 / sqrt(1.1225) = 0.943858.
    assert r['stand_up_angle_rad'] == pytest.approx(0.336675, abs=1e-6)
    assert r['stand_up_angle_deg'] == pytest.approx(19.290, abs=1e-3)
    # Body parts at Q = 0 (m, r): chassis 1.2 at 0.03 -> 0.036; lower 0.4 at 0.08 ->
    # 0.032; actuator 0.15 at 0.16 -> 0.024; upper 0.2 at 0.21 -> 0.042; payload 0.5
    # at 0.26 -> 0.130. Sum m r = 0.264 kg m, sum m = 2.45 kg, Lg = 0.107755 m.
    assert r['body_mass_kg'] == pytest.approx(2.45)
    assert r['body_com_height_m'] == pytest.approx(0.264 / 2.45, rel=1e-9)
    # Mv = 2.45 + 2 * 0.14 = 2.73 kg, Mv g = 26.7813 N.
    assert r['vehicle_mass_kg'] == pytest.approx(2.73)
    # Lg sin(theta_o) = 0.107755 * 0.330350 = 0.035597 m.
    # F3 = 0.035597 * 26.7813 / 0.10 = 9.5333 N.
    assert r['roller_reaction_n'] == pytest.approx(9.5333, abs=2e-4)
    # F = 26.7813 / 2 * (1 - 0.35597) = 13.39065 * 0.64403 = 8.6240 N each.
    assert r['main_wheel_reaction_n'] == pytest.approx(8.6240, abs=2e-4)
    # Check: F3 + 2 F = 9.5333 + 17.2480 = 26.7813 = Mv g.
    assert r['roller_reaction_n'] + 2 * r['main_wheel_reaction_n'] == pytest.approx(
        2.73 * 9.81, rel=1e-12)
    # M_C3 = 26.7813 * (0.10 - 0.035597) = 26.7813 * 0.064403 = 1.7248 N m.
    assert r['fall_over_moment_nm'] == pytest.approx(1.7248, abs=2e-4)
    assert not r['tips_over_roller']
    # F_perp = 26.7813 * 0.330350 = 8.8472 N; F_par = 26.7813 * 0.943858 = 25.2778 N.
    assert r['start_force_perpendicular_n'] == pytest.approx(8.8472, abs=2e-4)
    assert r['start_force_parallel_n'] == pytest.approx(25.2778, abs=2e-4)
    # Stand up: 0.264 * 9.81 * 0.330350 = 0.85556 N m for both motors, 0.42778 each.
    assert r['stand_up_torque_nm'] == pytest.approx(0.85556, abs=2e-5)
    assert r['stand_up_torque_per_motor_nm'] == pytest.approx(0.42778, abs=2e-5)
    # EMG30 at 12 V stalled: 0.486 * 12 / 7.1 = 0.82141 N m, less 0.0746 friction =
    # 0.74681 N m; two of them 1.49362 N m, margin 1.49362 / 0.85556 = 1.746.
    assert r['motor_stall_torque_nm'] == pytest.approx(0.82141, abs=1e-5)
    assert r['two_motor_torque_nm'] == pytest.approx(1.49362, abs=1e-5)
    assert r['stand_up_margin'] == pytest.approx(1.746, abs=1e-3)
    assert r['can_stand_up']
    # Rated 0.147 N m each: 0.294 < 0.856, only near stall can they lift it.
    assert not r['stand_up_within_rated']


def test_payload_up_moves_the_com_and_loads_the_roller(params):
    # Q = 48 mm: sum m r = 0.264 + 0.7 * 0.048 = 0.2976, Lg = 0.2976 / 2.45 = 0.121469.
    r = design.static_design(params, 0.048)
    assert r['body_com_height_m'] == pytest.approx(0.2976 / 2.45, rel=1e-9)
    low = design.static_design(params, 0.0)
    assert r['roller_reaction_n'] > low['roller_reaction_n']
    assert r['stand_up_torque_nm'] == pytest.approx(0.2976 * 9.81 * 0.330350, rel=1e-5)


def test_centre_of_mass_beyond_the_roller_tips_over(params):
    # Raise Lg so that Lg sin(theta_o) > D: the main wheels would need to pull down.
    tall = params.replace(payload_mass=5.0, upper_half_length=0.5)
    r = design.static_design(tall, 0.0)
    assert r['tips_over_roller'] and r['main_wheel_reaction_n'] < 0.0


def test_vertical_offset_changes_the_stand_up_angle(params):
    # B = 0.01: theta_o = atan(0.35) - atan(0.1) = 0.336675 - 0.099669 = 0.237006.
    r = design.static_design(params.replace(aux_wheel_vertical_offset=0.01), 0.0)
    assert r['stand_up_angle_rad'] == pytest.approx(0.237006, abs=1e-6)


def test_bad_payload_stroke(params):
    with pytest.raises(ValueError, match='payload_q_m'):
        design.static_design(params, 0.05)
    with pytest.raises(ValueError, match='payload_q_m'):
        design.static_design(params, float('nan'))


def test_command_prints_the_numbers(capsys, tmp_path, params):
    assert design.main([]) == 0
    out = capsys.readouterr().out
    assert 'stand-up angle theta_o' in out and '19.290 deg' in out
    assert '9.5333 N' in out
    assert design.main(['--payload-q', '0.048', '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['payload_q_m'] == 0.048
    assert math.isclose(data['body_com_height_m'], 0.2976 / 2.45)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('wheel: {radius: 0.05}\n')
    assert design.main(['--vehicle', str(bad)]) == 2
    err = capsys.readouterr().err
    assert 'twowheel_design:' in err and 'missing required key' in err
    assert design.main(['--payload-q', '0.2']) == 2
