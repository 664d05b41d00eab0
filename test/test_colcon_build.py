"""colcon-build the package into a temporary workspace and run it the way `ros2 run` does."""

import ast
import configparser
import glob
import importlib
import os
import shutil
import signal
import subprocess
import sys
import zipfile

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'twowheel_ros'

# What an ament_python build reads; copied so the build leaves no trace in the checkout.
SOURCE_ITEMS = ('package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'config',
                'launch')

# Runs in bash after sourcing the workspace, like a user would. It finds the prefix from
# the ament index (what `ros2 run` does), then runs <prefix>/lib/<pkg>/<exe> directly.
RUN_LIKE_ROS2_RUN = r"""
set -eo pipefail
# colcon's setup scripts read unset variables, so -u only after sourcing.
source "$1/setup.bash"
set -u
shift
prefix=$(python3 -c 'import sys
from ament_index_python.packages import get_package_prefix
print(get_package_prefix(sys.argv[1]))' twowheel_ros)
echo "PREFIX $prefix"
python3 -c 'import twowheel_ros, twowheel_ros.model.vehicle as p
print("MODULE", twowheel_ros.__file__)
print("VEHICLE", p.default_vehicle_params_path())'
exe=$1
shift
exec "$prefix/lib/twowheel_ros/$exe" "$@"
"""


# Waits (30 s at most) for one sensor_msgs/JointState on `joint_states`, best effort so
# that any publisher QoS matches, and prints its joint names.
JOINT_STATE_LISTENER = r"""
import sys
import time
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

got = []
rclpy.init()
node = rclpy.create_node('install_smoke_listener')
node.create_subscription(JointState, 'joint_states', got.append, qos_profile_sensor_data)
deadline = time.monotonic() + 30.0
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
print('NAMES', ' '.join(got[0].name) if got else '')
sys.exit(0 if got else 3)
"""


def setup_py_executables():
    """Return the EXECUTABLES table of setup.py (name -> 'module:function')."""
    with open(os.path.join(REPO_ROOT, 'setup.py'), encoding='utf-8') as f:
        tree = ast.parse(f.read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'EXECUTABLES':
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py has no EXECUTABLES table')


def tool_env():
    """Return an environment whose PATH starts with this interpreter's bin/ (the venv)."""
    env = dict(os.environ)
    env['PATH'] = os.pathsep.join([os.path.dirname(sys.executable), env.get('PATH', '')])
    # The editable install of the checkout must not shadow the built package.
    env.pop('PYTHONPATH', None)
    env.pop('AMENT_PREFIX_PATH', None)
    return env


def copy_sources(dest):
    """Copy what a build of the package reads into ``dest`` (a new folder)."""
    dest.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for item in SOURCE_ITEMS:
        path = os.path.join(REPO_ROOT, item)
        if os.path.isdir(path):
            shutil.copytree(path, dest / item, ignore=ignore)
        elif os.path.exists(path):
            shutil.copy2(path, dest / item)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build the package with colcon into a fresh workspace; return its root."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    copy_sources(ws / 'src' / PACKAGE)
    colcon = shutil.which('colcon', path=tool_env()['PATH'])
    assert colcon, 'colcon not found next to the interpreter or on PATH'
    env = tool_env()
    env['COLCON_HOME'] = str(ws / 'colcon_home')  # no user colcon defaults
    result = subprocess.run(
        [colcon, '--log-base', str(ws / 'log'), 'build',
         '--base-paths', str(ws / 'src'), '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install'), '--packages-select', PACKAGE],
        cwd=ws, env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}\n{result.stderr}'
    return ws


def test_ament_index_registers_the_package(workspace):
    marker = (workspace / 'install' / PACKAGE / 'share' / 'ament_index' / 'resource_index'
              / 'packages' / PACKAGE)
    assert marker.is_file()


def test_data_files_are_installed(workspace):
    share = workspace / 'install' / PACKAGE / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    for pattern, folder in (('config/*.yaml', 'config'), ('launch/*.launch.py', 'launch')):
        sources = sorted(glob.glob(os.path.join(REPO_ROOT, pattern)))
        installed = sorted(p.name for p in (share / folder).glob('*')) if sources else []
        assert installed == [os.path.basename(s) for s in sources], folder
    assert (share / 'config' / 'vehicle.yaml').is_file()


def test_every_executable_is_installed_in_lib(workspace):
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    names = setup_py_executables()
    assert 'sim' in names and 'balance_controller' in names
    for name in names:
        exe = lib / name
        assert exe.is_file(), f'{name} missing from {lib}'
        assert os.access(exe, os.X_OK), f'{exe} is not executable'


def test_every_executable_names_an_existing_function():
    # A console script whose module or function is missing installs fine and only fails
    # when run: import every target of the table.
    for name, target in setup_py_executables().items():
        module_name, _, function = target.partition(':')
        module = importlib.import_module(module_name)
        assert callable(getattr(module, function, None)), f'{name}: {target} is not callable'


def test_an_executable_runs_like_ros2_run(workspace):
    # twowheel_bringup resolves the graph's executables next to itself: from the install
    # tree they must all come from <prefix>/lib/twowheel_ros/. --print-commands exits
    # without starting anything; --no-default-params keeps it independent of the
    # parameter files under development.
    install = workspace / 'install'
    result = subprocess.run(
        ['bash', '-c', RUN_LIKE_ROS2_RUN, 'run', str(install), 'twowheel_bringup', '--sim',
         '--no-default-params', '--print-commands'],
        cwd=workspace, env=tool_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f'{result.stdout}\n{result.stderr}'
    lines = dict(line.split(' ', 1) for line in result.stdout.splitlines() if ' ' in line)
    prefix = str(install / PACKAGE)
    assert lines['PREFIX'] == prefix
    assert lines['MODULE'].startswith(prefix + os.sep), 'the checkout shadowed the install'
    assert lines['VEHICLE'] == os.path.join(prefix, 'share', PACKAGE, 'config', 'vehicle.yaml')
    lib = os.path.join(prefix, 'lib', PACKAGE)
    assert f'sim: {lib}/sim ' in result.stdout, result.stdout
    assert f'balance_controller: {lib}/balance_controller ' in result.stdout, result.stdout


def test_pip_route_gives_the_same_console_scripts(tmp_path):
    # `pip install` must install console scripts named exactly like lib/twowheel_ros/:
    # build the wheel (what pip installs) and read its entry points.
    src = tmp_path / 'src'
    copy_sources(src)
    result = subprocess.run(
        [sys.executable, '-m', 'pip', 'wheel', '--no-deps', '--no-build-isolation',
         '--disable-pip-version-check', '--quiet', '-w', str(tmp_path / 'dist'), str(src)],
        cwd=tmp_path, env=tool_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f'{result.stdout}\n{result.stderr}'
    wheels = list((tmp_path / 'dist').glob('twowheel_ros-*.whl'))
    assert len(wheels) == 1, wheels
    with zipfile.ZipFile(wheels[0]) as wheel:
        name = next(n for n in wheel.namelist() if n.endswith('.dist-info/entry_points.txt'))
        entry_points = configparser.ConfigParser(delimiters=('=',))
        entry_points.optionxform = str  # keep the executable names' case
        entry_points.read_string(wheel.read(name).decode())
    scripts = dict(entry_points['console_scripts'])
    assert scripts == setup_py_executables()


def test_an_installed_node_runs_on_dds_and_stops_on_sigint(workspace, ros_env):
    # The md25_driver node from the install, on its in-process MD25 emulator: it must
    # publish joint_states on the test's private domain and exit 0 on Ctrl-C.
    env = dict(tool_env(), **{k: ros_env[k] for k in (
        'ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'PYTHONUNBUFFERED')})
    node = subprocess.Popen(
        ['bash', '-c', RUN_LIKE_ROS2_RUN, 'run', str(workspace / 'install'), 'md25_driver',
         '--ros-args', '-p', 'transport:=emulator'],
        cwd=workspace, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        listener = subprocess.run(
            [sys.executable, '-c', JOINT_STATE_LISTENER], env=env, capture_output=True,
            text=True, timeout=60)
        assert node.poll() is None, 'md25_driver exited early'
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
        try:
            out, err = node.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
            out, err = node.communicate()
    assert listener.returncode == 0, f'no joint_states:\n{listener.stderr}\n{err}'
    assert 'left_wheel_joint' in listener.stdout and 'right_wheel_joint' in listener.stdout
    assert node.returncode == 0, f'md25_driver exit {node.returncode}:\n{out}\n{err}'
