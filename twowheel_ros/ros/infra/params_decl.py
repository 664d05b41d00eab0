"""
Declare a node's parameters from one table, read them, and validate changes.

Each node lists its parameters as `ParamSpec`s (name, default, description, unit,
range or choices, read-only). `declare_params` declares them with descriptors
(so `ros2 param describe` shows the range and unit), reads the values the YAML
file or `-p` gave, and checks every value, raising ValueError naming the
parameter and the reason. `ParamValidator` is the on-set-parameters hook:
run-time changes are refused with the reason when invalid or read-only, and
applied through a callback when valid.

Types are strict (rclpy's rule): a double parameter needs `200.0`, not `200`,
in YAML; rclpy refuses the wrong type with its own message.
"""

import dataclasses
import math

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult

from twowheel_ros.model.vehicle import default_vehicle_params_path


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default (its type is the parameter's), and rules.

    `low`/`high` bound numbers (inclusive), `choices` lists the allowed strings,
    `check` is an optional callable(value) that raises ValueError with a reason,
    `read_only` parameters can only be set at start-up.
    """

    name: str
    default: object
    description: str
    unit: str = ''
    low: float = None
    high: float = None
    choices: tuple = None
    read_only: bool = False
    check: object = None

    def validate(self, value):
        """Return `value` if it obeys this spec, else raise ValueError naming why."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if expected in (list, tuple):
            value = list(value)
        elif not isinstance(value, expected) or (
                expected is not bool and isinstance(value, bool)):
            raise ValueError(
                f'parameter {self.name!r}: expected {expected.__name__}, got '
                f'{type(value).__name__} {value!r}')
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f'parameter {self.name!r}: {value} is not finite')
        if self.low is not None and value < self.low:
            raise ValueError(
                f'parameter {self.name!r}: {value}{self.unit and " " + self.unit} is below '
                f'the minimum {self.low}')
        if self.high is not None and value > self.high:
            raise ValueError(
                f'parameter {self.name!r}: {value}{self.unit and " " + self.unit} is above '
                f'the maximum {self.high}')
        if self.choices is not None and value not in self.choices:
            raise ValueError(
                f'parameter {self.name!r}: {value!r} is not one of {", ".join(self.choices)}')
        if self.check is not None:
            try:
                self.check(value)
            except ValueError as exc:
                raise ValueError(f'parameter {self.name!r}: {exc}') from None
        return value

    def descriptor(self):
        """Return the rcl ParameterDescriptor (description, unit, range, read-only)."""
        text = self.description
        if self.unit:
            text = f'{text} [{self.unit}]'
        if self.choices:
            text = f'{text} (one of: {", ".join(self.choices)})'
        desc = ParameterDescriptor(description=text, read_only=self.read_only)
        if isinstance(self.default, float) and self.low is not None and self.high is not None:
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(self.low), to_value=float(self.high))]
        elif (isinstance(self.default, int) and not isinstance(self.default, bool)
              and self.low is not None and self.high is not None):
            desc.integer_range = [
                IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return desc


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

    Raises ValueError naming the parameter and the reason for an invalid value.
    """
    values = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        values[spec.name] = spec.validate(param.value)
    return values


class ParamValidator:
    """
    The on-set-parameters hook of a node: refuse invalid values with a reason.

    `on_change(name, value)` is called after a valid change has been accepted
    (rclpy's post-set callback), once per changed parameter of this table.
    Parameters not in the table (such as `use_sim_time`) are left to rclpy.
    """

    def __init__(self, node, specs, on_change=None):
        """Install the hooks on `node` for the parameters in `specs`."""
        self._specs = {spec.name: spec for spec in specs}
        self._on_change = on_change
        node.add_on_set_parameters_callback(self.validate)
        node.add_post_set_parameters_callback(self._apply)

    def validate(self, parameters):
        """Return a SetParametersResult: successful, or refused with the reason."""
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is None:
                continue
            if spec.read_only:
                return SetParametersResult(
                    successful=False,
                    reason=f'parameter {param.name!r} is read-only (set it at start-up)')
            try:
                spec.validate(param.value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        if self._on_change is None:
            return
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is not None:
                self._on_change(param.name, spec.validate(param.value))
