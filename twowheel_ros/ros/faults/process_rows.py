"""
Process rows of the fault matrix: controller, driver or sim lost, messages lost, CPU starved.

The first rows run on the stepped graph: a frozen controller is taken out of the
executor (it runs no more callbacks; its node lives on), a killed one is destroyed
without its shutdown hook (as after SIGKILL), a restarted one is a new
`BalanceControllerNode`; message loss drops a seeded fraction of the sensor messages
the controller receives. The other rows run the graph as separate processes in real
time (`process_graph.ProcessGraph`): a node killed (SIGKILL), frozen (SIGSTOP) or
restarted, a relay that loses sensor messages between the sim's process and the
controller's, and one busy process per core competing for the CPU.
"""

import math
import os
import random
import signal
import subprocess
import sys

from twowheel_ros.control.control_loop import CONTROL_PERIOD_S
from twowheel_ros.faults.verdicts import DIAG_ERROR
from twowheel_ros.faults.verdicts import DIAG_WARN
from twowheel_ros.faults.verdicts import judge_ride_through
from twowheel_ros.faults.verdicts import judge_safe_stop
from twowheel_ros.faults.verdicts import UPRIGHT_TILT_RAD
from twowheel_ros.ros.balance_controller_node import BalanceControllerNode
from twowheel_ros.ros.faults.process_graph import FAST_DIAG
from twowheel_ros.ros.faults.process_graph import GRAPH_NICENESS
from twowheel_ros.ros.faults.process_graph import ProcessGraph
from twowheel_ros.ros.faults.process_graph import STARTUP_TIMEOUT_S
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
        mismatches = graph.controller.pairing.mismatches
    passed, observed = judge_ride_through(trace, 0.0)
    observed += f'; {dropped[0]} messages dropped, {mismatches} incomplete samples'
    return result('processes', f'DDS loses {fraction:.0%} of joint_states and imu/data '
                  'at the controller', 'rides through upright; the loss counted on diagnostics',
                  passed, observed, trace.detect_s(0.0), trace.safe_stop_s(0.0))


_EMULATED = {node: dict(FAST_DIAG, transport='emulator')
             for node in ('md25_driver', 'sca3000_imu', 'linear_actuator')}
# Steady seconds of the graph after a fault, and after a restarted node reports.
WATCH_S = 1.5
# The controller's stale-data trip (supervisor sensor_timeout 0.1 s) plus a few periods.
DRIVER_LOSS_DETECT_S = 0.2


def _reported(probe, node, since_s):
    """Wait for a diagnostics status of `node` from `since_s` on (a restarted node is up)."""
    return probe.spin_until(lambda: probe.statuses(f'{node}:', since_s), STARTUP_TIMEOUT_S)


def _first_trip(probe, since_s):
    """Return (t_s, reason) of the first ERROR of the control loop or error log from since_s."""
    events = [e for e in probe.statuses('control loop', since_s) if e.level >= DIAG_ERROR]
    events += [e for e in probe.logs if e.t_s >= since_s and e.level >= 40
               and e.source == 'balance_controller']
    first = min(events, key=lambda e: e.t_s, default=None)
    return (None, '') if first is None else (first.t_s, first.text)


def _board_volts(probe, since_s):
    """Return [(t_s, worst |V|)] of the MD25 statuses (real board output) from `since_s`."""
    rows = []
    for e in probe.statuses('md25_driver: MD25', since_s):
        try:
            rows.append((e.t_s, max(abs(float(e.values.get('volts_left', 'nan'))),
                                    abs(float(e.values.get('volts_right', 'nan'))))))
        except ValueError:
            continue
    return rows


def _zero_from(rows):
    """Return the first time from which every (t, |V|) row is 0 V, else None."""
    t_zero = None
    for t_s, volts in rows:
        if volts > 0.0 or math.isnan(volts):
            t_zero = None
        elif t_zero is None:
            t_zero = t_s
    return t_zero


def driver_killed_and_restarted():
    """SIGKILL md25_driver in the robot graph (emulated parts), then start it again."""
    fault = ('md25_driver killed (SIGKILL) and restarted: robot graph on the emulators, '
             'separate processes, real time')
    expected = (f'the controller trips on the stale encoders within {DRIVER_LOSS_DETECT_S:g} s '
                'and latches at 0 V (reason on diagnostics and in the log); the restarted '
                'driver comes up at 0 V and stays there (while the driver is dead only the '
                "MD25's own 2 s timeout stops a real board)")
    with ProcessGraph('robot', dict(_EMULATED, balance_controller=FAST_DIAG)) as graph:
        failure = graph.balancing()
        if failure:
            return result('processes', fault, expected, False, failure, None, None)
        probe = graph.probe
        onset = probe.now_s()
        graph.kill('md25_driver')
        graph.spin_for(WATCH_S)
        restart = probe.now_s()
        graph.restart('md25_driver')
        up = _reported(probe, 'md25_driver', restart)
        graph.spin_for(WATCH_S)
        end = probe.now_s()
    t_trip, reason = _first_trip(probe, onset)
    cmds = [(t, max(abs(left), abs(right))) for t, left, right in probe.wheel_cmds
            if t >= onset]
    t_zero = _zero_from(cmds)
    board = _board_volts(probe, restart)
    latched = bool(probe.states) and probe.states[-1][1].get('tripped', 0.0) > 0.5
    detect = None if t_trip is None else t_trip - onset
    worst_board = max((v for _, v in board), default=math.nan)
    passed = (up and detect is not None and detect <= DRIVER_LOSS_DETECT_S and latched
              and t_zero is not None and t_zero <= t_trip + 0.05 and board
              and worst_board == 0.0)
    observed = (f'trip after {"none" if detect is None else f"{detect:.3f} s"} ({reason}); '
                f'controller commands 0 V from {_since(t_zero, onset)} to the end '
                f'({len(cmds)} commands), {"latched" if latched else "NOT latched"} at '
                f'{end - onset:.1f} s; restarted driver '
                f'{"reported" if up else "did not report"}: {len(board)} reports, worst '
                f'board output {worst_board:.2f} V')
    return result('processes', fault, expected, passed, observed, detect,
                  None if t_zero is None else max(0.0, t_zero - onset))


def _since(t_s, onset_s):
    return 'never' if t_s is None else f'{t_s - onset_s:+.3f} s'


def sim_killed_and_restarted():
    """SIGKILL the sim in the real-time sim graph, then start it again."""
    fault = 'sim killed (SIGKILL) and restarted: sim graph, separate processes, real time'
    expected = ('while the sim is dead the control loop status reports the silence (WARN); '
                'the restarted sim finds the controller latched (reason on diagnostics and in '
                'the log) answering 0 V; its motors stay at 0 V, no jump')
    overrides = {'sim': FAST_DIAG, 'balance_controller': FAST_DIAG}
    with ProcessGraph('sim', overrides) as graph:
        failure = graph.balancing()
        if failure:
            return result('processes', fault, expected, False, failure, None, None)
        probe = graph.probe
        onset = probe.now_s()
        graph.kill('sim')
        graph.spin_for(WATCH_S)
        silent = [e for e in probe.statuses('control loop', onset)
                  if e.level >= DIAG_WARN and 'silent' in e.text]
        restart = probe.now_s()
        graph.restart('sim')
        up = _reported(probe, 'md25_driver', restart)
        # DDS discovery of the new process takes wall time on a loaded machine.
        graph.spin_until(lambda: _first_trip(probe, restart)[0] is not None, STARTUP_TIMEOUT_S)
        graph.spin_for(WATCH_S)
    t_trip, reason = _first_trip(probe, restart)
    board = _board_volts(probe, restart)
    worst_board = max((v for _, v in board), default=math.nan)
    cmds = [max(abs(left), abs(right)) for t, left, right in probe.wheel_cmds if t >= restart]
    while_dead = silent[0].text if silent else 'no silence reported'
    passed = (silent and up and t_trip is not None and board and worst_board == 0.0
              and not any(cmds))
    observed = (f'while the sim was dead the control loop status said: {while_dead!r}; '
                f'after the restart: {"trip: " + reason if t_trip else "no trip"}, '
                f'{len(cmds)} commands (worst {max(cmds, default=0.0):.2f} V), '
                f'{len(board)} board reports, worst board output {worst_board:.2f} V')
    return result('processes', fault, expected, passed, observed,
                  None if t_trip is None else t_trip - restart, None)


# The motor side's command timeout (config/sim.yaml) plus its ramp and one report.
COMMAND_LOSS_STOP_WALL_S = 0.4


def controller_process_lost(frozen):
    """SIGKILL or SIGSTOP balance_controller in the real-time sim graph (SIGCONT after)."""
    how = 'frozen (SIGSTOP, SIGCONT after 1.5 s)' if frozen else 'killed (SIGKILL)'
    fault = f'balance_controller {how}: sim graph, separate processes, real time'
    expected = (f'the motor side stops at 0 V within {COMMAND_LOSS_STOP_WALL_S:g} s (its '
                'command timeout, WARN); ' + (
                    'the woken controller trips on the fallen robot, never drives it'
                    if frozen else 'stays at 0 V'))
    overrides = {'sim': FAST_DIAG, 'balance_controller': FAST_DIAG}
    with ProcessGraph('sim', overrides) as graph:
        failure = graph.balancing()
        if failure:
            return result('processes', fault, expected, False, failure, None, None)
        probe = graph.probe
        onset = probe.now_s()
        if frozen:
            graph.signal('balance_controller', signal.SIGSTOP)
        else:
            graph.kill('balance_controller')
        graph.spin_for(WATCH_S)
        woken = probe.now_s()
        if frozen:
            graph.signal('balance_controller', signal.SIGCONT)
        graph.spin_for(WATCH_S)
    warn = [e for e in probe.statuses('md25_driver: MD25', onset) if e.level >= DIAG_WARN]
    detect = None if not warn else warn[0].t_s - onset
    board = _board_volts(probe, onset)
    stopped = _zero_from([row for row in board if row[0] < woken])
    after = [v for t, v in board if t >= woken]
    cmds = [max(abs(left), abs(right)) for t, left, right in probe.wheel_cmds if t >= woken]
    t_trip, reason = _first_trip(probe, woken) if frozen else (None, '')
    stop_s = None if stopped is None else stopped - onset
    passed = (stop_s is not None and stop_s <= COMMAND_LOSS_STOP_WALL_S
              and max(after, default=0.0) == 0.0
              and (not frozen or t_trip is not None and max(cmds, default=0.0) == 0.0))
    observed = (f'board at 0 V after {"never" if stop_s is None else f"{stop_s:.3f} s"}'
                f'{f" ({warn[0].text})" if warn else ""}; fell: '
                f'{"yes" if probe.on_roller else "no"}')
    if frozen:
        observed += (f'; woken: {"trip: " + reason if t_trip else "no trip"}, {len(cmds)} '
                     f'commands, worst {max(cmds, default=0.0):.2f} V, worst board output '
                     f'{max(after, default=0.0):.2f} V')
    return result('processes', fault, expected, passed, observed, detect, stop_s)


def relay_loss(fraction, duration_s=5.0):
    """Lose `fraction` of joint_states and imu/data on a DDS hop between sim and controller."""
    fault = (f'DDS loses {fraction:.0%} of joint_states and imu/data between the sim and '
             'balance_controller processes (a relay in a third process drops them), real time')
    expected = 'rides through upright; the incomplete samples counted on diagnostics'
    overrides = {'sim': FAST_DIAG, 'balance_controller': FAST_DIAG}
    with ProcessGraph('sim', overrides, relay_loss=0.0) as graph:
        failure = graph.balancing()
        if failure:
            return result('processes', fault, expected, False, failure, None, None)
        probe = graph.probe
        onset = probe.now_s()
        probe.relayed = dict.fromkeys(probe.relayed, 0)
        probe.lost = dict.fromkeys(probe.lost, 0)
        probe.loss = fraction
        graph.spin_for(duration_s)
        states = [f for t, f in probe.states if t >= onset]
    tripped = any(f.get('tripped', 0.0) > 0.5 for f in states)
    worst = probe.worst_tilt_rad(onset)
    diag = probe.statuses('control loop', onset)
    mismatches = diag[-1].values.get('sample_mismatches', '?') if diag else '?'
    fell = probe.on_roller or worst > UPRIGHT_TILT_RAD
    passed = not fell and not tripped and diag
    observed = (f'{"FELL" if fell else "upright"} (worst tilt {math.degrees(worst):.2f} deg), '
                f'{"tripped" if tripped else "not tripped"}, {len(states) / duration_s:.0f} '
                f'controller steps/s; relayed {sum(probe.relayed.values())}, lost '
                f'{sum(probe.lost.values())}; sample_mismatches on diagnostics: {mismatches}')
    return result('processes', fault, expected, passed, observed, None, None)


_BURN = 'import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n'
# Held by the graph under starvation: this share of its nominal control rate.
RATE_SHARE = 0.9
STARVE_S = 5.0


def cpu_starvation(niceness=None, duration_s=STARVE_S):
    """
    Run the sim graph (real time, separate processes) with a busy process per core.

    With `niceness` the graph's processes run at that priority (below 0: above the
    busy processes, as a robot's control processes would be set up).
    """
    cores = os.cpu_count() or 1
    fault = (f'CPU starvation: one busy process per core ({cores}), sim graph in real time, '
             + ('same priority' if niceness is None else f'graph at niceness {niceness}'))
    expected = (f'upright at {RATE_SHARE:.0%} of the control rate or more, or a safe stop '
                "before a fall; the control loop's deadline misses counted on diagnostics")
    overrides = {'sim': FAST_DIAG, 'balance_controller': FAST_DIAG}
    with ProcessGraph('sim', overrides) as graph:
        failure = graph.balancing()
        if failure is None and niceness is not None:
            failure = graph.renice(niceness)
        if failure:
            return result('processes', fault, expected, False, failure, None, None)
        probe = graph.probe
        graph.spin_for(0.5)
        onset = probe.now_s()
        # Each in a session of its own, as separate programs are, not in the probe's.
        burners = [subprocess.Popen([sys.executable, '-c', _BURN.format(s=duration_s)],
                                    start_new_session=True) for _ in range(cores)]
        try:
            graph.spin_for(duration_s)
            load = os.getloadavg()[0]
        finally:
            for proc in burners:
                proc.wait()
        end = probe.now_s()
        graph.spin_for(0.5)
    states = [f for t, f in probe.states if onset <= t <= end]
    rate_hz = len(states) / (end - onset)
    nominal_hz = 1.0 / CONTROL_PERIOD_S
    worst = probe.worst_tilt_rad(onset)
    fell = probe.on_roller or worst > UPRIGHT_TILT_RAD
    tripped = any(f.get('tripped', 0.0) > 0.5 for f in states)
    diag = probe.statuses('control loop', onset)
    before = probe.statuses('control loop', 0.0)
    before = [e for e in before if e.t_s < onset]

    def misses(events):
        return int(float(events[-1].values.get('deadline_misses', 'nan'))) if events else None

    missed = None if misses(diag) is None else misses(diag) - (misses(before) or 0)
    worst_period = max((float(e.values.get('period_max_ms', 'nan')) for e in diag
                        if e.values.get('period_max_ms') not in (None, 'nan')), default=math.nan)
    held = not fell and rate_hz >= RATE_SHARE * nominal_hz
    passed = (held or (tripped and not fell)) and missed is not None
    observed = (f'{cores} busy processes for {duration_s:g} s (load average {load:.1f}, 1 min): '
                f'controller {rate_hz:.0f} steps/s of {nominal_hz:.0f}, '
                f'{"FELL" if fell else "upright"} (worst tilt {math.degrees(worst):.1f} deg), '
                f'{"tripped" if tripped else "not tripped"}; on diagnostics '
                f'{"no deadline count" if missed is None else f"{missed} deadline misses"}, '
                f'longest period {worst_period:.1f} ms')
    return result('processes', fault, expected, passed, observed, None, None)


def process_rows():
    """Return the process rows as (fault, runner) pairs."""
    return (
        ('controller frozen', controller_frozen),
        ('controller killed', controller_killed),
        ('controller restarted', controller_restarted),
        ('DDS loss 10 %', lambda: sensor_loss(0.1)),
        ('DDS loss 30 %', lambda: sensor_loss(0.3)),
        ('balance_controller process killed', lambda: controller_process_lost(False)),
        ('balance_controller process frozen', lambda: controller_process_lost(True)),
        ('md25_driver killed and restarted', driver_killed_and_restarted),
        ('sim killed and restarted', sim_killed_and_restarted),
        ('DDS loss 10 % between processes', lambda: relay_loss(0.1)),
        ('DDS loss 30 % between processes', lambda: relay_loss(0.3)),
        ('CPU starvation', cpu_starvation),
        ('CPU starvation, graph at a higher priority', lambda: cpu_starvation(GRAPH_NICENESS)),
    )
