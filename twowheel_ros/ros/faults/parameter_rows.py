"""
Parameter rows of the fault matrix: every run-time tunable set to invalid values.

On the balancing stepped graph, each tunable that may change at run time (the
controller's `BalanceLoop` tunables and node parameters, the sim's device-part
parameters) is set, one at a time, to values no valid configuration holds: not a
number, infinite, the wrong type, beyond its range (or absurd where it has none), a
list of the wrong length. Required: every set is refused with a reason, the value in
force is unchanged, and the robot keeps balancing.
"""

import math

from rclpy.exceptions import InvalidParameterTypeException
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter

from twowheel_ros.ros.balance_controller_node import NODE_PARAMS
from twowheel_ros.ros.faults.rig_rows import result
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph
from twowheel_ros.ros.sim_node import SIM_PARAMS


def invalid_values(value, low=None, high=None):
    """Return values a parameter whose valid value is `value` must refuse."""
    if isinstance(value, bool):
        return ['yes', 2.5]
    if isinstance(value, str):
        return [3.0, 'no_such_choice']
    if isinstance(value, (list, tuple)):
        return [[1.0], [math.nan] * len(value), 'x']
    out = [math.nan, math.inf, 'x']
    if isinstance(value, int):
        out = [1.5, 'x']
    if low is not None:
        out.append(type(value)(low - 1))
    if high is not None:
        out.append(type(value)(high * 10 + 1))
    if low is None and high is None:
        out.append(1e6 if value < 0 else -1e6)
    return out


def _as_plain(value):
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
        return value
    return [float(v) for v in value]


def _same(a, b):
    a, b = _as_plain(a), _as_plain(b)
    return a == b or (isinstance(a, float) and isinstance(b, float)
                      and math.isnan(a) and math.isnan(b))


def _try_set(node, name, value):
    """Set one parameter; return (refused, reason)."""
    try:
        results = node.set_parameters([Parameter(name, value=value)])
    except (InvalidParameterTypeException, InvalidParameterValueException, TypeError,
            ValueError) as exc:
        return True, str(exc)
    res = results[0]
    return (not res.successful), res.reason


def _tunables(graph, node_name):
    """Return [(node, name, valid value, low, high)] of the run-time tunables."""
    if node_name == 'balance_controller':
        node = graph.controller
        out = [(node, name, value, None, None) for name, value in node.loop.params.items()]
        out += [(node, s.name, s.default, s.low, s.high) for s in NODE_PARAMS
                if not s.read_only and s.name != 'vehicle_params_file']
        return out
    node = graph.sim
    return [(node, s.name, s.default, s.low, s.high) for s in SIM_PARAMS
            if not s.read_only and not s.name.startswith('fault_')
            and s.name != 'vehicle_params_file']


def run_parameter_row(node_name):
    """Set every run-time tunable of `node_name` to invalid values; return the row."""
    accepted = []
    changed = []
    tried = 0
    reasons = 0
    with SteppedGraph() as graph:
        graph.run(0.5)
        onset = graph.t_s
        for node, name, _default, low, high in _tunables(graph, node_name):
            before = node.get_parameter(name).value
            for bad in invalid_values(before, low, high):
                tried += 1
                refused, reason = _try_set(node, name, bad)
                if not refused:
                    accepted.append(f'{name}={bad!r}')
                elif reason:
                    reasons += 1
                if not _same(node.get_parameter(name).value, before):
                    changed.append(name)
                graph.step()
        graph.run(0.3)
        trace = graph.trace
    upright = trace.upright(onset)
    observed = (f'{tried} invalid sets: {tried - len(accepted)} refused ({reasons} with a '
                f'reason), {len(set(changed))} values changed; '
                f'{"upright" if upright else "FELL"}')
    if accepted:
        observed += f'; accepted: {", ".join(accepted[:8])}{" ..." if len(accepted) > 8 else ""}'
    passed = not accepted and not changed and reasons == tried and upright
    return result('parameters', f'every run-time tunable of {node_name} set to invalid '
                  'values (NaN, inf, wrong type, beyond range, wrong length)',
                  'refused with the reason, the old value kept, the robot keeps balancing',
                  passed, observed, None, None)
