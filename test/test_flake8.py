"""Run ament_flake8 (the ROS 2 linter, 99 columns, google import order) over the package."""

import os

from ament_flake8.main import main_with_errors
import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Everything that is Python in the repository (git does not keep empty folders, so a
# fresh clone may lack some of them).
LINTED_PATHS = ('twowheel_ros', 'test', 'tools', 'bench', 'launch', 'setup.py')


def linted_paths():
    """Return the absolute paths of the linted files and folders that exist."""
    paths = [os.path.join(REPO_ROOT, p) for p in LINTED_PATHS]
    return [p for p in paths if os.path.exists(p)]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    # ament_flake8 looks for AMENT_IGNORE markers below the working directory.
    monkeypatch.chdir(REPO_ROOT)
    rc, errors = main_with_errors(argv=linted_paths())
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)


def test_flake8_catches_a_violation(tmp_path, monkeypatch):
    # The linter must really run with the ament configuration: a file breaking three of
    # its rules (double quotes, line > 99 columns, import order) must be reported.
    bad = tmp_path / 'bad_style.py'
    bad.write_text(
        '"""Module."""\n\nimport sys\nimport os\n\n'
        f'NAME = "double"  # {"x" * 100}\n'
        'print(os, sys, NAME)\n')
    monkeypatch.chdir(tmp_path)
    rc, errors = main_with_errors(argv=[str(bad)])
    assert rc == 1
    codes = {e.split(':')[3].split()[0] for e in errors}
    assert {'Q000', 'E501', 'I100'} <= codes, errors
