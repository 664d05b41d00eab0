"""Tests of reference files (CSV and YAML): loading, interpolation, refusals."""

import numpy as np
import pytest

from twowheel_ros.scenarios.reference_file import load_reference_file
from twowheel_ros.scenarios.reference_file import parse_reference_csv
from twowheel_ros.scenarios.reference_file import parse_reference_yaml
from twowheel_ros.scenarios.reference_file import ReferenceFileError
from twowheel_ros.scenarios.reference_file import write_reference_csv

GOOD_CSV = """# a ramp and a hold
time_s,left_wheel_joint,right_wheel_joint
0.0,0.0,0.0

1.0,0.2,-0.2
3.0,0.2,-0.2
"""

GOOD_YAML = """joint_names: [right_wheel_joint, left_wheel_joint, payload_joint]
points:
  - time_from_start: 0.0
    positions: [0.0, 0.0, 0.0]
    velocities: [0.0, 0.0, 0.0]
  - time_from_start: 2.0
    positions: [-0.4, 0.4, 0.01]
    velocities: [-0.2, 0.2, 0.0]
"""


def test_csv_loads_and_interpolates():
    data = parse_reference_csv(GOOD_CSV, 'ref.csv')
    np.testing.assert_allclose(data.times_s, [0.0, 1.0, 3.0])
    assert data.velocities_rad_s is None and data.payload_m is None
    ref = data.wheel_reference()
    s = ref.sample(0.5)
    assert s.left_rad == pytest.approx(0.1) and s.right_rad == pytest.approx(-0.1)
    assert s.left_rate_rad_s == pytest.approx(0.2)
    assert ref.sample(10.0).left_rad == pytest.approx(0.2)
    assert ref.end_time_s == 3.0


def test_yaml_reorders_joints_and_keeps_velocities_and_payload():
    data = parse_reference_yaml(GOOD_YAML, 'ref.yaml')
    np.testing.assert_allclose(data.positions_rad[1], [0.4, -0.4])
    np.testing.assert_allclose(data.velocities_rad_s[1], [0.2, -0.2])
    np.testing.assert_allclose(data.payload_m, [0.0, 0.01])
    assert data.payload_setpoint().value(1.0)[0] == pytest.approx(0.005)
    assert data.wheel_reference().sample(1.0).left_rate_rad_s == pytest.approx(0.1)


def test_files_on_disk_dispatch_by_extension_and_round_trip(tmp_path):
    path = tmp_path / 'r.csv'
    times = np.array([0.0, 0.5, 1.25])
    pos = np.array([[0.0, 0.0], [0.1, -0.1], [0.3, -0.3]])
    vel = np.array([[0.0, 0.0], [0.4, -0.4], [0.0, 0.0]])
    write_reference_csv(path, times, pos, vel)
    data = load_reference_file(path)
    np.testing.assert_array_equal(data.times_s, times)
    np.testing.assert_array_equal(data.positions_rad, pos)
    np.testing.assert_array_equal(data.velocities_rad_s, vel)
    ypath = tmp_path / 'r.yml'
    ypath.write_text(GOOD_YAML)
    assert load_reference_file(ypath).positions_rad.shape == (2, 2)
    with pytest.raises(ReferenceFileError, match='extension'):
        load_reference_file(tmp_path / 'r.txt')
    with pytest.raises(ReferenceFileError, match='cannot read'):
        load_reference_file(tmp_path / 'missing.csv')


@pytest.mark.parametrize('text, line, reason', [
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0,0\n1,0.1,-0.1\n1,0.2,-0.2\n', 4,
     'increase strictly'),
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0,0\n2,0.1,-0.1\n1,0.2,-0.2\n', 4,
     'increase strictly'),
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0,0\n1,nan,0\n', 3, 'finite'),
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0,0\n1,inf,0\n', 3, 'finite'),
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0,zero\n', 2, 'not a number'),
    ('time_s,left_wheel_joint,right_wheel_joint\n0,0\n', 2, '2 values'),
    ('time_s,left_wheel_joint,right_wheel_joint\n-1,0,0\n', 2, 'negative'),
    ('time_s,left_wheel_joint,middle_wheel_joint\n0,0,0\n', 1, 'unknown column'),
    ('# c\ntime_s,left_wheel_joint\n0,0\n', 2, "missing column 'right_wheel_joint'"),
    ('time_s,left_wheel_joint,left_wheel_joint,right_wheel_joint\n', 1, 'twice'),
    ('time_s,left_wheel_joint,right_wheel_joint,left_wheel_joint_velocity\n0,0,0,0\n', 1,
     'or neither'),
])
def test_bad_csv_is_refused_with_line_and_reason(text, line, reason):
    with pytest.raises(ReferenceFileError, match=reason) as info:
        parse_reference_csv(text, 'bad.csv')
    assert info.value.line == line
    assert str(info.value).startswith(f'bad.csv:{line}: ')


def test_csv_without_points_or_header_is_refused():
    with pytest.raises(ReferenceFileError, match='no points'):
        parse_reference_csv('time_s,left_wheel_joint,right_wheel_joint\n', 'e.csv')
    with pytest.raises(ReferenceFileError, match='no header'):
        parse_reference_csv('# only a comment\n\n', 'e.csv')


_HEAD = 'joint_names: [left_wheel_joint, right_wheel_joint]\npoints:\n'


@pytest.mark.parametrize('text, line, reason', [
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0, 0]\n'
     '  - time_from_start: 0.0\n    positions: [1, 1]\n', 5, 'increase strictly'),
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0, .nan]\n', 4, 'finite'),
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0]\n', 4, '1 values'),
    (_HEAD + '  - time_from_start: zero\n    positions: [0, 0]\n', 3, 'must be a number'),
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0, true]\n', 4, 'must be a number'),
    (_HEAD + '  - time_from_start: 0.0\n', 3, "missing 'positions'"),
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0, 0]\n    effort: [0, 0]\n', 5,
     'unknown key'),
    (_HEAD + '  - time_from_start: 0.0\n    positions: [0, 0]\n    velocities: [0, 0]\n'
     '  - time_from_start: 1.0\n    positions: [0, 0]\n', 6, 'every point or on none'),
    ('joint_names: [left_wheel_joint, rear_wheel_joint]\npoints: []\n', 1, 'unknown joint'),
    ('joint_names: [left_wheel_joint]\npoints: []\n', 1, "lacks 'right_wheel_joint'"),
    ('joint_names: [left_wheel_joint, left_wheel_joint, right_wheel_joint]\npoints: []\n', 1,
     'twice'),
    ('joint_names: [left_wheel_joint, right_wheel_joint]\njoint_names: []\npoints: []\n', 2,
     'appears twice'),
    ('joint_names: [left_wheel_joint, right_wheel_joint]\n', 1, "missing key 'points'"),
    ('joint_names: [left_wheel_joint, right_wheel_joint]\npoints: [\n', None, 'not valid YAML'),
])
def test_bad_yaml_is_refused_with_line_and_reason(text, line, reason):
    with pytest.raises(ReferenceFileError, match=reason) as info:
        parse_reference_yaml(text, 'bad.yaml')
    if line is not None:
        assert info.value.line == line
        assert str(info.value).startswith(f'bad.yaml:{line}: ')


def test_yaml_without_points_or_not_a_mapping_is_refused():
    with pytest.raises(ReferenceFileError, match='no points'):
        parse_reference_yaml(_HEAD.replace('points:\n', 'points: []\n'), 'e.yaml')
    with pytest.raises(ReferenceFileError, match='mapping'):
        parse_reference_yaml('- 1\n- 2\n', 'e.yaml')
    assert issubclass(ReferenceFileError, ValueError)
