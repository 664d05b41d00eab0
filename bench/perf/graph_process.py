"""What the graph benches share: the emulator transports and a process's CPU time."""

import os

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
