"""Run ament_pep257 (docstring conventions, ROS 2 'ament' preset) over the package."""

import os

from ament_pep257.main import main
import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Library, tools and benchmark code: every public module, class, method and function
# carries a docstring (team rule), on top of the ament preset, which allows them to be
# missing. Tests only follow the preset: a test's name says what it checks.
DOCUMENTED_PATHS = ('twowheel_ros', 'tools', 'bench', 'launch', 'setup.py')
PRESET_ONLY_PATHS = ('test',)
MISSING_DOCSTRING_CODES = ('D100', 'D101', 'D102', 'D103', 'D104', 'D106')


def existing(paths):
    """Return the absolute paths among ``paths`` (relative to the repo) that exist."""
    absolute = [os.path.join(REPO_ROOT, p) for p in paths]
    return [p for p in absolute if os.path.exists(p)]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257_library_code_has_full_docstrings():
    argv = existing(DOCUMENTED_PATHS) + ['--add-select', *MISSING_DOCSTRING_CODES]
    assert main(argv=argv) == 0, 'Found code style errors / warnings (see stderr)'


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257_tests():
    assert main(argv=existing(PRESET_ONLY_PATHS)) == 0, \
        'Found code style errors / warnings (see stderr)'


def test_pep257_catches_a_violation(tmp_path, capsys):
    # The ament preset must really be applied: a summary on the first line of a
    # multi-line docstring (D213) and one without a period (D400) are errors, and so is
    # a missing function docstring once D103 is added.
    bad = tmp_path / 'bad_doc.py'
    bad.write_text(
        '"""Summary on the first line.\n\nMore text.\n"""\n\n\n'
        'def undocumented():\n    return 1\n\n\n'
        'def documented():\n    """Do it without a period"""\n')
    assert main(argv=[str(bad), '--add-select', 'D103']) == 1
    err = capsys.readouterr().err
    for code in ('D213', 'D400', 'D103'):
        assert f'{code}:' in err, err
