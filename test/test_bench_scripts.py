"""Every benchmark and study script imports and answers --help (they are not run here)."""

import glob
import os
import subprocess
import sys

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = sorted(
    os.path.relpath(path, REPO_ROOT)
    for folder in ('perf', 'experiments')
    for path in glob.glob(os.path.join(REPO_ROOT, 'bench', folder, 'bench_*.py'))
) + ['bench/perf/run_perf.py']


def test_both_sets_have_scripts():
    assert any(s.startswith('bench/perf/') for s in SCRIPTS)
    assert any(s.startswith('bench/experiments/') for s in SCRIPTS)


@pytest.mark.parametrize('script', SCRIPTS)
def test_script_answers_help(script):
    # --help parses the options after every import: a moved name fails here.
    result = subprocess.run([sys.executable, script, '--help'], cwd=REPO_ROOT,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage:' in result.stdout
