"""
Plots of one scored run, from its `RunLog` columns, as PNG files.

Used by the report of `make demo` (`twowheel_report`). Figures are built without
pyplot, so no display or global backend is involved (savefig renders with Agg).
"""

import math
import os

from matplotlib.figure import Figure
import numpy as np

_DEG = 180.0 / math.pi


def _col(cols, name):
    return np.asarray(cols[name], dtype=float)


def plot_run(cols, title, path):
    """
    Write a four-panel PNG of one run to `path` and return the path.

    Panels: wheel angles against their references (deg), tilt true / estimated /
    naive atan2 (deg), motor voltages (V), payload stroke target and true (mm).
    `cols` maps RUN_LOG_COLUMNS names to sequences.
    """
    t = _col(cols, 't_s')
    fig = Figure(figsize=(9.0, 10.0))
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    ax.plot(t, _col(cols, 'ref_left_rad') * _DEG, 'k--', lw=1.0, label='left ref')
    ax.plot(t, _col(cols, 'true_left_rad') * _DEG, 'C0', lw=1.2, label='left true')
    ax.plot(t, _col(cols, 'ref_right_rad') * _DEG, 'k:', lw=1.0, label='right ref')
    ax.plot(t, _col(cols, 'true_right_rad') * _DEG, 'C1', lw=1.2, label='right true')
    ax.set_ylabel('wheel angle (deg)')
    ax.legend(loc='best', fontsize=8, ncol=2)
    ax = axes[1]
    ax.plot(t, _col(cols, 'naive_theta_rad') * _DEG, 'C7', lw=0.6, alpha=0.7,
            label='naive atan2')
    ax.plot(t, _col(cols, 'est_theta_rad') * _DEG, 'C2', lw=1.0, label='estimated')
    ax.plot(t, _col(cols, 'true_theta_rad') * _DEG, 'k', lw=1.2, label='true')
    ax.set_ylabel('tilt (deg)')
    ax.legend(loc='best', fontsize=8, ncol=3)
    ax = axes[2]
    ax.plot(t, _col(cols, 'volts_left'), 'C0', lw=0.8, label='left')
    ax.plot(t, _col(cols, 'volts_right'), 'C1', lw=0.8, label='right')
    ax.set_ylabel('motor (V)')
    ax.legend(loc='best', fontsize=8)
    ax = axes[3]
    ax.plot(t, _col(cols, 'payload_target_m') * 1e3, 'k--', lw=1.0, label='target')
    ax.plot(t, _col(cols, 'true_payload_m') * 1e3, 'C3', lw=1.2, label='true')
    ax.set_ylabel('payload Q (mm)')
    ax.set_xlabel('time (s)')
    ax.legend(loc='best', fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    return path
