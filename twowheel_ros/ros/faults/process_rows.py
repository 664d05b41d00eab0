"""
Process rows of the fault matrix: controller lost or restarted, messages lost, CPU starved.

The first rows run on the stepped graph: a frozen controller is taken out of the
executor (it runs no more callbacks; its node lives on), a killed one is destroyed
without its shutdown hook (as after SIGKILL), a restarted one is a new
`BalanceControllerNode`; message loss drops a seeded fraction of the sensor messages
the controller receives. The CPU row runs the same two nodes paced by the sim's own
real-time timer while one busy process per core competes for the CPU.
"""

import math
import os
import random
import subprocess
import sys
import time

from rclpy.parameter import Parameter

from twowheel_ros.faults.verdicts import DIAG_WARN
from twowheel_ros.faults.verdicts import judge_ride_through
from twowheel_ros.faults.verdicts import judge_safe_stop
from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
from twowheel_ros.ros.faults.rig_rows import result
from twowheel_ros.ros.faults.stepped_graph import parameter_overrides
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph

ONSET_S = 1.0
# The MD25 side's command timeout (config/sim.yaml) plus its output ramp to 0 V.
COMMAND_LOSS_STOP_S = 0.35


def _controller_lost(fault, kill):
    with SteppedGraph() as graph:
        graph.run(ONSET_S)
        onset = graph.t_s
        frozen = graph.detach_controller(destroy=kill)
        graph.run(2.0)
        if not kill:
            frozen.destroy_node()
        trace = graph.trace
    # A lost command stream is the motor side's WARN (command timeout), by its contract.
    passed, observed = judge_safe_stop(trace, onset, COMMAND_LOSS_STOP_S, DIAG_WARN)
    return result('processes', fault,
                  f'the motor side stops at 0 V within {COMMAND_LOSS_STOP_S:g} s (its command '
                  'timeout), latched, reported on diagnostics and in the log', passed,
                  observed, trace.detect_s(onset), trace.safe_stop_s(onset))


def controller_frozen():
    """Freeze the controller (no more callbacks) while balancing."""
    return _controller_lost('controller frozen (no callbacks run) while balancing', False)


def controller_killed():
    """Kill the controller (no shutdown hook) while balancing."""
    return _controller_lost('controller killed (no shutdown hook) while balancing', True)


def controller_restarted():
    """Kill the controller, let the robot fall, start a new controller."""
    with SteppedGraph() as graph:
        graph.run(ONSET_S)
        graph.detach_controller(destroy=True)
        graph.run(1.5)
        restart = graph.t_s
        ctrl = BalanceControllerNode(namespace=graph.namespace, parameter_overrides=(
            parameter_overrides(graph.controller_params)))
        graph.attach_controller(ctrl)
        graph.run(1.5)
        trace = graph.trace
        status = ctrl.last_output.status if hasattr(ctrl, 'last_output') else {}
    after = [s for s in trace.samples if s.t_s > restart]
    worst_v = max((abs(v) for s in after for v in s.motor_volts), default=0.0)
    tripped = bool(status.get('tripped'))
    state = f'tripped: {status.get("trip_reason")}' if tripped else 'not tripped'
    observed = (f'after the restart (robot on its roller): worst board output {worst_v:.2f} V, '
                f'controller {state}')
    return result('processes', 'controller restarted after a kill (the robot has fallen)',
                  'the new controller starts safe: 0 V at the motors, no jump',
                  worst_v < 1e-9, observed, None, None)


def sensor_loss(fraction, seed=1):
    """Drop `fraction` of the joint_states and imu/data messages the controller gets."""
    rng = random.Random(seed)
    dropped = [0]

    def drop(_topic):
        lost = rng.random() < fraction
        dropped[0] += lost
        return lost

    with SteppedGraph() as graph:
        graph.drop = drop
        graph.run(ONSET_S + 3.0)
        trace = graph.trace
        mismatches = graph.controller.sample_mismatches
    passed, observed = judge_ride_through(trace, 0.0)
    observed += f'; {dropped[0]} messages dropped, {mismatches} incomplete samples'
    return result('processes', f'DDS loses {fraction:.0%} of joint_states and imu/data '
                  'at the controller', 'rides through upright; the loss counted on diagnostics',
                  passed, observed, trace.detect_s(0.0), trace.safe_stop_s(0.0))


_BURN = 'import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n'
# Held by the graph under starvation: this share of its nominal control rate.
RATE_SHARE = 0.9


def cpu_starvation(duration_s=5.0):
    """Run the real-time graph while one busy process per core competes for the CPU."""
    cores = os.cpu_count() or 1
    with SteppedGraph(controller_params={'diagnostics_period': 0.5}) as graph:
        # The sim paces itself in real time from now on (a change re-anchors its pacing).
        graph.sim.set_parameters([Parameter('real_time_factor', value=1.0)])
        burners = [subprocess.Popen([sys.executable, '-c', _BURN.format(s=duration_s + 0.5)])
                   for _ in range(cores)]
        wall0, sim0, steps0 = time.monotonic(), graph.t_s, graph.controller.steps
        samples = []
        while time.monotonic() - wall0 < duration_s:
            graph.spin(0.01)
            truth = graph.rig.true_state()
            samples.append((truth.t_s, truth.q[2], truth.on_roller))
        wall = time.monotonic() - wall0
        load = os.getloadavg()[0]
        sim_s = graph.t_s - sim0
        steps = graph.controller.steps - steps0
        for proc in burners:
            proc.wait()
        nominal_hz = 1.0 / graph.sim.period_s
        tripped = bool(getattr(graph.controller, 'last_output', None)
                       and graph.controller.last_output.status.get('tripped'))
        idle = all(abs(v) < 1e-9 for v in graph.rig.md25.motor_volts())
        diag_keys = {k for e in graph.trace.diagnostics for k in (e.values or {})}
    fell = any(s[2] for s in samples)
    worst = max((abs(s[1]) for s in samples), default=0.0)
    misses_reported = any('miss' in k or 'deadline' in k for k in diag_keys)
    rate_hz = steps / wall if wall else 0.0
    observed = (f'{cores} busy processes for {duration_s:g} s: sim ran {sim_s / wall:.2f}x real '
                f'time, controller {rate_hz:.0f} Hz, {"FELL" if fell else "upright"} (worst tilt '
                f'{math.degrees(worst):.1f} deg), deadline misses on diagnostics: '
                f'{"yes" if misses_reported else "no such value"}, load average '
                f'{load:.1f} (1 min) at the end')
    held = not fell and rate_hz >= RATE_SHARE * nominal_hz
    stopped = tripped and idle
    return result('processes', 'CPU starvation: one busy process per core, real-time graph',
                  'upright at the control rate or a safe stop; deadline misses counted on '
                  'diagnostics', (held or stopped) and misses_reported, observed, None, None)


def process_rows():
    """Return the process rows as (fault, runner) pairs."""
    return (
        ('controller frozen', controller_frozen),
        ('controller killed', controller_killed),
        ('controller restarted', controller_restarted),
        ('DDS loss 10 %', lambda: sensor_loss(0.1)),
        ('DDS loss 30 %', lambda: sensor_loss(0.3)),
        ('CPU starvation', cpu_starvation),
    )
