"""
Declare a node's parameters from its schema, read them, and validate changes.

Each node lists its parameters as `ParamSpec`s (control/param_schema.py: name,
default, description, unit, range or choices, read-only); the balance controller
adds the loop's own (control/loop_params.py). `declare_params` declares them with
descriptors built here (so `ros2 param describe` shows the range and unit), reads
the values the YAML file or `-p` gave, and checks every value, raising ValueError
naming the parameter, the value and the range. `ParamValidator` is the
on-set-parameters hook: run-time changes are refused with that reason when invalid
or read-only, and handed to the node when valid.

Types are strict (rclpy's rule): a double parameter needs `200.0`, not `200`,
in YAML; rclpy refuses the wrong type with its own message.
"""

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult

from twowheel_ros.control.param_schema import ParamSpec
from twowheel_ros.control.param_schema import spec_table
from twowheel_ros.model.vehicle import default_vehicle_params_path


def descriptor(spec):
    """Return the rcl ParameterDescriptor of a ParamSpec: description, unit, range."""
    desc = ParameterDescriptor(description=spec.help_text(), read_only=spec.read_only,
                               additional_constraints=spec.range_text())
    bounded = spec.low is not None and spec.high is not None
    if spec.type_name == 'float' and bounded:
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    elif spec.type_name == 'int' and bounded:
        desc.integer_range = [
            IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return desc


def ros_value(value):
    """Return a parameter value as plain Python (rclpy gives arrays as array.array)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
        return value
    return list(value)


def vehicle_params_file_spec():
    """Return the spec of `vehicle_params_file` (default: the installed vehicle.yaml)."""
    return ParamSpec(
        'vehicle_params_file', str(default_vehicle_params_path()),
        'path of the vehicle YAML (model.md schema); empty = the installed config/vehicle.yaml',
        read_only=True)


def resolve_vehicle_params_file(path):
    """Return the vehicle YAML path to load: `path`, or the default when it is empty."""
    return path if path else str(default_vehicle_params_path())


def declare_params(node, specs):
    """
    Declare `specs` on `node` and return {name: value}, every value validated.

    Raises ValueError naming the parameter, the value and the range of an invalid value.
    """
    values = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, ros_value(spec.default), descriptor(spec))
        values[spec.name] = spec.validate(ros_value(param.value))
    return values


class ParamValidator:
    """
    The on-set-parameters hook of a node: refuse invalid values with a reason.

    `apply(changes)` (optional) gets every validated change of one request as
    {name: value} before rclpy accepts it and may refuse them all by raising
    ValueError (the reason goes back to the caller, the old values stay).
    `on_change(name, value)` (optional) is called after a change has been accepted
    (rclpy's post-set callback), once per changed parameter of this table.
    Parameters not in the table (such as `use_sim_time`) are left to rclpy.
    """

    def __init__(self, node, specs, on_change=None, apply=None):
        """Install the hooks on `node` for the parameters in `specs`."""
        self._specs = spec_table(specs)
        self._on_change = on_change
        self._apply_changes = apply
        node.add_on_set_parameters_callback(self.validate)
        if on_change is not None:
            node.add_post_set_parameters_callback(self._apply)

    def validate(self, parameters):
        """Return a SetParametersResult: successful, or refused with the reason."""
        changes = {}
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is None:
                continue
            if spec.read_only:
                return SetParametersResult(
                    successful=False,
                    reason=f'parameter {param.name!r} is read-only (set it at start-up)')
            try:
                changes[param.name] = spec.validate(ros_value(param.value))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if changes and self._apply_changes is not None:
            try:
                self._apply_changes(changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is not None:
                self._on_change(param.name, spec.validate(ros_value(param.value)))
