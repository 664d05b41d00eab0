"""
Running a study's jobs, folding its seeds, and writing its table and JSON.

A study turns its options into jobs, runs them with `run_jobs` (a process pool of
`--jobs` workers), folds the runs of each row over the seeds with `fold_seeds`, then
`report` prints the table and writes `bench/results/<study>.json`: the provenance
(command, commit, date, machine), the options, the columns (key, header, format)
and one dict per row. `tools/results_tables.py` renders the tables of doc/results.md
from these files.
"""

import json
import math
import multiprocessing
import os
import sys
import time

import numpy as np

from twowheel_ros.scenarios.provenance import provenance


def run_jobs(function, jobs, processes, fresh_process=False):
    """
    Return [function(job) for job in jobs], in order, on `processes` workers.

    `fresh_process` gives every job a process of its own (for studies that patch
    module state in the worker).
    """
    if processes <= 1 and not fresh_process:
        return [function(job) for job in jobs]
    with multiprocessing.Pool(max(1, processes),
                              maxtasksperchild=1 if fresh_process else None) as pool:
        return pool.map(function, jobs)


def fold_seeds(runs, how):
    """
    Fold the runs of one row (one dict per seed) into one dict.

    `how` maps a key to 'mean', 'max' or 'count' (how many runs have it true); NaN
    values are left out of a mean or a max (all NaN gives NaN).
    """
    out = {}
    for key, rule in how.items():
        values = [run[key] for run in runs]
        if rule == 'count':
            out[key] = sum(1 for value in values if value)
            continue
        finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
        if not finite:
            out[key] = math.nan
        elif rule == 'mean':
            out[key] = float(np.mean(finite))
        elif rule == 'max':
            out[key] = max(finite)
        else:
            raise ValueError(f'unknown fold {rule!r} for {key}')
    return out


def cell(value, fmt):
    """Return one table cell: '-' for None, 'nan' for a NaN, else fmt.format(value)."""
    if value is None:
        return '-'
    if isinstance(value, float) and not math.isfinite(value):
        return 'nan'
    return fmt.format(value)


def print_table(columns, rows, stream=None):
    """Print rows (dicts) under `columns` ((key, header, format) triples), aligned."""
    stream = stream or sys.stdout
    cells = [[header for _, header, _ in columns]]
    cells += [[cell(row.get(key), fmt) for key, _, fmt in columns] for row in rows]
    widths = [max(len(line[i]) for line in cells) for i in range(len(columns))]
    for line in cells:
        stream.write('  '.join(text.rjust(width) if i else text.ljust(width)
                               for i, (text, width) in enumerate(zip(line, widths))) + '\n')
    stream.flush()


def _json_value(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _columns_json(columns):
    return [{'key': key, 'header': header, 'format': fmt} for key, header, fmt in columns]


def _rows_json(rows):
    return [{key: _json_value(value) for key, value in row.items()} for row in rows]


def write_results(study, columns, rows, title, notes=(), argv=None, wall_s=None, tables=()):
    """
    Write the study's JSON (see the module docstring) and return its path.

    `tables` adds further (title, columns, rows) tables, such as verdicts.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    data = {
        'study': study.name,
        'title': title,
        'provenance': provenance(' '.join([f'.venv/bin/python bench/experiments/'
                                           f'{study.name}.py'] + argv)),
        'options': study.options(),
        'wall_s': None if wall_s is None else round(wall_s, 1),
        'columns': _columns_json(columns),
        'rows': _rows_json(rows),
        'notes': list(notes),
        'tables': [{'title': extra_title, 'columns': _columns_json(extra_columns),
                    'rows': _rows_json(extra_rows)}
                   for extra_title, extra_columns, extra_rows in tables],
    }
    os.makedirs(os.path.dirname(os.path.abspath(study.out)), exist_ok=True)
    with open(study.out, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1, allow_nan=False)
        stream.write('\n')
    return study.out


def report(study, columns, rows, title, notes=(), argv=None, started=None, tables=()):
    """Print the title, the table, the notes and `tables`; write the JSON; return 0."""
    wall_s = None if started is None else time.perf_counter() - started
    print(title)
    print_table(columns, rows)
    for note in notes:
        print(note)
    for extra_title, extra_columns, extra_rows in tables:
        print(f'\n{extra_title}:')
        print_table(extra_columns, extra_rows)
    path = write_results(study, columns, rows, title, notes, argv, wall_s, tables)
    print(f'wall {wall_s:.0f} s; wrote {path}' if wall_s is not None else f'wrote {path}')
    return 0
