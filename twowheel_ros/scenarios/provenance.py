"""
Where a result came from: the commit, the date and the machine, for result JSON files.

The benches (`bench/`), the report of `make demo` and the table generator
(`tools/results_tables.py`) stamp what they write with `provenance()`, so a table in
`doc/` names the commit and the command that produced its figures.
"""

import datetime
import os
import platform
import subprocess


def _git(args, cwd):
    try:
        out = subprocess.run(['git'] + args, cwd=cwd, capture_output=True, text=True,
                             timeout=10.0, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def commit(cwd=None):
    """
    Return the short commit of the checkout at `cwd` (default: this package's).

    A '-dirty' suffix marks uncommitted changes to tracked files; None outside git.
    """
    cwd = cwd or os.path.dirname(os.path.abspath(__file__))
    head = _git(['rev-parse', '--short=12', 'HEAD'], cwd)
    if head is None:
        return None
    dirty = _git(['status', '--porcelain', '--untracked-files=no'], cwd)
    return head + ('-dirty' if dirty else '')


def _cpu_model():
    try:
        with open('/proc/cpuinfo', 'r', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine():
    """Return a dict describing this computer: CPU, cores, OS, Python, load average."""
    load = os.getloadavg() if hasattr(os, 'getloadavg') else (float('nan'),) * 3
    return {
        'cpu': _cpu_model(),
        'cores': os.cpu_count(),
        'system': f'{platform.system()} {platform.release()}',
        'python': platform.python_version(),
        'load_average_1min': round(load[0], 2),
    }


def utc_now():
    """Return the current UTC time as 'YYYY-MM-DD HH:MM UTC'."""
    return datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')


def provenance(command):
    """Return {'command', 'commit', 'date', 'machine'} for a result made by `command`."""
    return {'command': command, 'commit': commit(), 'date': utc_now(), 'machine': machine()}
