"""
The fast subset of the fault matrix (`make faults`): each of its rows must pass.

The rows run the sim graph's real nodes stepped in one process (deterministic, in
simulated time), so they give the same verdicts however loaded the machine is. The
verdict helpers and the fault plan are checked on their own first.
"""

import json
import math

import pytest

from twowheel_ros.faults.catalogue import LIMITS
from twowheel_ros.faults.catalogue import NO_LIMIT_KNOWN
from twowheel_ros.faults.catalogue import RIG_ROWS
from twowheel_ros.faults.injectors import FaultPlan
from twowheel_ros.faults.injectors import Injector
from twowheel_ros.faults.injectors import Timed
from twowheel_ros.faults.report import markdown
from twowheel_ros.faults.report import ROW_KEYS
from twowheel_ros.faults.report import write_report
from twowheel_ros.faults.verdicts import Event
from twowheel_ros.faults.verdicts import judge_ride_through
from twowheel_ros.faults.verdicts import judge_safe_stop
from twowheel_ros.faults.verdicts import Sample
from twowheel_ros.faults.verdicts import Trace


class _Recorder(Injector):

    def __init__(self):
        self.calls = []

    def apply(self, rig):
        self.calls.append('apply')

    def clear(self, rig):
        self.calls.append('clear')


def test_fault_plan_applies_and_clears_on_the_simulated_clock():
    rec = _Recorder()
    plan = FaultPlan([Timed(rec, 1.0, 0.05)])
    for k in range(300):
        plan.update(None, k * 0.005)
        if k * 0.005 < 1.0 - 1e-9:
            assert rec.calls == []
    assert plan.entries[0].applied and plan.entries[0].cleared
    assert rec.calls == ['apply', 'clear']


def _trace(volts, pitch=0.0, on_roller=False):
    trace = Trace()
    for k, v in enumerate(volts):
        trace.samples.append(Sample(k * 0.1, pitch, on_roller, (v, v)))
    return trace


def test_safe_stop_counts_only_a_stop_that_lasts_to_the_end():
    assert _trace([3, 0, 0, 2, 0, 0, 0]).safe_stop_s(0.0) == pytest.approx(0.4)
    assert _trace([3, 0, 0, 2]).safe_stop_s(0.0) is None


def test_stop_needs_the_reason_on_diagnostics_and_in_the_log():
    trace = _trace([3, 3, 0, 0, 0])
    passed, observed = judge_safe_stop(trace, 0.0, 0.5)
    assert not passed and 'no ERROR status' in observed
    trace.diagnostics.append(Event(0.2, 2, 'md25_driver: MD25', 'safe stop: bus'))
    assert not judge_safe_stop(trace, 0.0, 0.5)[0]
    trace.logs.append(Event(0.2, 40, 'sim', 'MD25 fault: bus'))
    assert judge_safe_stop(trace, 0.0, 0.5)[0]
    assert not judge_safe_stop(trace, 0.0, 0.1)[0]


def test_ride_through_needs_upright_and_a_report_and_counter_rises_count():
    trace = _trace([1.0] * 5)
    assert not judge_ride_through(trace, 0.0)[0]
    trace.diagnostics.append(Event(0.0, 0, 'md25_driver: MD25', 'running', {'bus_retries': '0'}))
    trace.diagnostics.append(Event(0.3, 0, 'md25_driver: MD25', 'running', {'bus_retries': '2'}))
    assert trace.detect_s(0.1) == pytest.approx(0.2)
    assert judge_ride_through(trace, 0.1)[0]
    fallen = _trace([1.0] * 5, pitch=math.radians(20.0), on_roller=True)
    fallen.logs.append(Event(0.1, 30, 'sim', 'warned'))
    assert not judge_ride_through(fallen, 0.0)[0]


def test_markdown_has_a_row_per_result_and_marks_failures():
    rows = [dict(zip(ROW_KEYS, ('a', 'b', 'c', True, 0.1, None))),
            dict(zip(ROW_KEYS, ('d|e', 'f', 'g', False, None, 0.25)))]
    text = markdown(rows, 'make faults', 'abc123')
    assert '1 of 2 rows pass' in text and 'abc123' in text
    assert '**FAIL**' in text and 'd\\|e' in text and '0.250' in text


def test_a_failing_row_carries_the_note_of_its_limit_and_a_passing_row_none(tmp_path):
    rows = [dict(zip(ROW_KEYS, ('payload mass +50% against the design', 'b', 'c', False,
                                None, None))),
            dict(zip(ROW_KEYS, ('accelerometer dropout 50 ms (MISO reads 0xFF)', 'b', 'c',
                                True, 0.1, None))),
            dict(zip(ROW_KEYS, ('a fault nobody listed', 'b', 'c', False, None, None)))]
    json_path, md_path = write_report(rows, str(tmp_path), 'make faults')
    with open(json_path, encoding='utf-8') as stream:
        written = json.load(stream)
    assert [set(ROW_KEYS) <= set(row) for row in written] == [True] * 3
    assert 'payload mass' in written[0]['note'] and 'roller' in written[0]['note']
    assert written[1]['note'] == ''
    assert written[2]['note'] == NO_LIMIT_KNOWN
    with open(md_path, encoding='utf-8') as stream:
        text = stream.read()
    assert written[0]['note'] in text and NO_LIMIT_KNOWN in text
    assert 'accelerometer dropout 50 ms' not in text.split('## Why')[1]


def test_every_rig_limit_names_a_row_of_the_catalogue():
    faults = [row.fault.lower() for row in RIG_ROWS]
    rig_words = [word for word, _ in LIMITS if word.startswith(('accelerometer', 'data ',
                                                                'spikes', 'saturated',
                                                                'encoder', 'NACK', 'motor'))]
    assert rig_words
    for word in rig_words:
        assert any(word.lower() in fault for fault in faults), word


def _fast_rows():
    from twowheel_ros.ros.fault_matrix import all_rows
    return all_rows(fast=True)


@pytest.mark.parametrize('name', [name for name, _ in _fast_rows()])
def test_fast_fault_matrix_row_passes(name, ros_domain_id):
    from twowheel_ros.ros import fault_matrix
    import rclpy
    runner = dict(_fast_rows())[name]
    fault_matrix.init_ros(domain_id=ros_domain_id)
    try:
        row = runner()
    finally:
        rclpy.try_shutdown()
    assert set(ROW_KEYS) <= set(row)
    assert row['passed'], row['observed']


def test_stepped_graph_advances_one_period_per_step_and_repeats_bit_for_bit(ros_domain_id):
    from twowheel_ros.ros import fault_matrix
    from twowheel_ros.ros.faults.stepped_graph import SteppedGraph
    import rclpy
    fault_matrix.init_ros(domain_id=ros_domain_id)
    runs = []
    try:
        for _ in range(2):
            with SteppedGraph() as graph:
                t0 = graph.t_s
                graph.run(0.5)
                assert graph.t_s == pytest.approx(t0 + 0.5, abs=1e-9)
                assert graph.unanswered == 0 and graph.lost == 0
                runs.append([(s.t_s, s.pitch_rad, s.motor_volts) for s in graph.trace.samples])
    finally:
        rclpy.try_shutdown()
    assert len(runs[0]) == 100
    assert runs[0] == runs[1]
