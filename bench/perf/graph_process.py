"""What the graph benches share: the emulator transports, a process's CPU time, its stop."""

import os
import signal
import subprocess

CLOCK_TICKS_S = os.sysconf('SC_CLK_TCK')

# The robot graph with each hardware node on its in-process emulator.
EMULATOR_PARAMS = """
/**/md25_driver:
  ros__parameters:
    transport: emulator
/**/sca3000_imu:
  ros__parameters:
    transport: emulator
/**/linear_actuator:
  ros__parameters:
    transport: emulator
"""


def stop_group(proc, grace_s=5.0):
    """SIGINT the process group of `proc`, then SIGKILL after `grace_s`; return how it ended."""
    if proc.poll() is not None:
        return f'exited {proc.returncode}'
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=grace_s)
        return f'exit {proc.returncode} on SIGINT'
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return 'ignored SIGINT: SIGKILL'


def proc_cpu_s(pid):
    """Return the user + system CPU time of process `pid` so far, s (/proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as src:
        fields = src.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_S


def children(pid):
    """Return the pids of the processes whose parent is `pid` (/proc/<pid>/stat)."""
    kids = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as src:
                ppid = int(src.read().rsplit(')', 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid:
            kids.append(int(entry))
    return kids
