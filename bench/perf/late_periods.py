"""
Why a control period was late: the loop traces and the core's samples, read together.

`bench_one_core.py` runs the graph with `TWOWHEEL_LOOP_TRACE` (every wake-up of each
process's executor thread, `twowheel_ros/ros/infra/loop_trace.py`) while it samples,
from another core, the CPU time of every thread of the graph and the core's steal
time. For each late period of the controller's timer (a period of k nominal periods,
k >= 2 after rounding, misses k - 1 deadlines) `classify` splits the time from when
the step fell due to when it began:

- `busy`: the loop thread was still running the previous wake-up's callbacks;
- `woken late`: the thread was waiting, and its wait returned late;
- `before it`: the callbacks that ran in the same wake-up before the step's.

and names the cause, the first of these that explains at least half the lateness:

- `core taken`: the probe (`core_probe.py`, a do-nothing task one real-time
  priority above the graph on the same core) was late too: the core was gone, to the
  kernel, a higher-priority task or the host (steal time);
- `gc`: a garbage collection ran in the window;
- `page faults`: the loop thread took major page faults in the window;
- `graph thread`: the loop thread was runnable but waited to run, while another
  thread of the graph (a DDS thread, another node's process) ran;
- `other task`: the same, but the graph's other threads did not run: another
  process or the kernel had the core;
- `graph work`: the graph's own callbacks overran (busy or before it) on the CPU;
- `stalled in a callback`: the same, but the callbacks' own CPU time is less than
  half their wall time and the thread was not waiting to run (the core was taken
  from it without a switch);
- `late wake-up`: the thread was waiting and its wait returned late, not runnable
  in between and with the probe on time;
- `unexplained`: nothing above explains half of it.

Each record also carries the core's steal ticks around the window (/proc/stat).
"""

import bisect

CAUSES = ('core taken', 'gc', 'page faults', 'graph thread', 'other task', 'graph work',
          'stalled in a callback', 'late wake-up', 'unexplained')
CONTROLLER_TIMER = 'balance_controller:BalanceControllerNode._on_timer'
# /proc/stat counts steal in clock ticks: a window is widened by one tick each side.
TICK_NS = 10_000_000


def _rows(table):
    fields = table['fields']
    return [dict(zip(fields, row)) for row in table['rows']]


def missed_in(period_ns, nominal_ns):
    """Return the deadlines a period misses: k - 1 for a period of k nominal ones."""
    return max(0, int(round(period_ns / nominal_ns)) - 1)


def late_steps(trace, nominal_ns, timer_name=CONTROLLER_TIMER):
    """Return [(previous timer row, late timer row, missed)] of the named timer's late periods."""
    if timer_name not in trace['timer_names']:
        return []
    index = trace['timer_names'].index(timer_name)
    steps = [row for row in _rows(trace['timers']) if row['timer'] == index]
    late = []
    for prev, row in zip(steps, steps[1:]):
        missed = missed_in(row['start_ns'] - prev['start_ns'], nominal_ns)
        if missed:
            late.append((prev, row, missed))
    return late


def _overlap_ns(start_ns, end_ns, spans):
    return sum(max(0, min(end_ns, b) - max(start_ns, a)) for a, b in spans)


def _gained(samples, start_ns, end_ns):
    """
    Return ({task: CPU ns gained}, steal ticks) over [start, end] from the sampler's series.

    The last sample at or before `start` and the first at or after `end` bound the
    window; ({}, None) when the series does not cover it.
    """
    if not samples or not samples['rows']:
        return {}, None
    times = samples['t_ns']
    first = bisect.bisect_right(times, start_ns) - 1
    last = bisect.bisect_left(times, end_ns)
    if first < 0 or last >= len(times):
        return {}, None
    _, steal0, cpu0 = samples['rows'][first]
    _, steal1, cpu1 = samples['rows'][last]
    gains = {task: b - a for task, a, b in zip(samples['tasks'], cpu0, cpu1) if b > a}
    return gains, steal1 - steal0


def classify(trace, step_rows, samples, loop_task=None, probe_late=()):
    """
    Return one record per late period of the controller (`late_steps`), with its cause.

    `samples`: the sampler's {'tasks': [task], 't_ns': [time], 'rows': [(time, steal
    ticks, (CPU ns of each task))]} (may be None: then a wait to run is put down to
    `other task`). `loop_task` is the sampler's
    key of the loop thread, left out of the other threads' CPU. `probe_late`: the
    probe's late wake-ups [(due ns, woken ns)].
    """
    wakes = _rows(trace['wakes'])
    timers = _rows(trace['timers'])
    gc_spans = [(row['start_ns'], row['end_ns']) for row in _rows(trace['collections'])]
    names = trace['timer_names']
    records = []
    for prev, row, missed in step_rows:
        due_ns = row['due_ns']
        start_ns = row['start_ns']
        late_ns = start_ns - due_ns
        wake = wakes[row['wake']] if row['wake'] < len(wakes) else None
        if wake is None:
            continue
        busy_ns = max(0, min(wake['wait_ns'], start_ns) - due_ns)
        woken_late_ns = max(0, wake['wake_ns'] - max(due_ns, wake['wait_ns']))
        before_ns = max(0, start_ns - max(wake['wake_ns'], due_ns))
        callbacks = [t for t in timers if t['end_ns'] > due_ns and t['start_ns'] < start_ns]
        longest = max(callbacks, key=lambda t: t['end_ns'] - t['start_ns'], default=None)
        gc_ns = _overlap_ns(due_ns, start_ns, gc_spans)
        # The wake-ups whose counters cover the window: this one and any it waited behind.
        window = [w for w in wakes if w['done_ns'] > due_ns and w['wait_ns'] < start_ns]
        window.append(wake)
        majflt = sum(w['majflt'] for w in window)
        run_delay_ns = wake['run_delay_ns']
        gains, _ = _gained(samples, due_ns, start_ns)
        others_ns = sum(ns for task, ns in gains.items() if task != loop_task)
        loop_cpu_ns = gains.get(loop_task)
        _, wide_steal = _gained(samples, due_ns - TICK_NS, start_ns + TICK_NS)
        probe_ns = _overlap_ns(due_ns, start_ns, probe_late)
        # The callbacks that ran in the window: on the CPU, or not (their own CPU time).
        wall_ns = sum(t['end_ns'] - t['start_ns'] for t in callbacks)
        cpu_ns = sum(t.get('cpu_ns', 0) for t in callbacks)
        if callbacks and 'cpu_ns' in callbacks[0]:
            off_cpu = cpu_ns < wall_ns / 2.0
        else:
            # No CPU per callback: the sampler's, over a wider window (an upper bound).
            off_cpu = loop_cpu_ns is not None and loop_cpu_ns < (busy_ns + before_ns) / 2.0
        half_ns = late_ns / 2.0
        in_callbacks_ns = busy_ns + before_ns
        if probe_ns >= half_ns:
            cause = 'core taken'
        elif gc_ns >= half_ns:
            cause = 'gc'
        elif majflt:
            cause = 'page faults'
        elif run_delay_ns >= half_ns:
            # Runnable, not running: who had the core instead.
            cause = 'graph thread' if others_ns >= half_ns else 'other task'
        elif in_callbacks_ns >= half_ns:
            cause = 'stalled in a callback' if off_cpu else 'graph work'
        elif woken_late_ns >= half_ns:
            cause = 'late wake-up'
        else:
            cause = 'unexplained'
        top = sorted(gains.items(), key=lambda item: -item[1])[:3]
        records.append({
            'missed': missed, 'period_ms': 1e-6 * (start_ns - prev['start_ns']),
            'late_ms': 1e-6 * late_ns, 'busy_ms': 1e-6 * busy_ns,
            'woken_late_ms': 1e-6 * woken_late_ns, 'before_it_ms': 1e-6 * before_ns,
            'gc_ms': 1e-6 * gc_ns, 'run_delay_ms': 1e-6 * run_delay_ns,
            'majflt': majflt, 'minflt': sum(w['minflt'] for w in window),
            'nivcsw': sum(w['nivcsw'] for w in window),
            'longest_callback': None if longest is None else {
                'name': names[longest['timer']],
                'ms': 1e-6 * (longest['end_ns'] - longest['start_ns'])},
            'other_threads_ms': 1e-6 * others_ns,
            'loop_cpu_ms': None if loop_cpu_ns is None else 1e-6 * loop_cpu_ns,
            'probe_late_ms': 1e-6 * probe_ns, 'callbacks_wall_ms': 1e-6 * wall_ns,
            'callbacks_cpu_ms': 1e-6 * cpu_ns, 'nvcsw': sum(w['nvcsw'] for w in window),
            'top_tasks': [{'task': task, 'ms': 1e-6 * ns} for task, ns in top],
            'steal_ticks_near': wide_steal, 'cause': cause,
            'due_ns': due_ns})
    return records


def count_causes(records):
    """Return {cause: missed deadlines} over `records` (every cause, zeros included)."""
    counts = dict.fromkeys(CAUSES, 0)
    for record in records:
        counts[record['cause']] += record['missed']
    return counts


def trace_periods_s(trace, open_ns=0, close_ns=None, timer_name=CONTROLLER_TIMER):
    """Return the named timer's periods (s) between callback starts ending in [open, close]."""
    if timer_name not in trace['timer_names']:
        return []
    index = trace['timer_names'].index(timer_name)
    starts = [row['start_ns'] for row in _rows(trace['timers']) if row['timer'] == index]
    return [1e-9 * (b - a) for a, b in zip(starts, starts[1:])
            if open_ns <= b and (close_ns is None or b <= close_ns)]


def _spread_ms(values_ns):
    ordered = sorted(values_ns)
    if not ordered:
        return None

    def cut(q):
        return 1e-6 * ordered[min(len(ordered) - 1, int(q * len(ordered)))]
    return {'n': len(ordered), 'p50_ms': cut(0.5), 'p99_ms': cut(0.99),
            'max_ms': 1e-6 * ordered[-1]}


def trace_summary(trace, open_ns, close_ns):
    """
    Return what the loop thread did in [open, close] as a whole.

    Each timer callback's wall time, the timers' lateness at their start (from when
    they fell due), the steps of their schedule (one due time to the next), the
    collections by generation and their longest, and the loop thread's page faults
    and context switches.
    """
    names = trace['timer_names']
    timers = [t for t in _rows(trace['timers']) if open_ns <= t['start_ns'] <= close_ns]
    wakes = [w for w in _rows(trace['wakes']) if open_ns <= w['wake_ns'] <= close_ns]
    spans = [g for g in _rows(trace['collections']) if open_ns <= g['start_ns'] <= close_ns]
    callbacks = {}
    lateness = {}
    schedule = {}
    for index, name in enumerate(names):
        mine = [t for t in timers if t['timer'] == index]
        if mine:
            callbacks[name] = _spread_ms([t['end_ns'] - t['start_ns'] for t in mine])
            if 'cpu_ns' in mine[0]:
                callbacks[name]['cpu'] = _spread_ms([t['cpu_ns'] for t in mine])
            lateness[name] = _spread_ms([t['start_ns'] - t['due_ns'] for t in mine])
            # From one due time to the next: a drifting schedule would show here.
            steps = [b['due_ns'] - a['due_ns'] for a, b in zip(mine, mine[1:])]
            if steps:
                schedule[name] = {'min_ms': 1e-6 * min(steps), 'max_ms': 1e-6 * max(steps),
                                  'mean_ms': 1e-6 * sum(steps) / len(steps)}
    collections = {}
    for generation in sorted({g['generation'] for g in spans}):
        collections[str(generation)] = _spread_ms(
            [g['end_ns'] - g['start_ns'] for g in spans if g['generation'] == generation])
    totals = {field: sum(w[field] for w in wakes)
              for field in ('minflt', 'majflt', 'nvcsw', 'nivcsw')}
    return {'callback_wall': callbacks, 'timer_lateness': lateness, 'due_steps': schedule,
            'collections': collections, 'loop_thread': totals, 'wake_ups': len(wakes),
            'gc_threshold': trace['gc_threshold'], 'gc_enabled': trace['gc_enabled']}
