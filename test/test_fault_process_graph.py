"""
The process rows' graph harness starts a fault only once its probe hears the graph.

A probe that has not yet been matched by the motor side's diagnostics publisher
would see no stop at all after a fault, and the row would fail for the observer's
sake. These checks drive `ProcessGraph.balancing` with a probe whose messages arrive
one spin at a time: no processes, no DDS, no timing.
"""

import tempfile

from twowheel_ros.faults.verdicts import Event
from twowheel_ros.ros.faults.process_graph import BALANCING_COMMANDS
from twowheel_ros.ros.faults.process_graph import MOTOR_STATUS
from twowheel_ros.ros.faults.process_graph import ProcessGraph
from twowheel_ros.ros.faults.process_graph import ProcessProbe
from twowheel_ros.ros.faults.process_graph import waiting_for


class _Arrivals:
    """An executor whose spin_once delivers the next scripted arrival to the probe."""

    def __init__(self, probe, arrivals):
        self.probe = probe
        self.arrivals = list(arrivals)
        self.spins = 0

    def spin_once(self, timeout_sec=None):
        self.spins += 1
        if self.arrivals:
            self.arrivals.pop(0)(self.probe)


def _probe(arrivals):
    probe = ProcessProbe.__new__(ProcessProbe)
    probe.t0 = 0.0
    probe.wheel_cmds, probe.states, probe.diagnostics, probe.logs = [], [], [], []
    probe.executor = _Arrivals(probe, arrivals)
    return probe


def _graph(probe):
    graph = ProcessGraph.__new__(ProcessGraph)
    graph.probe = probe
    graph.output = tempfile.TemporaryFile('w+')
    return graph


def _commands(probe):
    probe.wheel_cmds += [(0.0, 0.1, 0.1)] * BALANCING_COMMANDS
    probe.states.append((0.0, {'tripped': 0.0}))


def _motor_status(probe):
    probe.diagnostics.append(Event(0.0, 1, MOTOR_STATUS, 'running', {'volts_left': '0.5'}))


def _nothing(probe):
    pass


def test_a_fault_waits_for_the_motor_side_status_after_the_controller_runs():
    # The controller balances first; the motor side's status reaches the probe 3 spins later.
    probe = _probe([_commands, _nothing, _nothing, _motor_status])
    graph = _graph(probe)
    assert graph.balancing() is None
    assert probe.executor.spins == 4
    assert probe.statuses(MOTOR_STATUS)


def test_waiting_for_names_what_the_probe_has_not_heard():
    probe = _probe([])
    assert 'wheel_cmds' in waiting_for(probe)
    _commands(probe)
    assert waiting_for(probe) == f'no {MOTOR_STATUS!r} status'
    _motor_status(probe)
    assert waiting_for(probe) == ''


def test_a_tripped_controller_is_reported_once_the_graph_is_heard():
    probe = _probe([])
    _commands(probe)
    _motor_status(probe)
    probe.states.append((0.0, {'tripped': 1.0}))
    assert _graph(probe).balancing().startswith('the controller was tripped before the fault')
