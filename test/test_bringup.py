"""
Tests of the graph description, the bringup command and the launch files.

The process management is tested with small stand-in children (plain Python
processes), so these tests need no DDS: prefixed output, a clean stop on SIGINT
and SIGTERM, SIGKILL after the grace period for a child that ignores SIGINT, exit
status 1 when a child dies on its own, and no orphan when bringup itself is
killed. The real graph under bringup is exercised by test_hil_graph.py.
"""

import ast
import os
import signal
import subprocess
import sys
import time

from builtin_interfaces.msg import Duration
import numpy as np
import pytest
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.ros import bringup
from twowheel_ros.ros import graph
from twowheel_ros.ros.infra.conversions import stamp_from_s
from twowheel_ros.ros.wheel_trajectory_node import reference_points
from twowheel_ros.ros.wheel_trajectory_node import trajectory_from_msg
from twowheel_ros.ros.wheel_trajectory_node import trajectory_msg
from twowheel_ros.scenarios.catalogue import build_scenario

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HARDWARE = {'md25_driver', 'sca3000_imu', 'linear_actuator'}


# --- graph.py ---------------------------------------------------------------------

def test_variants_swap_exactly_the_hardware_nodes():
    robot = [spec.name for spec in graph.nodes('robot')]
    sim = [spec.name for spec in graph.nodes('sim')]
    assert HARDWARE <= set(robot) and 'sim' not in robot
    assert not HARDWARE & set(sim) and 'sim' in sim
    common = {'balance_controller', 'wheel_trajectory'}
    assert set(robot) - HARDWARE == set(sim) - {'sim'} == common
    assert 'wheel_trajectory' not in [s.name for s in graph.nodes('sim', trajectory=False)]
    with pytest.raises(ValueError, match='variant'):
        graph.nodes('gazebo')


def test_graph_executables_are_the_installed_ones():
    tree = ast.parse(open(os.path.join(REPO, 'setup.py')).read())
    table = next(ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and node.targets[0].id == 'EXECUTABLES')
    for variant in graph.VARIANTS:
        for spec in graph.nodes(variant):
            # doc/interfaces.md: the node name is the executable's name
            assert spec.name == spec.executable
            assert table[spec.executable] == f'{spec.module}:main'


def test_default_params_files_are_per_variant():
    assert graph.default_params_file('robot').endswith(os.path.join('config', 'robot.yaml'))
    assert graph.default_params_file('sim').endswith(os.path.join('config', 'sim.yaml'))


@pytest.mark.parametrize('given, expected', [
    ('', ''), ('/', ''), ('robot1', '/robot1'), ('/robot1/', '/robot1'), ('a/b_2', '/a/b_2')])
def test_namespace_normalised(given, expected):
    assert graph.normalise_namespace(given) == expected


@pytest.mark.parametrize('bad, reason', [
    ('a//b', 'empty part'), ('1robot', 'digit'), ('ro-bot', 'letters'), ('r\u00e9', 'letters')])
def test_bad_namespace_refused(bad, reason):
    with pytest.raises(ValueError, match=reason):
        graph.normalise_namespace(bad)


def test_ros_args_carry_name_namespace_files_and_overrides():
    specs = {spec.name: spec for spec in graph.nodes('sim')}
    args = graph.ros_args(specs['sim'], ['/a.yaml', '/b.yaml'], namespace='r1', lockstep=True,
                          scenario='sine')
    assert args[:3] == ['--ros-args', '-r', '__node:=sim']
    assert '__ns:=/r1' in args
    assert args.index('/a.yaml') < args.index('/b.yaml')
    assert args[args.index('-p') + 1] == 'lockstep:=true'
    assert 'scenario:=sine' not in args
    traj = graph.ros_args(specs['wheel_trajectory'], [], lockstep=True, scenario='sine')
    assert 'scenario:=sine' in traj and 'lockstep:=true' not in traj
    assert '__ns:=' not in ' '.join(graph.ros_args(specs['sim'], []))
    # sim time follows the namespace: rclpy subscribes to the absolute /clock
    assert '/clock:=/r1/clock' in args
    assert '/clock:=' not in ' '.join(graph.ros_args(specs['sim'], []))


def test_scenario_option_takes_a_reference_file(tmp_path):
    spec = next(s for s in graph.nodes('sim') if s.name == 'wheel_trajectory')
    ref = tmp_path / 'ref.csv'
    ref.write_text('time_s,left_wheel_joint,right_wheel_joint\n0.0,0.0,0.0\n')
    assert graph.overrides(spec, scenario=str(ref)) == {'reference_file': str(ref)}
    assert graph.overrides(spec, scenario='sine') == {'scenario': 'sine'}
    with pytest.raises(SystemExit):
        bringup.parse_args(['--scenario', str(tmp_path / 'missing.yaml')])


def test_launch_entries_match_the_command_lines():
    entries = graph.launch_entries('sim', params_files=['/p.yaml'], namespace='r2',
                                   lockstep=True, scenario='step')
    by_name = {entry['name']: entry for entry in entries}
    assert list(by_name) == [spec.name for spec in graph.nodes('sim')]
    assert by_name['sim']['parameters'] == ['/p.yaml', {'lockstep': True}]
    assert by_name['wheel_trajectory']['parameters'] == ['/p.yaml', {'scenario': 'step'}]
    assert by_name['balance_controller']['parameters'] == ['/p.yaml', {'lockstep': True}]
    assert all(entry['namespace'] == '/r2' and entry['package'] == 'twowheel_ros'
               for entry in entries)
    assert all(('/clock', '/r2/clock') in entry['remappings'] for entry in entries)
    default = graph.launch_entries('robot')
    assert default[0]['parameters'] == [graph.default_params_file('robot')]


# --- launch files (launch/launch_ros are not installable here: parse only) ---------

@pytest.mark.parametrize('name', ['robot.launch.py', 'sim.launch.py'])
def test_launch_files_parse_and_read_graph(name):
    tree = ast.parse(open(os.path.join(REPO, 'launch', name)).read())
    imports = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert 'twowheel_ros.ros' in imports
    functions = {node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    declared = {node.args[0].value for node in ast.walk(tree)
                if isinstance(node, ast.Call) and getattr(node.func, 'id', '')
                == 'DeclareLaunchArgument'}
    assert {'use_sim', 'namespace', 'params_file', 'lockstep', 'scenario'} <= declared


def test_robot_launch_builds_nodes_from_graph_entries():
    source = open(os.path.join(REPO, 'launch', 'robot.launch.py')).read()
    assert 'graph.launch_entries(' in source and 'Node(**entry)' in source


# --- bringup command line -----------------------------------------------------------

def test_print_commands_for_the_sim_graph(capsys):
    assert bringup.main(['--sim', '--lockstep', '--namespace', 'r1', '--scenario', 'sine',
                         '--no-default-params', '--print-commands']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(':', 1)[0] for line in lines] == ['sim', 'balance_controller',
                                                         'wheel_trajectory']
    assert 'lockstep:=true' in lines[0] and 'lockstep:=true' in lines[1]
    assert '__ns:=/r1' in lines[1]
    assert 'scenario:=sine' in lines[2]


def test_sim_graph_runs_no_scenario_unless_asked(capsys):
    assert bringup.main(['--sim', '--print-commands']) == 0
    names = [line.split(':', 1)[0] for line in capsys.readouterr().out.strip().splitlines()]
    assert names == ['sim', 'balance_controller']
    assert bringup.main(['--sim', '--scenario', 'sweep', '--print-commands']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith('wheel_trajectory:') and 'scenario:=sweep' in lines[-1]
    # An empty scenario runs the node with none, as a value rcl can parse.
    assert bringup.main(['--sim', '--scenario', '', '--print-commands']) == 0
    assert "scenario:=''" in capsys.readouterr().out.strip().splitlines()[-1]


def test_params_files_layer_after_the_default(tmp_path, capsys):
    extra = tmp_path / 'gains.yaml'
    extra.write_text('balance_controller:\n  ros__parameters: {}\n')
    names = [(name, argv) for name, argv in bringup.build_commands(
        'robot', [graph.default_params_file('robot'), str(extra)], trajectory=False)]
    assert [name for name, _ in names] == ['md25_driver', 'sca3000_imu', 'linear_actuator',
                                           'balance_controller']
    argv = names[0][1]
    assert argv.index(graph.default_params_file('robot')) < argv.index(str(extra))


@pytest.mark.parametrize('argv, message', [
    (['--lockstep'], '--lockstep needs --sim'),
    (['--params', '/nonexistent.yaml'], 'no such file'),
    (['--namespace', '9x'], 'digit'),
    (['--grace', '0'], 'grace'),
])
def test_bad_command_lines_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        bringup.parse_args(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_resolve_command_falls_back_to_python_module():
    spec = graph.NodeSpec('no_such_executable_xyz', 'twowheel_ros.ros.graph', 'x', 'test')
    assert bringup.resolve_command(spec) == [sys.executable, '-m', 'twowheel_ros.ros.graph']


# --- process management with stand-in children -------------------------------------

CHILD = r"""
import os, signal, sys, time
name, mode = sys.argv[1], sys.argv[2]
if mode == 'ignore_sigint':
    signal.signal(signal.SIGINT, signal.SIG_IGN)
print(f'hello from {name} pid={os.getpid()}', flush=True)
print(f'to stderr {name}', file=sys.stderr, flush=True)
if mode == 'die':
    time.sleep(0.5)
    sys.exit(3)
try:
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print(f'{name} stopping', flush=True)
"""

RUNNER = r"""
import sys
from twowheel_ros.ros import bringup
child = sys.argv[1]
specs = [s.split(':') for s in sys.argv[2:]]
commands = [(name, [sys.executable, '-c', child, name, mode]) for name, mode in specs]
sys.exit(bringup.run(commands, grace_s=1.0))
"""


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as stream:
            state = stream.read().rsplit(')', 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ('Z', 'X')


def _start_runner(*specs):
    return subprocess.Popen(
        [sys.executable, '-c', RUNNER, CHILD, *specs], stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _read_until(proc, needle_count, needle='to stderr', limit_s=20.0):
    lines = []
    end = time.monotonic() + limit_s
    while time.monotonic() < end and sum(needle in line for line in lines) < needle_count:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
    return lines


def _pids(lines):
    return {line.split('pid=')[1].strip() for line in lines if 'pid=' in line}


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_child_with_prefixed_logs(signum):
    proc = _start_runner('alpha:run', 'beta:run')
    head = _read_until(proc, 2)
    pids = [int(p) for p in _pids(head)]
    assert len(pids) == 2 and all(_alive(pid) for pid in pids)
    proc.send_signal(signum)
    rest, _ = proc.communicate(timeout=20)
    out = ''.join(head) + rest
    assert proc.returncode == 0, out
    assert '[alpha] hello from alpha' in out and '[beta] hello from beta' in out
    assert '[alpha] to stderr alpha' in out
    assert '[alpha] alpha stopping' in out and '[beta] beta stopping' in out
    assert not any(_alive(pid) for pid in pids)


def test_child_ignoring_sigint_is_killed_after_grace():
    proc = _start_runner('stubborn:ignore_sigint', 'polite:run')
    head = _read_until(proc, 2)
    pids = [int(p) for p in _pids(head)]
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0
    assert 'stubborn still running after 1.0 s: SIGKILL' in rest
    assert 'stubborn=-9' in rest
    assert not any(_alive(pid) for pid in pids)


def test_unexpected_child_exit_stops_the_rest_and_fails():
    proc = _start_runner('fragile:die', 'steady:run')
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 1, out
    assert 'fragile exited unexpectedly with status 3' in out
    assert '[steady] steady stopping' in out
    assert not any(_alive(int(pid)) for pid in _pids(out.splitlines()))


def test_no_orphan_when_bringup_is_killed():
    proc = _start_runner('one:run', 'two:run')
    head = _read_until(proc, 2)
    pids = [int(p) for p in _pids(head)]
    assert len(pids) == 2
    proc.kill()
    proc.wait(timeout=10)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and any(_alive(pid) for pid in pids):
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in pids)


def test_process_set_refuses_duplicate_names():
    with pytest.raises(ValueError, match='unique'):
        bringup.ProcessSet([('a', ['true']), ('a', ['true'])])


# --- wheel_trajectory messages ------------------------------------------------------

def test_step_scenario_goes_out_as_knots_and_comes_back_the_same():
    scenario = build_scenario('step', default_vehicle_params())
    times, pos, rates = reference_points(scenario.wheel_reference, 0.02)
    msg = trajectory_msg(graph_stamp(3.5), times, pos, rates)
    start_ns, ref = trajectory_from_msg(msg)
    assert start_ns == 3_500_000_000
    grid = np.arange(0.0, 20.0, 0.005)
    want, _ = scenario.wheel_reference.sample_many(grid)
    got, _ = ref.sample_many(grid)
    np.testing.assert_allclose(got, want, atol=1e-12)
    # the step is a jump at exactly 1 s: right-continuous
    assert ref.sample(0.999).left_rad == 0.0
    assert ref.sample(1.0).left_rad == pytest.approx(np.radians(5.0))
    assert ref.sample(1.0).right_rad == pytest.approx(-np.radians(5.0))


def test_sine_is_sampled_with_rates():
    scenario = build_scenario('sine', default_vehicle_params())
    times, pos, rates = reference_points(scenario.wheel_reference, 0.02)
    assert rates is not None and len(times) == 5001
    _, ref = trajectory_from_msg(trajectory_msg(graph_stamp(0.0), times, pos, rates))
    grid = np.linspace(0.0, 100.0, 777)
    want, _ = scenario.wheel_reference.sample_many(grid)
    got, _ = ref.sample_many(grid)
    np.testing.assert_allclose(got, want, atol=1e-5)


def graph_stamp(t_s):
    """Return a stamp for t_s seconds."""
    return stamp_from_s(t_s)


def _point(t_s, positions, velocities=()):
    point = JointTrajectoryPoint()
    point.positions = list(positions)
    point.velocities = list(velocities)
    point.time_from_start = Duration(sec=int(t_s), nanosec=int(round((t_s % 1) * 1e9)))
    return point


def test_joint_order_is_taken_from_the_names():
    msg = JointTrajectory()
    msg.joint_names = ['right_wheel_joint', 'payload_joint', 'left_wheel_joint']
    msg.points = [_point(0.0, [0.0, 0.0, 0.0]), _point(1.0, [-0.2, 0.01, 0.2])]
    _, ref = trajectory_from_msg(msg)
    assert ref.sample(1.0).left_rad == pytest.approx(0.2)
    assert ref.sample(1.0).right_rad == pytest.approx(-0.2)


@pytest.mark.parametrize('names, points, reason', [
    (['left_wheel_joint'], [_point(0.0, [0.0])], 'right_wheel_joint'),
    (['left_wheel_joint', 'right_wheel_joint'], [], 'no points'),
    (['left_wheel_joint', 'right_wheel_joint'], [_point(0.0, [0.0])], 'positions'),
    (['left_wheel_joint', 'right_wheel_joint'],
     [_point(1.0, [0.0, 0.0]), _point(0.5, [0.0, 0.0])], 'before the previous'),
    (['left_wheel_joint', 'right_wheel_joint'],
     [_point(0.0, [0.0, 0.0], [0.0, 0.0]), _point(1.0, [0.0, 0.0])], 'velocities'),
    (['left_wheel_joint', 'right_wheel_joint'], [_point(0.0, [float('nan'), 0.0])],
     'not finite'),
])
def test_bad_trajectories_are_refused(names, points, reason):
    msg = JointTrajectory()
    msg.joint_names = names
    msg.points = points
    with pytest.raises(ValueError, match=reason):
        trajectory_from_msg(msg)


@pytest.mark.parametrize('variant', graph.VARIANTS)
def test_composed_builds_the_same_nodes_with_their_own_arguments(variant, tmp_path):
    from twowheel_ros.ros import composition
    extra = str(tmp_path / 'extra.yaml')
    factories = composition.node_factories(variant, [extra], namespace='/r1', lockstep=True)
    specs = graph.nodes(variant)
    assert [name for name, _ in factories] == [spec.name for spec in specs]
    for (name, factory), spec in zip(factories, specs):
        cls = factory.func
        assert cls.__module__ == spec.module and cls.__name__ == spec.node_class
        # Each node gets exactly the command line of its separate process, and not
        # the process's own arguments.
        assert factory.keywords['cli_args'] == graph.ros_args(
            spec, [extra], namespace='/r1', lockstep=True)
        assert factory.keywords['use_global_arguments'] is False


def test_print_commands_composed(capsys):
    assert bringup.main(['--sim', '--composed', '--print-commands']) == 0
    out = capsys.readouterr().out
    # Without --scenario no wheel_trajectory: a user's references are the only ones.
    for spec in graph.nodes('sim', trajectory=False):
        assert f'{spec.name} (composed, {spec.module}.{spec.node_class}):' in out
    assert 'wheel_trajectory' not in out
    assert bringup.main(['--sim', '--composed', '--print-commands', '--scenario', 'step']) == 0
    out = capsys.readouterr().out
    for spec in graph.nodes('sim'):
        assert f'{spec.name} (composed, {spec.module}.{spec.node_class}):' in out
