"""
A record of every wake-up of an executor's thread, for the one-core benchmark.

`TWOWHEEL_LOOP_TRACE=<folder>` makes `node_main` give its LeanExecutor a `LoopTrace`
and write it to `<folder>/<name>.trace.json` on exit (bench and diagnosis only; off,
the executor pays one `is None` test per wake-up and per timer).

Per wake-up (CLOCK_MONOTONIC ns, the clock of `time.perf_counter_ns` in every
process): when the wait began and returned and the callbacks ended, and what the
thread's own counters did since the last wake-up: its CPU time and its time spent
runnable but not running (`/proc/thread-self/schedstat`), its minor and major page
faults and its voluntary and involuntary context switches (`getrusage`). Per timer
callback: when it fell due (the timer's own schedule), began and ended, and the
thread's CPU time in it. Per garbage
collection: when it began and ended, and its generation.

The rows live in preallocated integer arrays: recording allocates no object the
collector tracks and grows no buffer, so the trace does not cause what it records.
Once an array is full, later rows are counted, not kept.
"""

import array
import gc
import json
import os
import resource
import threading
import time

TRACE_ENV = 'TWOWHEEL_LOOP_TRACE'
WAKE_FIELDS = ('wait_ns', 'wake_ns', 'done_ns', 'cpu_ns', 'run_delay_ns', 'minflt',
               'majflt', 'nvcsw', 'nivcsw')
TIMER_FIELDS = ('wake', 'timer', 'due_ns', 'start_ns', 'end_ns', 'cpu_ns')
GC_FIELDS = ('start_ns', 'end_ns', 'generation')
# At 200 Hz with a few timers: about 5 minutes of wake-ups.
DEFAULT_CAPACITY = 1 << 16


class _Table:
    """Rows of integers in one preallocated array."""

    def __init__(self, fields, capacity):
        self.fields = fields
        self.width = len(fields)
        self.capacity = capacity
        self.values = array.array('q', bytes(8 * self.width * capacity))
        self.rows = 0
        self.dropped = 0

    def as_dict(self):
        width = self.width
        values = self.values
        return {'fields': list(self.fields), 'dropped': self.dropped,
                'rows': [values[i * width:(i + 1) * width].tolist()
                         for i in range(self.rows)]}


class LoopTrace:
    """The wake-ups, timer callbacks and collections of one executor thread."""

    def __init__(self, capacity=DEFAULT_CAPACITY):
        """Preallocate room for `capacity` wake-ups (and twice as many timer callbacks)."""
        self.wakes = _Table(WAKE_FIELDS, capacity)
        self.timers = _Table(TIMER_FIELDS, 2 * capacity)
        self.collections = _Table(GC_FIELDS, capacity)
        self.timer_names = {}
        self._clock_ns = time.perf_counter_ns
        self._wait_ns = 0
        self._wake_ns = 0
        self._gc_start_ns = 0
        self._schedstat = None
        self._counters = (0, 0, 0, 0, 0, 0)
        self.thread_id = None

    def start(self):
        """Begin on the calling thread (the executor's): open its counters, hook the GC."""
        self.thread_id = threading.get_native_id()
        self._schedstat = os.open('/proc/thread-self/schedstat', os.O_RDONLY)
        self._counters = self._read_counters()
        gc.callbacks.append(self._on_gc)

    def stop(self):
        """Unhook the GC and close the counters."""
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self._schedstat is not None:
            os.close(self._schedstat)
            self._schedstat = None

    def _read_counters(self):
        cpu_ns, delay_ns = os.pread(self._schedstat, 64, 0).split()[:2]
        usage = resource.getrusage(resource.RUSAGE_THREAD)
        return (int(cpu_ns), int(delay_ns), usage.ru_minflt, usage.ru_majflt,
                usage.ru_nvcsw, usage.ru_nivcsw)

    def _on_gc(self, phase, info):
        now_ns = self._clock_ns()
        if phase == 'start':
            self._gc_start_ns = now_ns
            return
        table = self.collections
        if table.rows >= table.capacity:
            table.dropped += 1
            return
        base = table.rows * table.width
        table.values[base] = self._gc_start_ns
        table.values[base + 1] = now_ns
        table.values[base + 2] = info['generation']
        table.rows += 1

    def before_wait(self):
        """Mark the start of a wait."""
        self._wait_ns = self._clock_ns()

    def after_wait(self):
        """Mark the end of a wait."""
        self._wake_ns = self._clock_ns()

    def timer(self, tmr, due_ns, start_ns, end_ns, cpu_ns):
        """Record one timer callback: when it fell due, began and ended, its CPU (ns)."""
        key = id(tmr)
        index = self.timer_names.get(key)
        if index is None:
            index = self.timer_names[key] = (len(self.timer_names), _timer_name(tmr))
        table = self.timers
        if table.rows >= table.capacity:
            table.dropped += 1
            return
        base = table.rows * table.width
        values = table.values
        values[base] = self.wakes.rows
        values[base + 1] = index[0]
        values[base + 2] = due_ns
        values[base + 3] = start_ns
        values[base + 4] = end_ns
        values[base + 5] = cpu_ns
        table.rows += 1

    def done(self):
        """Record the wake-up that ends now (after its callbacks)."""
        done_ns = self._clock_ns()
        counters = self._read_counters()
        last = self._counters
        self._counters = counters
        table = self.wakes
        if table.rows >= table.capacity:
            table.dropped += 1
            return
        base = table.rows * table.width
        values = table.values
        values[base] = self._wait_ns
        values[base + 1] = self._wake_ns
        values[base + 2] = done_ns
        for offset in range(6):
            values[base + 3 + offset] = counters[offset] - last[offset]
        table.rows += 1

    def as_dict(self):
        """Return everything recorded, JSON-ready."""
        names = sorted(self.timer_names.values())
        return {'clock': 'CLOCK_MONOTONIC ns', 'pid': os.getpid(), 'thread': self.thread_id,
                'sched_policy': os.sched_getscheduler(0),
                'sched_priority': os.sched_getparam(0).sched_priority,
                'gc_threshold': list(gc.get_threshold()), 'gc_enabled': gc.isenabled(),
                'timer_names': [name for _, name in names],
                'wakes': self.wakes.as_dict(), 'timers': self.timers.as_dict(),
                'collections': self.collections.as_dict()}

    def write(self, path):
        """Write the trace to `path` as JSON."""
        with open(path, 'w') as out:
            json.dump(self.as_dict(), out)


def _timer_name(tmr):
    callback = tmr.callback
    owner = getattr(callback, '__self__', None)
    node = owner.get_name() if hasattr(owner, 'get_name') else ''
    return f'{node}:{getattr(callback, "__qualname__", repr(callback))}'


def trace_folder():
    """Return the folder named by TWOWHEEL_LOOP_TRACE, or None when tracing is off."""
    return os.environ.get(TRACE_ENV) or None
