"""Check package.xml with catkin_pkg and that it names every import the code makes."""

import ast
import os
import re
import sys

from catkin_pkg.package import parse_package
import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Installed code whose third-party imports must be declared as exec_depend: the Python
# package and the launch files (tools/, bench/ and test/ are not installed).
SCANNED_DIRS = ('twowheel_ros', 'launch')

# Import name -> rosdep key. mcap and mcap_ros2 have no Debian package in the ROS
# archive: the keys below follow rosdep's '-pip' convention for PyPI-only packages (the
# README says how to install them when a rosdep database lacks them).
ROSDEP_KEYS = {
    'ament_index_python': 'ament_index_python',
    'builtin_interfaces': 'builtin_interfaces',
    'diagnostic_msgs': 'diagnostic_msgs',
    'geometry_msgs': 'geometry_msgs',
    'hypothesis': 'python3-hypothesis',
    'launch': 'launch',
    'launch_ros': 'launch_ros',
    'matplotlib': 'python3-matplotlib',
    'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'nav_msgs': 'nav_msgs',
    'numpy': 'python3-numpy',
    'rcl_interfaces': 'rcl_interfaces',
    'rclpy': 'rclpy',
    'rosgraph_msgs': 'rosgraph_msgs',
    'scipy': 'python3-scipy',
    'sensor_msgs': 'sensor_msgs',
    'serial': 'python3-serial',
    'smbus2': 'python3-smbus2',
    'spidev': 'python3-spidev',
    'std_msgs': 'std_msgs',
    'std_srvs': 'std_srvs',
    'trajectory_msgs': 'trajectory_msgs',
    'yaml': 'python3-yaml',
}


@pytest.fixture(scope='module')
def package():
    """Return package.xml parsed by catkin_pkg (the parser colcon and rosdep use)."""
    return parse_package(os.path.join(REPO_ROOT, 'package.xml'))


def third_party_imports(source, filename):
    """Return the top-level names of the non-stdlib, non-twowheel_ros modules imported."""
    names = set()
    for node in ast.walk(ast.parse(source, filename=filename)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.split('.')[0])
    return {n for n in names if n not in sys.stdlib_module_names and n != 'twowheel_ros'}


def scanned_sources():
    """Yield (path, source) of every installed Python file."""
    for top in SCANNED_DIRS:
        for dirpath, dirnames, filenames in os.walk(os.path.join(REPO_ROOT, top)):
            dirnames[:] = [d for d in dirnames if not d.startswith(('.', '_'))]
            for name in sorted(filenames):
                if name.endswith('.py'):
                    path = os.path.join(dirpath, name)
                    with open(path, encoding='utf-8') as f:
                        yield path, f.read()


def required_keys():
    """Return {rosdep key: [files importing it]}; fail on an import with no known key."""
    keys = {}
    for path, source in scanned_sources():
        for name in third_party_imports(source, path):
            rel = os.path.relpath(path, REPO_ROOT)
            assert name in ROSDEP_KEYS, (
                f'{rel} imports {name!r}, which has no rosdep key in ROSDEP_KEYS of '
                'test/test_package_xml.py: add the key there and to package.xml')
            keys.setdefault(ROSDEP_KEYS[name], []).append(rel)
    return keys


def test_package_xml_is_valid_format_3(package):
    package.validate()  # raises InvalidPackage on any schema or content problem
    assert package.package_format == 3
    assert package.name == 'twowheel_ros'
    assert package.licenses == ['Apache-2.0']
    assert package.get_build_type() == 'ament_python'
    assert package.maintainers
    for maintainer in package.maintainers:
        assert re.fullmatch(r'[\w.+-]+@[\w-]+(\.[\w-]+)+', maintainer.email), maintainer.email


def test_setup_py_agrees_with_package_xml(package):
    with open(os.path.join(REPO_ROOT, 'setup.py'), encoding='utf-8') as f:
        tree = ast.parse(f.read())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'id', None) == 'setup']
    assert len(calls) == 1
    keywords = {k.arg: k.value for k in calls[0].keywords}
    assert ast.literal_eval(keywords['version']) == package.version
    assert ast.literal_eval(keywords['license']) == package.licenses[0]
    assert ast.literal_eval(keywords['maintainer_email']) == package.maintainers[0].email


def test_every_third_party_import_is_an_exec_depend(package):
    declared = {d.name for d in package.exec_depends}
    missing = {k: files for k, files in required_keys().items() if k not in declared}
    assert not missing, f'imports without an <exec_depend> in package.xml: {missing}'


def test_required_ros_interfaces_are_declared(package):
    # The graph contract (doc/interfaces.md) uses these message and service packages.
    declared = {d.name for d in package.exec_depends}
    for key in ('rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
                'trajectory_msgs', 'diagnostic_msgs', 'std_srvs', 'rosgraph_msgs',
                'python3-numpy', 'python3-serial', 'python3-smbus2', 'python3-spidev'):
        assert key in declared, key
    tests = {d.name for d in package.test_depends}
    assert {'ament_flake8', 'ament_pep257', 'python3-pytest'} <= tests


def test_import_scan_sees_through_aliases_and_from_imports():
    source = (
        'import os\nimport numpy as np\nfrom serial.tools import list_ports\n'
        'import twowheel_ros.model.vehicle\nfrom . import sibling\n'
        'def f():\n    import spidev\n')
    assert third_party_imports(source, 'x.py') == {'numpy', 'serial', 'spidev'}
