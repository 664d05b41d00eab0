"""
Run one `RigRow` of the fault matrix on a `SteppedGraph` and judge it.

The graph settles until the row's onset, the row's `FaultPlan` applies and clears its
injectors on the simulated clock, and the trace is judged from the onset
(`twowheel_ros.faults.verdicts`).
"""

from std_msgs.msg import Float64

from twowheel_ros.faults.catalogue import ONSET_S
from twowheel_ros.faults.injectors import FaultPlan
from twowheel_ros.faults.verdicts import judge_ride_through
from twowheel_ros.faults.verdicts import judge_safe_stop
from twowheel_ros.ros.faults.stepped_graph import SteppedGraph


def result(group, fault, expected, passed, observed, detect_s, safe_stop_s):
    """Return one matrix row as the dict written to faults.json."""
    return {'group': group, 'fault': fault, 'expected': expected, 'observed': observed,
            'passed': bool(passed),
            'detect_s': None if detect_s is None else round(float(detect_s), 4),
            'safe_stop_s': None if safe_stop_s is None else round(float(safe_stop_s), 4)}


def run_rig_row(row):
    """Run `row` (a catalogue.RigRow) on a fresh graph; return its result dict."""
    plan = FaultPlan(row.entries)
    with SteppedGraph() as graph:
        if row.payload_setpoint_m is not None:
            pub = graph.publisher(Float64, 'payload/setpoint')
            graph.spin(0.01)
            pub.publish(Float64(data=float(row.payload_setpoint_m)))
        graph.run(ONSET_S)
        graph.run(row.after_s, each_step=lambda t_s: plan.update(graph.rig, t_s))
        trace = graph.trace
    onset = plan.onset_s
    if row.kind == 'stop':
        passed, observed = judge_safe_stop(trace, onset, row.stop_within_s)
    else:
        passed, observed = judge_ride_through(trace, onset)
    return result(row.group, row.fault, row.expected, passed, observed,
                  trace.detect_s(onset), trace.safe_stop_s(onset))
