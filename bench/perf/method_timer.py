"""
Wrap a class's method to add up its calls, CPU and wall time (bench diagnosis only).

One piece for the benches that time the parts of a sample: bench_sample_cost.py
(headless), bench_composed.py (the graph in one process) and bench_graph_parts.py,
whose sitecustomize imports it in the graph's own processes. A wrapper costs about
2 us a call.
"""

import time


def new_sums():
    """Return a fresh [calls, thread CPU s, wall s] accumulator."""
    return [0, 0.0, 0.0]


def time_method(cls, name, sums):
    """
    Wrap cls.name so that each call adds to sums ([calls, thread CPU s, wall s]).

    Returns the original attribute: `setattr(cls, name, original)` undoes it.
    """
    original = getattr(cls, name)

    def timed(*args, **kwargs):
        cpu0 = time.thread_time()
        wall0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            sums[0] += 1
            sums[1] += time.thread_time() - cpu0
            sums[2] += time.perf_counter() - wall0

    setattr(cls, name, timed)
    return original
