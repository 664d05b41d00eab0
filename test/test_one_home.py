"""
Each shared fact and formula of the package is defined in one module only.

The names below are the package's single homes: a second module that assigns one of
them (or defines one of the functions) is a copy that can drift from the first.
"""

import ast
import glob
import os

import pytest

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       'twowheel_ros')

# name -> the module (path below twowheel_ros/) that alone may define it.
HOMES = {
    'CONTROL_PERIOD_S': 'control/period.py',
    'FULL_SCALE': 'devices/md25/output.py',
    'RAMP_TICK_S': 'devices/md25/output.py',
    'SPEED_MIN': 'devices/md25/output.py',
    'SPEED_MAX': 'devices/md25/output.py',
    'volts_to_speed': 'devices/md25/output.py',
    'speed_to_volts': 'devices/md25/output.py',
    'quantised_volts': 'devices/md25/output.py',
    'ramp_v_per_s': 'devices/md25/output.py',
    'VARIANTS': 'devices/sca3000/variants.py',
    'COUNT_MIN': 'devices/sca3000/variants.py',
    'COUNT_MAX': 'devices/sca3000/variants.py',
    'wheel_angles_from_encoders': 'model/kinematics.py',
    'wheel_rates': 'model/kinematics.py',
    'encoder_count_rad': 'model/kinematics.py',
    'encoder_counts_per_rad': 'model/kinematics.py',
    'slew': 'control/rate_limit.py',
}
# Names that an older layout defined beside their home; none may come back.
RETIRED = ('COUNTS_PER_G', 'VARIANT_COUNTS_PER_G', 'VARIANT_BANDWIDTH_HZ', 'SCA3000_VARIANTS',
           'IMU_VARIANTS', 'ENCODER_COUNTS_PER_REV', 'ENCODER_COUNT_RAD', 'MD25_FULL_SCALE_UNITS',
           'MD25_RAMP_UNITS_PER_S', 'ACCEL_CODE_LIMIT', 'ACCEL_CODE_MIN', 'ACCEL_CODE_MAX',
           'cmd_vel_to_wheel_rates', 'yaw_rate_rad_s', '_slew')
# Module-level definitions that share a name with a home but hold another fact.
OTHER_MEANING = {('ros/graph.py', 'VARIANTS'), ('ros/device_io/imu_io.py', 'VARIANTS')}


def _definitions():
    """Yield (module path, name) for every module-level assignment and function."""
    for path in sorted(glob.glob(os.path.join(PACKAGE, '**', '*.py'), recursive=True)):
        rel = os.path.relpath(path, PACKAGE).replace(os.sep, '/')
        with open(path, encoding='utf-8') as stream:
            tree = ast.parse(stream.read(), filename=path)
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                yield rel, node.name
            elif isinstance(node, ast.Assign):
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        yield rel, target.id
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                yield rel, node.target.id


DEFINITIONS = list(_definitions())


@pytest.mark.parametrize('name', sorted(HOMES))
def test_defined_only_in_its_home(name):
    where = sorted(rel for rel, defined in DEFINITIONS
                   if defined == name and (rel, name) not in OTHER_MEANING)
    assert where == [HOMES[name]], f'{name} is defined in {where}, home {HOMES[name]}'


def test_retired_copies_stay_gone():
    copies = sorted((rel, name) for rel, name in DEFINITIONS if name in RETIRED)
    assert copies == []
