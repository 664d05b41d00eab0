"""
Service rows of the fault matrix: every service of the graph called in any order.

The requests of the graph's services (doc/interfaces.md) carry nothing that can be
malformed (`std_srvs/Trigger`, `SetBool`), so what a hostile client can do is call
them at the wrong time and in the wrong order. A `hypothesis` strategy (derandomised)
draws sequences of calls with a few control samples between them on the stepped sim
graph, balancing. Required: every call is answered with a message; the device
services (`md25_driver/reset_encoders`, `linear_actuator/home`) leave the robot
balancing; after `estop` or `enable: false` the board puts out 0 V from the next
sample on until `enable: true`, and an enable while the body lies beyond the tilt
limit (on its roller) keeps it at 0 V; the controller answers every sample throughout.
"""

import math

from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import Phase
from hypothesis import settings
from hypothesis import strategies as st
from std_srvs.srv import SetBool
from std_srvs.srv import Trigger

from twowheel_ros.faults.verdicts import UPRIGHT_TILT_RAD
from twowheel_ros.ros.faults.rig_rows import result
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph

SETTLE_S = 0.5
# Samples a call may take to be answered (the stepped graph answers within one).
ANSWER_SAMPLES = 20

CALLS = {
    'reset_encoders': (Trigger, 'md25_driver/reset_encoders', Trigger.Request),
    'home': (Trigger, 'linear_actuator/home', Trigger.Request),
    'estop': (Trigger, 'balance_controller/estop', Trigger.Request),
    'enable': (SetBool, 'balance_controller/enable', lambda: SetBool.Request(data=True)),
    'disable': (SetBool, 'balance_controller/enable', lambda: SetBool.Request(data=False)),
}


def call_sequences(names, max_calls=6):
    """Draw lists of (call name, samples to run after it)."""
    return st.lists(st.tuples(st.sampled_from(names), st.integers(1, 40)), min_size=1,
                    max_size=max_calls)


class _Caller:
    """Calls the graph's services from the probe node, stepping the graph meanwhile."""

    def __init__(self, graph):
        self.graph = graph
        self.clients = {}

    def call(self, name):
        """Call service `name` of CALLS; return (response or None, samples it took)."""
        srv_type, service, request = CALLS[name]
        client = self.clients.get(service)
        if client is None:
            client = self.clients[service] = self.graph.probe.create_client(srv_type, service)
            while not client.service_is_ready():
                self.graph.spin(0.01)
        future = client.call_async(request())
        samples = 0
        while not future.done() and samples < ANSWER_SAMPLES:
            self.graph.step()
            samples += 1
        return (future.result() if future.done() else None), samples


def _commands(graph, samples):
    """Step `samples` samples; return [(controller's (left, right) volts, true Sample)]."""
    rows = []
    for _ in range(samples):
        steps = graph.controller.steps
        graph.step()
        out = graph.controller.last_output
        volts = (out.volts_l, out.volts_r) if graph.controller.steps != steps else None
        rows.append((volts, graph.trace.samples[-1]))
    return rows


def run_service_row(fault, expected, names, examples=10):
    """Run one service row: sequences of calls from `names`; return the result dict."""
    problems = []
    counts = {'calls': 0, 'samples': 0, 'answered': 0, 'sequences': 0}
    with SteppedGraph() as graph:
        caller = _Caller(graph)
        graph.run(SETTLE_S)
        onset = graph.t_s

        def run_sequence(sequence):
            counts['sequences'] += 1
            # Each sequence starts enabled; a body that fell before stays on its roller.
            caller.call('enable')
            latched = False
            for name, samples in sequence:
                response, took = caller.call(name)
                counts['calls'] += 1
                if response is None or not response.message:
                    problems.append(f'{name}: no answer with a message within {took} samples')
                if name in ('estop', 'disable'):
                    latched = True
                elif name == 'enable':
                    latched = False
                # The contract gives a stop one control period: the next sample is free.
                rows = _commands(graph, samples + 1)[1:]
                counts['samples'] += len(rows)
                counts['answered'] += sum(1 for volts, _ in rows if volts is not None)
                _check_after(problems, name, latched, rows)
            if problems:
                raise AssertionError(problems[0])

        try:
            settings(max_examples=examples, derandomize=True, database=None,
                     phases=[Phase.generate], deadline=None,
                     suppress_health_check=list(HealthCheck))(
                given(call_sequences(names))(run_sequence))()
        except AssertionError:
            pass
        worst = graph.trace.worst_tilt_rad(onset)
    passed = not problems and counts['answered'] >= counts['samples']
    observed = (f'{counts["sequences"]} sequences, {counts["calls"]} calls: '
                f'{counts["answered"]} of {counts["samples"]} samples answered, worst tilt '
                f'{math.degrees(worst):.1f} deg; '
                + (f'first problem: {problems[0]}' if problems else 'no problem'))
    return result('bad input', fault, expected, passed, observed, None, None)


def _lying(sample):
    return sample.on_roller or abs(sample.pitch_rad) > UPRIGHT_TILT_RAD


def _check_after(problems, name, latched, rows):
    """Record what the (command, sample) rows after a call show against its contract."""
    driven = [(volts, s) for volts, s in rows if volts is not None and any(volts)]
    if latched and driven:
        problems.append(f'after {name}: {driven[0][0]} V commanded at '
                        f't = {driven[0][1].t_s:.3f} s while latched')
    elif name in ('reset_encoders', 'home') and any(_lying(s) for _, s in rows):
        problems.append(f'after {name}: the robot fell')
    elif name == 'enable' and rows and rows[0][1].on_roller and driven:
        problems.append(f'enable on a body lying on its roller drove the motors: '
                        f'{driven[0][0]} V')


def service_rows():
    """Return the service rows as (fault, runner) pairs."""
    device = ('md25_driver/reset_encoders and linear_actuator/home while balancing, in any '
              'order (hypothesis)')
    control = ('balance_controller/enable and estop in any order, on an upright or fallen '
               'robot (hypothesis)')
    return (
        ('services: reset_encoders, home', lambda: run_service_row(
            device, 'every call answered with a message; the robot keeps balancing; every '
            'sample answered', ('reset_encoders', 'home'))),
        ('services: enable, estop', lambda: run_service_row(
            control, 'every call answered with a message; 0 V from the next sample after '
            'estop or enable false until enable true; enable on a body on its roller stays '
            'at 0 V; every sample answered', ('enable', 'disable', 'estop'))),
    )
