"""Every core subpackage (all of twowheel_ros but ros/) must import without ROS 2."""

import glob
import json
import os
import subprocess
import sys

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Run in a fresh interpreter: this pytest process may already hold rclpy from other tests.
# For each module, report the ROS modules that importing it added to sys.modules.
PROBE = r"""
import importlib
import json
import sys


def is_ros(name):
    top = name.split('.')[0]
    return (top in ('rclpy', 'rpyutils', 'launch', 'launch_ros')
            or top.startswith(('rcl', 'rmw', 'rosidl'))
            or top.endswith(('_msgs', '_srvs', '_interfaces'))
            or name == 'twowheel_ros.ros' or name.startswith('twowheel_ros.ros.'))


found = {}
for module in sys.argv[1:]:
    before = set(sys.modules)
    importlib.import_module(module)
    added = sorted(n for n in set(sys.modules) - before if is_ros(n))
    if added:
        found[module] = added
print(json.dumps(found))
"""


def core_modules():
    """Return the dotted names of every core module: the package but its ros/ layer."""
    names = []
    package_dir = os.path.join(REPO_ROOT, 'twowheel_ros')
    for path in sorted(glob.glob(os.path.join(package_dir, '**', '*.py'), recursive=True)):
        rel = os.path.relpath(path, REPO_ROOT)[:-len('.py')].split(os.sep)
        if rel[1:2] == ['ros']:
            continue
        if rel[-1] == '__init__':
            rel = rel[:-1]
        names.append('.'.join(rel))
    return names


def ros_modules_pulled_in(modules):
    """Import ``modules`` in a fresh interpreter; return {module: [ROS modules it added]}."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [REPO_ROOT, env.get('PYTHONPATH')]))
    result = subprocess.run(
        [sys.executable, '-c', PROBE, *modules], cwd=REPO_ROOT, env=env,
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f'importing the core failed:\n{result.stderr}'
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_core_modules_exist():
    modules = core_modules()
    for package in ('model', 'sim', 'devices.md25', 'devices.sca3000', 'devices.stepper',
                    'devices.links', 'control', 'scenarios'):
        assert f'twowheel_ros.{package}' in modules
    assert 'twowheel_ros.model.vehicle' in modules
    assert not any(name.startswith('twowheel_ros.ros') for name in modules)


def test_importing_the_core_loads_no_ros():
    offenders = ros_modules_pulled_in(core_modules())
    assert offenders == {}, f'core modules that pull in ROS: {offenders}'


def test_probe_detects_ros_imports():
    # The probe must be able to fail: importing rclpy itself is reported.
    offenders = ros_modules_pulled_in(['json', 'rclpy'])
    assert list(offenders) == ['rclpy']
    assert 'rclpy' in offenders['rclpy']
