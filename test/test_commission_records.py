"""The calibration record, the proposed vehicle file, --sim-set and the command line."""

import math

import pytest

from twowheel_ros.commission import cli
from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.calibration import calibration_from_dict
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.commission.calibration import write_calibration
from twowheel_ros.commission.records import Findings
from twowheel_ros.commission.records import rewrite_vehicle_text
from twowheel_ros.commission.records import write_all
from twowheel_ros.commission.sim_settings import parse_sim_settings
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.sim.wiring import Wiring
import yaml

PRIOR = default_vehicle_params()


def test_calibration_round_trip(tmp_path):
    cal = Calibration(left_channel=2, invert_encoder_right=True, axis_map=('-x', '-y', 'z'),
                      offset_mps2=(0.1, -0.2, 0.3), scale=(1.02, 1.0, 0.97),
                      mounting_pitch_rad=0.01, tilt_trim_rad=-0.02)
    path = tmp_path / 'calibration.yaml'
    write_calibration(cal, path, header='test')
    assert load_calibration(path) == cal
    assert load_calibration('') == Calibration()


@pytest.mark.parametrize('data, message', [
    ({'md25': {'left_chanel': 2}}, 'unknown key md25.left_chanel'),
    ({'imu': {'axis_map': ['x', 'x', 'z']}}, 'each sensor axis once'),
    ({'md25': {'left_channel': 3}}, 'left_channel must be 1 or 2'),
    ({'balance': {'tilt_trim_rad': 2.0}}, 'within 45 deg'),
    ({'imu': {'scale': [1.0, 0.0, 1.0]}}, 'scale must be three numbers within 0.5..2'),
    ({'gains': {}}, "unknown section 'gains'"),
])
def test_calibration_refuses_bad_files(data, message):
    with pytest.raises(ValueError, match=message):
        calibration_from_dict(data, 'f.yaml')


def test_calibration_maps_wheels_and_corrects_the_accelerometer():
    cal = Calibration(left_channel=2, invert_motor_left=True, invert_encoder_right=True,
                      offset_mps2=(0.2, 0.0, -0.1), scale=(1.03, 1.0, 0.98),
                      mounting_pitch_rad=0.05)
    assert cal.channel_volts(1.0, 2.0) == (2.0, -1.0)
    assert cal.wheel_counts(10, 20) == (20, -10)
    g = 9.81
    sensor = (-1.03 * g * math.sin(0.05) + 0.2, 0.0, 0.98 * g * math.cos(0.05) - 0.1)
    fx, fy, fz = cal.correct_accel(sensor)
    assert abs(fx) < 1e-12 and abs(fz - g) < 1e-12


def test_proposed_vehicle_keeps_comments_and_loads(tmp_path):
    with open(default_vehicle_params_path(), encoding='utf-8') as stream:
        text = stream.read()
    changes = {'motor_resistance': 8.25, 'imu_offset_x': 0.125}
    new = rewrite_vehicle_text(text, PRIOR, changes, 'measured')
    assert 'resistance: 8.25  # measured (was 7.1). Ra, ohm.' in new
    assert text.count('ASSUMED') == new.count('ASSUMED')
    path = tmp_path / 'v.yaml'
    path.write_text(new)
    loaded = load_vehicle_params(path)
    assert loaded.motor_resistance == 8.25 and loaded.imu_offset_x == 0.125
    assert loaded.replace(motor_resistance=7.1, imu_offset_x=0.0, source='x') == \
        PRIOR.replace(source='x')


def test_never_overwrites_the_vehicle_file_in_use_without_consent(tmp_path):
    prior_path = tmp_path / 'vehicle.yaml'
    with open(default_vehicle_params_path(), encoding='utf-8') as stream:
        prior_path.write_text(stream.read())
    before = prior_path.read_text()
    findings = Findings(load_vehicle_params(prior_path),
                        vehicle_changes={'motor_resistance': 8.0})
    paths = write_all(findings, tmp_path, str(prior_path), confirm_overwrite=lambda p: False)
    assert prior_path.read_text() == before
    assert paths['vehicle'].endswith('vehicle.proposed.yaml')
    params = yaml.safe_load(open(paths['params'], encoding='utf-8'))
    assert params['/**/md25_driver']['ros__parameters']['calibration_file'] == \
        paths['calibration']
    paths = write_all(findings, tmp_path, str(prior_path), confirm_overwrite=lambda p: True)
    assert load_vehicle_params(prior_path).motor_resistance == 8.0


def test_sim_settings():
    params, wiring, rig = parse_sim_settings(
        ['motor.resistance=9', 'wiring.swap_channels=true', 'wiring.accel_axes=-x,-y,z',
         'rig.md25_address=0x5A'], PRIOR)
    assert params.motor_resistance == 9.0
    assert wiring == Wiring(swap_channels=True, accel_axes=('-x', '-y', 'z'))
    assert rig == {'md25_address': 0x5A}
    for bad, message in (('motor.resistnce=9', 'unknown key motor.resistnce'),
                         ('wiring.swap=1', 'unknown wiring field'),
                         ('rig.colour=1', 'unknown rig setting'),
                         ('motor.resistance', 'KEY=VALUE')):
        with pytest.raises(ValueError, match=message):
            parse_sim_settings([bad], PRIOR)


def test_cli_usage_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['check', '--sim-set', 'motor.resistance=9'])
    assert exc.value.code == 2
    assert cli.main(['check', '--sim', '--vehicle', str(tmp_path / 'none.yaml'),
                     '--out', str(tmp_path)]) == 2
    assert 'cannot read vehicle file' in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(['imu', '--sim', '--imu-poses', 'lying_front,upside'])
    assert exc.value.code == 2
    assert "unknown pose 'upside'" in capsys.readouterr().err


def test_cli_imu_with_extra_poses_writes_the_scales(tmp_path):
    status = cli.main(['imu', '--sim', '--yes', '--out', str(tmp_path),
                       '--imu-poses', 'lying_front,lying_back,inverted',
                       '--sim-set', 'imu.scale_z=0.97', '--sim-set', 'imu.offset_z=0.2'])
    assert status == 0
    calibration = load_calibration(tmp_path / 'calibration.yaml')
    assert abs(calibration.scale[2] - 0.97) < 0.002
    assert abs(calibration.offset_mps2[2] - 0.2) < 0.02
    proposed = load_vehicle_params(tmp_path / 'vehicle.yaml')
    assert abs(proposed.imu_scale_z - 0.97) < 0.002
    assert 'scales (reading per g)' in (tmp_path / 'report.md').read_text()


def test_cli_failed_step_is_reported(tmp_path):
    status = cli.main(['check', '--sim', '--yes', '--out', str(tmp_path),
                       '--sim-set', 'rig.battery_v=9.6'])
    assert status == 1
    report = (tmp_path / 'report.md').read_text()
    assert '## check (FAILED)' in report and 'battery 9.6 V is low' in report


def test_cli_interactive_prompts(tmp_path):
    asked = []

    def read(prompt):
        asked.append(prompt)
        return ''

    assert cli.main(['check', '--sim', '--out', str(tmp_path)], read=read) == 0
    assert any('Press Enter' in prompt for prompt in asked)
