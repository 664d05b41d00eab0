"""
Real-time scheduling for the thread that spins the nodes (Linux).

`TWOWHEEL_REALTIME=<priority>` (set by `twowheel_bringup --realtime PRIORITY`) makes
`node_main.run_nodes` call `make_realtime(priority)` once the nodes are built, on
the thread that then spins them:

- that thread only runs at SCHED_FIFO `priority`; the threads rclpy and the DDS
  layer started before it (discovery, receive, events) keep their ordinary policy,
  so that they cannot hold the core the loop needs (`chrt -f` on the whole process
  puts them at the loop's priority, where a running one is not preempted by it);
  a thread started after it inherits its policy;
- the process's memory is locked (`mlockall(MCL_CURRENT | MCL_FUTURE)`), so that no
  page of the loop is ever paged out and fetched again inside a control period. Only
  where the lock has no limit (an unlimited `memlock` limit, or root): under a finite
  one, MCL_FUTURE makes every allocation past it fail, a crash in mid-balance.

Either may be refused by the system (no CAP_SYS_NICE or `rtprio` limit; a finite
`memlock` limit): `make_realtime` then returns the reason and the node goes on
without it, with the warning in its log.
"""

import ctypes
import os
import resource

REALTIME_ENV = 'TWOWHEEL_REALTIME'
MIN_PRIORITY = 1
MAX_PRIORITY = 99
_MCL_CURRENT = 1
_MCL_FUTURE = 2


def parse_priority(text):
    """Return the SCHED_FIFO priority in `text` (1..99); ValueError naming the bad value."""
    try:
        priority = int(str(text).strip())
    except ValueError:
        raise ValueError(f'real-time priority {text!r} is not an integer') from None
    if not MIN_PRIORITY <= priority <= MAX_PRIORITY:
        raise ValueError(f'real-time priority {priority} is outside '
                         f'{MIN_PRIORITY}..{MAX_PRIORITY}')
    return priority


def priority_from_env(environ=None):
    """Return the priority TWOWHEEL_REALTIME asks for, None if unset or empty."""
    text = (os.environ if environ is None else environ).get(REALTIME_ENV, '').strip()
    return parse_priority(text) if text else None


def make_realtime(priority, lock_memory=True):
    """
    Put the calling thread at SCHED_FIFO `priority` and lock the memory.

    Return the list of what was refused, each with its reason (empty when both took).
    """
    refused = []
    try:
        # pid 0 is the calling thread on Linux: the other threads keep their policy.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        refused.append(f'SCHED_FIFO {priority} for the executor thread: {err.strerror} '
                       '(needs CAP_SYS_NICE or an rtprio limit)')
    if lock_memory:
        limit = memlock_limit_bytes()
        if limit is not None:
            refused.append(f'mlockall: the memlock limit is {limit} bytes; locking under a '
                           'finite limit would make allocations past it fail (needs an '
                           'unlimited memlock limit or root)')
        else:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                refused.append(f'mlockall: {os.strerror(ctypes.get_errno())}')
    return refused


def memlock_limit_bytes():
    """Return the memlock limit that binds this process, None when it has none."""
    if os.geteuid() == 0:
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    return None if soft == resource.RLIM_INFINITY else soft


def thread_policies(pid=None):
    """Return {thread id: scheduling policy} of every thread of `pid` (default: this one)."""
    pid = os.getpid() if pid is None else pid
    out = {}
    for entry in os.listdir(f'/proc/{pid}/task'):
        try:
            out[int(entry)] = os.sched_getscheduler(int(entry))
        except OSError:
            continue
    return out
