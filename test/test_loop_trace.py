"""
The loop trace, the probe and the late-period classification of the one-core bench.

LoopTrace must record wake-ups, timer callbacks (when they fell due, began, ended)
and collections, keep within its preallocated arrays (counting what does not fit),
and LeanExecutor must feed it. `late_periods.classify` must name the cause that
explains a late period: the probe late too, a collection, the thread busy, a wait
to run, a wake-up that came late.
"""

import gc
import importlib.util
import os
import time

from twowheel_ros.ros.infra import loop_trace
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.lean_executor import LeanExecutor
from twowheel_ros.ros.infra.loop_trace import LoopTrace

PERF = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bench', 'perf')


def _bench_module(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(PERF, f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


late_periods = _bench_module('late_periods')
core_probe = _bench_module('core_probe')

MS = 1_000_000


class _FakeTimer:

    def callback(self):
        """Stand in for a node's timer callback."""


def test_trace_records_wakes_timers_and_collections():
    trace = LoopTrace(capacity=4)
    trace.start()
    try:
        fake = _FakeTimer()
        for _ in range(6):
            trace.before_wait()
            trace.after_wait()
            now_ns = time.perf_counter_ns()
            trace.timer(fake, now_ns - MS, now_ns, now_ns + MS, MS)
            trace.done()
        gc.collect(0)
    finally:
        trace.stop()
    out = trace.as_dict()
    assert out['wakes']['fields'][0] == 'wait_ns'
    assert len(out['wakes']['rows']) == 4 and out['wakes']['dropped'] == 2
    assert len(out['timers']['rows']) == 6 and out['timers']['dropped'] == 0
    wait_ns, wake_ns, done_ns = out['wakes']['rows'][0][:3]
    assert wait_ns <= wake_ns <= done_ns
    assert out['timer_names'] == [':_FakeTimer.callback']
    assert any(row[2] == 0 for row in out['collections']['rows'])
    assert trace._on_gc not in gc.callbacks


class _Ticker(GraphNode):

    def __init__(self, context):
        super().__init__('trace_ticker', context=context)
        self.ticks = 0
        self.create_timer(0.005, self._tick)

    def _tick(self):
        self.ticks += 1


def test_lean_executor_feeds_the_trace(ros_context):
    node = _Ticker(ros_context)
    executor = LeanExecutor(context=ros_context)
    executor.add_node(node)
    executor.trace = LoopTrace(capacity=1000)
    executor.trace.start()
    try:
        end = time.monotonic() + 10.0
        while node.ticks < 5 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.trace.stop()
        executor.shutdown()
        node.destroy_node()
    out = executor.trace.as_dict()
    assert node.ticks >= 5
    assert out['timer_names'] == ['trace_ticker:_Ticker._tick']
    rows = [dict(zip(out['timers']['fields'], row)) for row in out['timers']['rows']]
    assert len(rows) == node.ticks
    for row in rows:
        # A timer runs once it has fallen due, and its wake-up is recorded.
        assert row['due_ns'] <= row['start_ns'] <= row['end_ns']
        assert row['wake'] < len(out['wakes']['rows'])


def _trace(wakes, timers, collections=()):
    """Return a trace of the controller's timer from (wait, wake, done) and timer rows."""
    wake_rows = [[w[0], w[1], w[2], 0, w[3] if len(w) > 3 else 0, 0, 0, 0, 0] for w in wakes]
    return {'timer_names': ['md25_driver:Md25DriverNode._tick', late_periods.CONTROLLER_TIMER],
            'wakes': {'fields': list(loop_trace.WAKE_FIELDS), 'rows': wake_rows},
            'timers': {'fields': list(loop_trace.TIMER_FIELDS), 'rows': timers},
            'collections': {'fields': ['start_ns', 'end_ns', 'generation'],
                            'rows': [list(c) for c in collections]}}


def _one_late(busy=False, before=False, run_delay_ns=0, collection=None, probe=(),
              cpu_share=1.0):
    """Return the record of a step due at 10 ms begun at 17 ms (the last at 5 ms)."""
    due, start = 10 * MS, 17 * MS
    # Busy: the wait began only at 16 ms; else the thread waited from 9 ms, and its
    # wait returned at 16 ms (woken late) or at 10 ms, with the driver's callback first.
    wait = 16 * MS if busy else 9 * MS
    wake = 10 * MS if before else 16 * MS
    wakes = [(4 * MS, 5 * MS, 6 * MS), (wait, wake, start + MS, run_delay_ns)]
    timers = [[0, 1, 5 * MS, 5 * MS, 6 * MS, MS]]
    if busy:
        # The previous step's callback ran on until 16 ms.
        timers[0] = [0, 1, 5 * MS, 5 * MS, 16 * MS, round(cpu_share * 11 * MS)]
    if before:
        timers.append([1, 0, 10 * MS, 10 * MS, 16 * MS, round(cpu_share * 6 * MS)])
    timers.append([1, 1, due, start, start + MS // 2, MS // 2])
    trace = _trace(wakes, timers, [collection] if collection else [])
    steps = late_periods.late_steps(trace, 5 * MS)
    assert len(steps) == 1 and steps[0][2] == 1
    return late_periods.classify(trace, steps, None, probe_late=list(probe))[0]


def test_classify_names_the_cause():
    assert _one_late()['cause'] == 'late wake-up'
    assert _one_late(probe=[(10 * MS, 16 * MS)])['cause'] == 'core taken'
    assert _one_late(busy=True)['cause'] == 'graph work'
    assert _one_late(before=True)['cause'] == 'graph work'
    # The same time in callbacks, but mostly off the CPU: the core was taken from them.
    assert _one_late(before=True, cpu_share=0.1)['cause'] == 'stalled in a callback'
    assert _one_late(busy=True, cpu_share=0.1)['cause'] == 'stalled in a callback'
    assert _one_late(run_delay_ns=6 * MS)['cause'] == 'other task'
    record = _one_late(collection=(11 * MS, 16 * MS, 2))
    assert record['cause'] == 'gc' and abs(record['gc_ms'] - 5.0) < 1e-9
    counts = late_periods.count_causes([record, _one_late(busy=True)])
    assert counts['gc'] == 1 and counts['graph work'] == 1 and sum(counts.values()) == 2


def test_on_time_steps_are_not_late():
    trace = _trace([(0, 0, MS), (4 * MS, 5 * MS, 6 * MS)],
                   [[0, 1, 0, 0, MS, MS], [1, 1, 5 * MS, 5 * MS + 300_000, 6 * MS, MS]])
    assert late_periods.late_steps(trace, 5 * MS) == []
    assert late_periods.trace_periods_s(trace) == [0.0053]


def test_probe_keeps_its_schedule_and_reports_only_late_wake_ups():
    late, wakes = core_probe.run(0.1, interval_ns=2 * MS, report_ns=MS // 2)
    # 49 due times fall inside 0.1 s; a long gap skips some, never adds any.
    assert 0 < wakes <= 49
    for due_ns, woken_ns in late:
        assert woken_ns - due_ns > MS // 2
