"""
The project's documentation speaks of the project only, and its links work.

A user's clone holds nothing outside the repository and knows nothing of the work
items the project was built by, so no tracked file may point at a folder beside the
repository or name such an item; the README stays a front door (under 12 KB); and
every relative link in README.md and doc/ reaches a file of the repository.
"""

import functools
import os
import re
import subprocess

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README_LIMIT_BYTES = 12000
# Folders of the build and run environment, skipped when git cannot list the files.
UNTRACKED_DIRS = ('.git', '.venv', 'build', 'install', 'log', 'report', '__pycache__',
                  '.pytest_cache', '.hypothesis')

# A folder beside the repository: written in pieces so that this file does not match.
OUTSIDE_REFERENCES = (
    '..' + '/shared',
    'shared' + '/spec',
    'shared' + '/reference',
)
# An internal work item: the word issue (or issues) with a number, with or without a
# hash, or a hash and a number standing alone in prose. Format specifications such as
# {address:#04x} or colours are not matched: the number must end at a word boundary
# and the hash follow a space or a bracket.
WORK_ITEM_PATTERNS = (
    re.compile(r'(?<![a-z])issues?\s*#?\s*\d+\b', re.IGNORECASE),
    re.compile(r'(?:^|(?<=[\s(\[]))#\d+\b'),
    re.compile(r'\bpull\s+request\s*#?\s*\d+\b', re.IGNORECASE),
)
# [text](target) and ![alt](target); the target ends at a space (a title) or ')'.
LINK = re.compile(r'!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
FENCE = re.compile(r'^\s*(```|~~~)')


@functools.lru_cache(maxsize=1)
def tracked_files():
    """Return the repository's tracked files (relative paths), or every file if no git."""
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO_ROOT, check=True,
                             capture_output=True).stdout
        names = [n for n in out.decode('utf-8').split('\0') if n]
    except (OSError, subprocess.CalledProcessError):
        names = []
        for folder, dirs, files in os.walk(REPO_ROOT):
            dirs[:] = [d for d in dirs if d not in UNTRACKED_DIRS]
            names += [os.path.relpath(os.path.join(folder, f), REPO_ROOT) for f in files]
    return tuple(sorted(n for n in names if os.path.isfile(os.path.join(REPO_ROOT, n))))


def read_text(name):
    """Return the text of a tracked file, or None for a binary file."""
    with open(os.path.join(REPO_ROOT, name), 'rb') as f:
        data = f.read()
    if b'\0' in data:
        return None
    return data.decode('utf-8', errors='replace')


def doc_files():
    """Return README.md and every Markdown file under doc/."""
    return [n for n in tracked_files()
            if n == 'README.md' or (n.startswith('doc/') and n.endswith('.md'))]


def outside_references(text):
    """Return the references to folders outside the repository in `text`."""
    return [ref for ref in OUTSIDE_REFERENCES if ref in text]


def work_items(text):
    """Return the internal work-item names in `text` (escape sequences read as spaces)."""
    text = re.sub(r'\\[ntr]', ' ', text)
    matches = sorted((m.start(), m.end(), m.group(0)) for pattern in WORK_ITEM_PATTERNS
                     for m in pattern.finditer(text))
    found = []
    end = -1
    for start, stop, item in matches:
        if start >= end:
            found.append(item.strip())
            end = stop
    return found


def relative_links(text):
    """Return the link targets of Markdown `text` outside code blocks and code spans."""
    targets = []
    in_fence = False
    for line in text.splitlines():
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        if in_fence:
            continue
        line = re.sub(r'`[^`]*`', '', line)
        for target in LINK.findall(line):
            if re.match(r'^[a-z][a-z0-9+.-]*:', target, re.IGNORECASE) or target.startswith('#'):
                continue
            targets.append(target)
    return targets


def broken_links(name, text, files):
    """Return (target, reason) for each relative link of doc `name` that reaches nothing."""
    folder = os.path.dirname(name)
    broken = []
    for target in relative_links(text):
        path = target.split('#', 1)[0]
        resolved = os.path.normpath(os.path.join(folder, path))
        if resolved == '..' or resolved.startswith('../') or os.path.isabs(path):
            broken.append((target, 'points outside the repository'))
        elif resolved not in files and not any(f.startswith(resolved + '/') for f in files):
            broken.append((target, 'no such file in the repository'))
    return broken


def test_no_file_points_outside_the_repository():
    found = {}
    for name in tracked_files():
        text = read_text(name)
        refs = outside_references(text) if text is not None else []
        if refs:
            found[name] = refs
    assert not found, f'files that refer to folders outside the repository: {found}'


def test_no_file_names_an_internal_work_item():
    found = {}
    for name in tracked_files():
        text = read_text(name)
        items = work_items(text) if text is not None else []
        if items:
            found[name] = items
    assert not found, f'files that name internal work items: {found}'


def test_readme_is_a_front_door():
    size = os.path.getsize(os.path.join(REPO_ROOT, 'README.md'))
    assert size < README_LIMIT_BYTES, (
        f'README.md is {size} bytes, the limit is {README_LIMIT_BYTES}: move detail to doc/')


@pytest.mark.parametrize('name', doc_files())
def test_relative_links_reach_a_file(name):
    files = set(tracked_files())
    broken = broken_links(name, read_text(name), files)
    assert not broken, f'{name}: broken links {broken}'


def test_the_checks_catch_what_they_are_for():
    # Each check must be able to fail: feed it the cases it exists for, and the
    # look-alikes it must let through. The cases are built from pieces so that this
    # file does not hold them itself.
    issue = 'iss' + 'ue'
    assert outside_references('see ' + '..' + '/sha' + 'red/spec/model.md')
    assert outside_references('in /work/sha' + 'red/reference/notes.md')
    assert work_items(f'the targets of {issue} 5') == [f'{issue} 5']
    assert work_items(f'print("\\n{issue} 5 targets")') == [f'{issue} 5']
    hash12 = '#' + '12'
    assert work_items(f'fixed in {issue.title()}s {hash12}.') == [f'{issue.title()}s {hash12}']
    assert work_items(f'see {issue}#3') == [f'{issue}#3']
    assert work_items('as asked in (' + '#' + '42), the') == ['#' + '42']
    assert work_items('address {address:#04x}, colour #1f77b4, register 16, 5 ' + issue
                      + 's, tissue 3') == []
    files = {'README.md', 'doc/model.md', 'doc/decisions/README.md'}
    text = ('[a](model.md) [b](decisions/README.md#top) [c](missing.md) [d](../../x.md) '
            '[e](https://example.com) [f](#anchor) `[g](nowhere.md)`')
    assert broken_links('doc/control.md', text, files) == [
        ('missing.md', 'no such file in the repository'),
        ('../../x.md', 'points outside the repository')]
    fenced = '```\n[h](nowhere.md)\n```\n[i](decisions/)\n'
    assert broken_links('doc/control.md', fenced, files) == []
