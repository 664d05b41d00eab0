"""
The declarative description of the twowheel_ros node graph, for robot and sim.

One source of truth for what runs: `twowheel_bringup` (`twowheel_ros.ros.bringup`) and
`launch/robot.launch.py` / `launch/sim.launch.py` both read the tables here, so the
processes started by either are the same executables, node names, parameter files
and remaps. Nothing here imports rclpy or launch.

Variants (the TurtleBot3 sim swap: same topics, different backend processes):

- `robot`: `md25_driver`, `sca3000_imu`, `linear_actuator`, `balance_controller`,
  `wheel_trajectory`, with `config/robot.yaml`;
- `sim`: `sim` (in place of the three hardware nodes, on exactly their topics),
  `balance_controller`, `wheel_trajectory`, with `config/sim.yaml`.

Options that change parameters of single nodes (lockstep, scenario) are also
described here, as `-p name:=value` overrides, so that bringup and launch agree.
"""

import dataclasses
import os

PACKAGE = 'twowheel_ros'

VARIANTS = ('robot', 'sim')


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """
    One process of the graph.

    `executable` is the installed executable (`ros2 run twowheel_ros <executable>`),
    `module` the Python module whose `main()` it runs, `name` the ROS node name,
    `remaps` (from, to) topic remaps applied on top of the namespace, `role` a short
    description for logs and docs, `optional` true for nodes that bringup can
    leave out (`--no-trajectory`), and `node_class` the Node class in `module` (what
    `twowheel_bringup --composed` builds in its own process).
    """

    executable: str
    module: str
    name: str
    role: str
    remaps: tuple = ()
    optional: bool = False
    node_class: str = ''


_HARDWARE_NODES = (
    NodeSpec('md25_driver', 'twowheel_ros.ros.md25_driver_node', 'md25_driver',
             'MD25 motor driver: encoders out, motor volts in',
             node_class='Md25DriverNode'),
    NodeSpec('sca3000_imu', 'twowheel_ros.ros.sca3000_imu_node', 'sca3000_imu',
             'SCA3000 accelerometer: raw acceleration and tilt estimate',
             node_class='Sca3000ImuNode'),
    NodeSpec('linear_actuator', 'twowheel_ros.ros.linear_actuator_node', 'linear_actuator',
             'stepper screw actuator: payload target in, payload position out',
             node_class='LinearActuatorNode'),
)

_SIM_NODES = (
    NodeSpec('sim', 'twowheel_ros.ros.sim_node', 'sim',
             'simulator on the topics of the three hardware nodes', node_class='SimNode'),
)

_COMMON_NODES = (
    NodeSpec('balance_controller', 'twowheel_ros.ros.balance_controller_node',
             'balance_controller', 'balance, steer and payload control',
             node_class='BalanceControllerNode'),
    NodeSpec('wheel_trajectory', 'twowheel_ros.ros.wheel_trajectory_node',
             'wheel_trajectory', 'scenario and reference-file publisher', optional=True,
             node_class='WheelTrajectoryNode'),
)

_NODES = {
    'robot': _HARDWARE_NODES + _COMMON_NODES,
    'sim': _SIM_NODES + _COMMON_NODES,
}

# The default parameter file of each variant, relative to the config directory.
_PARAMS_FILES = {
    'robot': 'robot.yaml',
    'sim': 'sim.yaml',
}

# Which nodes take which bringup/launch option, and under which parameter name. In
# lockstep the sim waits for each command and the controller computes on each sample.
LOCKSTEP_NODES = ('sim', 'balance_controller')
LOCKSTEP_PARAM = 'lockstep'
SCENARIO_NODE = 'wheel_trajectory'
SCENARIO_PARAM = 'scenario'
REFERENCE_FILE_PARAM = 'reference_file'
REFERENCE_FILE_EXTENSIONS = ('.csv', '.yaml', '.yml')


def _check_variant(variant):
    if variant not in VARIANTS:
        raise ValueError(f'graph variant {variant!r} unknown: expected one of {VARIANTS}')


def nodes(variant, trajectory=True):
    """Return the NodeSpecs of a variant, in start order (backends first)."""
    _check_variant(variant)
    return [spec for spec in _NODES[variant] if trajectory or not spec.optional]


def config_dir():
    """Return the config directory: the installed share/ one first, then the repo's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        from ament_index_python.packages import PackageNotFoundError
    except ImportError:
        get_package_share_directory = None
    if get_package_share_directory is not None:
        try:
            candidate = os.path.join(get_package_share_directory(PACKAGE), 'config')
            if os.path.isdir(candidate):
                return candidate
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            # Not installed through ament (pip route or a source checkout).
            pass
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.join(os.path.dirname(os.path.dirname(here)), 'config')


def default_params_file(variant):
    """Return the path of the default parameter file of a variant."""
    _check_variant(variant)
    return os.path.join(config_dir(), _PARAMS_FILES[variant])


def normalise_namespace(namespace):
    """
    Return `namespace` as an absolute ROS namespace ('' for none).

    Raises ValueError for names ROS would refuse (empty parts, characters other
    than letters, digits, '_' and '/', a part starting with a digit).
    """
    if namespace is None or namespace in ('', '/'):
        return ''
    parts = namespace.strip('/').split('/')
    for part in parts:
        if not part:
            raise ValueError(f'namespace {namespace!r}: empty part (double slash)')
        if part[0].isdigit():
            raise ValueError(f'namespace {namespace!r}: part {part!r} starts with a digit')
        if not all(c.isalnum() or c == '_' for c in part) or not part.isascii():
            raise ValueError(
                f'namespace {namespace!r}: part {part!r} may only hold letters, digits, _')
    return '/' + '/'.join(parts)


def _format_value(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if value == '':
        # rcl refuses `name:=` with nothing after it; '' is YAML's empty string.
        return "''"
    return str(value)


def overrides(spec, lockstep=None, scenario=None):
    """Return the parameter overrides of one node implied by lockstep and scenario."""
    result = {}
    if lockstep is not None and spec.name in LOCKSTEP_NODES:
        result[LOCKSTEP_PARAM] = bool(lockstep)
    if scenario is not None and spec.name == SCENARIO_NODE:
        name = str(scenario)
        if os.path.splitext(name)[1].lower() in REFERENCE_FILE_EXTENSIONS:
            # A reference file instead of a scenario name (absolute: the node's cwd
            # may differ).
            result[REFERENCE_FILE_PARAM] = os.path.abspath(name)
        else:
            result[SCENARIO_PARAM] = name
    return result


def remaps(spec, namespace=''):
    """
    Return the (from, to) remaps of `spec` in `namespace`.

    rclpy's time source subscribes to the absolute `/clock`, while the sim publishes
    a relative `clock`: in a namespace every node gets `/clock:=<ns>/clock` so that
    two simulated robots keep their own time (doc/architecture.md, ROS graph rules).
    """
    ns = normalise_namespace(namespace)
    result = list(spec.remaps)
    if ns:
        result.append(('/clock', f'{ns}/clock'))
    return result


def ros_args(spec, params_files, namespace='', lockstep=None, scenario=None):
    """Return the `--ros-args ...` list that starts `spec` as part of the graph."""
    args = ['--ros-args', '-r', f'__node:={spec.name}']
    ns = normalise_namespace(namespace)
    if ns:
        args += ['-r', f'__ns:={ns}']
    for path in params_files:
        args += ['--params-file', path]
    for name, value in overrides(spec, lockstep, scenario).items():
        args += ['-p', f'{name}:={_format_value(value)}']
    for src, dst in remaps(spec, namespace):
        args += ['-r', f'{src}:={dst}']
    return args


def launch_entries(variant, params_files=None, namespace='', lockstep=None, scenario=None,
                   trajectory=True):
    """
    Return one dict of launch_ros `Node(...)` keyword arguments per node.

    The launch files turn each dict into `launch_ros.actions.Node(**entry)`; the
    values are the same as those `ros_args` puts on a command line.
    """
    files = list(params_files) if params_files else [default_params_file(variant)]
    entries = []
    for spec in nodes(variant, trajectory=trajectory):
        parameters = list(files)
        extra = overrides(spec, lockstep, scenario)
        if extra:
            parameters.append(extra)
        entries.append({
            'package': PACKAGE,
            'executable': spec.executable,
            'name': spec.name,
            'namespace': normalise_namespace(namespace),
            'parameters': parameters,
            'remappings': remaps(spec, namespace),
            'output': 'screen',
        })
    return entries
