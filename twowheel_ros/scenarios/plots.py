"""
Plots of scored runs, from their `RunLog` columns, as PNG files.

Used by the report of `make demo` (`twowheel_report`): `plot_run` draws one run,
`plot_comparison` the same scenarios under two controllers side by side. The
vehicle's path and heading come from the true absolute wheel angles through the
odometry kinematics (`model.odometry`), as the simulator integrates its own pose.
Figures are built without pyplot, so no display or global backend is involved
(savefig renders with Agg).
"""

import math
import os

from matplotlib.figure import Figure
import numpy as np

from twowheel_ros.model.odometry import Odometry

_DEG = 180.0 / math.pi


def _col(cols, name):
    return np.asarray(cols[name], dtype=float)


def path_from_wheels(params, left_rad, right_rad):
    """Return arrays (X_m, Y_m, heading_rad) integrated from absolute wheel angles."""
    left = np.asarray(left_rad, dtype=float)
    right = np.asarray(right_rad, dtype=float)
    n = len(left)
    out = np.zeros((n, 3))
    if n == 0:
        return out[:, 0], out[:, 1], out[:, 2]
    odometry = Odometry(params, left[0], right[0])
    for k in range(1, n):
        if math.isfinite(left[k]) and math.isfinite(right[k]):
            out[k] = odometry.update(left[k], right[k])
        else:
            out[k] = out[k - 1]
    return out[:, 0], out[:, 1], out[:, 2]


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def plot_run(cols, title, path, params):
    """
    Write a PNG of one run to `path` and return the path.

    Left, against time: wheel angles and their references (deg), tilt true /
    estimated / naive atan2 (deg), motor voltages (V), heading true and commanded
    (deg), electrical energy drawn (J), payload stroke target and true (mm). Right:
    the vehicle's X-Y path, true and commanded. `cols` maps RUN_LOG_COLUMNS names to
    sequences; `params` are the vehicle parameters (wheel radius and track).
    """
    t = _col(cols, 't_s')
    x_m, y_m, heading = path_from_wheels(params, cols['true_left_rad'], cols['true_right_rad'])
    ref_x, ref_y, ref_heading = path_from_wheels(params, cols['ref_left_rad'],
                                                 cols['ref_right_rad'])
    fig = Figure(figsize=(13.0, 12.0))
    grid = fig.add_gridspec(6, 3)
    axes = [fig.add_subplot(grid[0, 0:2])]
    axes += [fig.add_subplot(grid[i, 0:2], sharex=axes[0]) for i in range(1, 6)]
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
    ax.plot(t, ref_heading * _DEG, 'k--', lw=1.0, label='commanded')
    ax.plot(t, heading * _DEG, 'C4', lw=1.2, label='true')
    ax.set_ylabel('heading (deg)')
    ax.legend(loc='best', fontsize=8)
    ax = axes[4]
    ax.plot(t, _col(cols, 'energy_j'), 'C5', lw=1.2)
    ax.set_ylabel('energy drawn (J)')
    ax = axes[5]
    ax.plot(t, _col(cols, 'payload_target_m') * 1e3, 'k--', lw=1.0, label='target')
    ax.plot(t, _col(cols, 'true_payload_m') * 1e3, 'C3', lw=1.2, label='true')
    ax.set_ylabel('payload Q (mm)')
    ax.set_xlabel('time (s)')
    ax.legend(loc='best', fontsize=8)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    ax = fig.add_subplot(grid[0:3, 2])
    ax.plot(ref_x * 1e3, ref_y * 1e3, 'k--', lw=1.0, label='commanded')
    ax.plot(x_m * 1e3, y_m * 1e3, 'C4', lw=1.2, label='true')
    ax.plot([x_m[0] * 1e3], [y_m[0] * 1e3], 'ko', ms=4, label='start')
    ax.set_xlabel('X (mm)')
    ax.set_ylabel('Y (mm)')
    ax.set_title('path of the axle centre', fontsize=9)
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend(loc='best', fontsize=8)
    axes.append(ax)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_comparison(runs, title, path):
    """
    Write a PNG comparing controllers on the same scenarios and return the path.

    `runs` maps scenario -> {controller: cols}. One row per scenario: the left wheel
    angle against its reference (deg), the true tilt (deg) and the energy drawn (J),
    each controller in its own colour.
    """
    names = list(runs)
    fig = Figure(figsize=(13.0, 3.2 * max(1, len(names))))
    axes = np.atleast_2d(fig.subplots(max(1, len(names)), 3, squeeze=False))
    for row, name in enumerate(names):
        wheel, tilt, energy = axes[row]
        reference_drawn = False
        for i, (controller, cols) in enumerate(runs[name].items()):
            t = _col(cols, 't_s')
            colour = f'C{i}'
            if not reference_drawn:
                wheel.plot(t, _col(cols, 'ref_left_rad') * _DEG, 'k--', lw=1.0,
                           label='reference')
                reference_drawn = True
            wheel.plot(t, _col(cols, 'true_left_rad') * _DEG, colour, lw=1.0,
                       label=controller)
            tilt.plot(t, _col(cols, 'true_theta_rad') * _DEG, colour, lw=0.8,
                      label=controller)
            energy.plot(t, _col(cols, 'energy_j'), colour, lw=1.2, label=controller)
        wheel.set_ylabel(f'{name}\nleft wheel (deg)')
        tilt.set_ylabel('true tilt (deg)')
        energy.set_ylabel('energy drawn (J)')
        for ax in (wheel, tilt, energy):
            ax.grid(True, alpha=0.3)
            ax.legend(loc='best', fontsize=8)
            if row == len(names) - 1:
                ax.set_xlabel('time (s)')
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)
