"""
Disturbance rows of the fault matrix: pushes of rising impulse and model mismatch.

Pushes: a force at the payload's height for `PUSH_HOLD_S` (sim/disturbance),
doubling from `PUSH_START_NS` until the robot falls, then bisected: the row gives the
largest impulse survived and the recovery time (until |tilt| stays below
`RECOVERED_RAD`), and requires that the push that was too large ends in a latched
safe stop, not a runaway. Mismatch: the simulated robot's vehicle file is scaled
(payload mass, every mass and inertia, the motor constants) while the controller
keeps the design's; each row requires balancing through a payload move. The told rows
give the controller the true payload mass (`payload_mass_kg`).
"""

import math
import os
import tempfile

from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import Float64

from twowheel_ros.faults.verdicts import judge_ride_through
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.ros.faults.rig_rows import result
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph
import yaml

PUSH_HOLD_S = 0.1
PUSH_START_NS = 0.004
PUSH_BISECTIONS = 2
RECOVERED_RAD = math.radians(2.0)
ONSET_S = 1.0
AFTER_S = 2.5
# Halvings of the scale interval that a failing payload row bisects: 50 % / 2^4 = 3 %.
MISMATCH_BISECTIONS = 4


def _push(impulse_ns):
    """Push once with `impulse_ns`; return (survived, recovery_s, stopped, trace)."""
    with SteppedGraph(sim_params={'disturbance_hold': PUSH_HOLD_S}) as graph:
        pub = graph.publisher(WrenchStamped, 'sim/disturbance')
        graph.run(ONSET_S)
        onset = graph.t_s
        msg = WrenchStamped()
        msg.wrench.force.x = impulse_ns / PUSH_HOLD_S
        pub.publish(msg)
        graph.run(AFTER_S)
        trace = graph.trace
    survived = trace.upright(onset, bound_rad=math.radians(15.0))
    recovery = None
    if survived:
        last_out = max((s.t_s for s in trace.samples if abs(s.pitch_rad) >= RECOVERED_RAD),
                       default=onset)
        recovery = max(0.0, last_out - onset)
    stop = trace.safe_stop_s(onset)
    return survived, recovery, stop, trace


def push_row():
    """Search the largest impulse survived at payload height; return the row."""
    tried = []
    impulse = PUSH_START_NS
    best = None
    failed = None
    while impulse < 1.0:
        outcome = _push(impulse)
        tried.append((impulse, outcome))
        if not outcome[0]:
            failed = (impulse, outcome)
            break
        best = (impulse, outcome)
        impulse *= 2.0
    if best is not None and failed is not None:
        low, high = best[0], failed[0]
        for _ in range(PUSH_BISECTIONS):
            mid = 0.5 * (low + high)
            outcome = _push(mid)
            tried.append((mid, outcome))
            if outcome[0]:
                low, best = mid, (mid, outcome)
            else:
                high, failed = mid, (mid, outcome)
    summary = ', '.join(f'{i:.4f}{"" if o[0] else " fell"}' for i, o in tried)
    if best is None:
        observed = f'fell at the smallest push; tried (N s): {summary}'
    else:
        observed = (f'largest impulse survived {best[0]:.4f} N s (recovery to |tilt| < '
                    f'{math.degrees(RECOVERED_RAD):g} deg in {best[1][1]:.2f} s); tried (N s): '
                    f'{summary}')
    stop_s = None
    if failed is not None:
        stop_s = failed[1][2]
        observed += (f'; the push of {failed[0]:.4f} N s ended in a latched stop after '
                     f'{stop_s:.2f} s' if stop_s is not None else
                     f'; the push of {failed[0]:.4f} N s did NOT end in a safe stop')
    passed = best is not None and (failed is None or stop_s is not None)
    return result('disturbances', 'pushes of rising impulse at payload height (0.1 s force)',
                  'recovers from the smaller pushes (largest impulse and recovery time '
                  'reported); a push too large ends in a latched safe stop, not a runaway',
                  passed, observed, None, stop_s)


def _scaled_vehicle(directory, scales):
    with open(default_vehicle_params_path(), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    for (section, key), factor in scales.items():
        data[section][key] = float(data[section][key]) * factor
    path = os.path.join(directory, 'vehicle.yaml')
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(data, stream)
    return path


MASS_KEYS = tuple((section, key) for section in ('wheel', 'chassis', 'lower', 'actuator',
                                                 'upper', 'payload')
                  for key in ('mass', 'spin_inertia', 'diametral_inertia', 'pitch_inertia',
                              'axial_inertia'))
MOTOR_KEYS = (('motor', 'torque_constant'), ('motor', 'back_emf_constant'))


PAYLOAD_MASS = ('payload', 'mass')


def _mismatch_run(keys, factor, told=False):
    """Raise the payload 30 mm on a robot whose `keys` are scaled; return the trace."""
    with tempfile.TemporaryDirectory() as directory:
        with open(default_vehicle_params_path(), encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
        scales = {k: factor for k in keys if k[1] in data.get(k[0], {})}
        path = _scaled_vehicle(directory, scales)
        controller = {}
        if told:
            controller['payload_mass_kg'] = float(data['payload']['mass']) * factor
        with SteppedGraph(sim_params={'vehicle_params_file': path},
                          controller_params=controller) as graph:
            pub = graph.publisher(Float64, 'payload/setpoint')
            graph.run(ONSET_S)
            pub.publish(Float64(data=0.03))
            graph.run(4.0)
            return graph.trace


def _balances(keys, factor):
    return judge_ride_through(_mismatch_run(keys, factor), 0.0, need_alarm=False)


def balancing_range(keys, factor, bisections=MISMATCH_BISECTIONS):
    """
    Bisect the scale between the design (1) and `factor`, which fell; return the bounds.

    Returns (the scale farthest from 1 that balanced, the nearest that fell), each run
    the row's own payload move.
    """
    held, fell = 1.0, float(factor)
    for _ in range(int(bisections)):
        mid = 0.5 * (held + fell)
        if _balances(keys, mid)[0]:
            held = mid
        else:
            fell = mid
    return held, fell


def mismatch_row(label, keys, factor, bisect=False):
    """
    Balance through a payload move with the sim's `keys` scaled by `factor`.

    With `bisect`, a row that fell also gives the mismatch that still balances.
    """
    passed, observed = _balances(keys, factor)
    if bisect and not passed:
        held, fell = balancing_range(keys, factor)
        observed += (f'; the mismatch that still balances (bisected on this run): '
                     f'{held - 1.0:+.1%} balanced, {fell - 1.0:+.1%} fell')
    return result('disturbances', f'{label} {factor - 1.0:+.0%} against the design '
                  '(simulated robot only), payload raised 30 mm',
                  'balances through the payload move', passed, observed, None, None)


def told_payload_row(factor):
    """Balance through a payload move with the controller told the true payload mass."""
    trace = _mismatch_run((PAYLOAD_MASS,), factor, told=True)
    passed, observed = judge_ride_through(trace, 0.0, need_alarm=False)
    return result('disturbances', f'payload mass {factor - 1.0:+.0%}, told (payload_mass_kg '
                  'the true mass), payload raised 30 mm',
                  'balances through the payload move on gains and a tilt filter designed '
                  'for the mass it is told', passed, observed, None, None)


def disturbance_rows():
    """Return the disturbance rows as (fault, runner) pairs."""
    rows = [('push', push_row)]
    for factor in (0.5, 1.5):
        rows.append((f'payload {factor}', lambda f=factor: mismatch_row(
            'payload mass', (PAYLOAD_MASS,), f, bisect=True)))
        rows.append((f'payload {factor} told', lambda f=factor: told_payload_row(f)))
    for factor in (0.8, 1.2):
        rows.append((f'masses {factor}', lambda f=factor: mismatch_row(
            'every mass and inertia', MASS_KEYS, f)))
        rows.append((f'motor {factor}', lambda f=factor: mismatch_row(
            'motor torque and back-EMF constants', MOTOR_KEYS, f)))
    return rows
