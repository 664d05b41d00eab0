"""
The commissioning report's figures, as PNG files (no pyplot, no display needed).

`plot_identification` draws each wheel's measured rate against the fitted model's on
the rebuilt voltage, and the stall currents against the fitted line; `plot_trim`
the accelerometer tilt of the balancing run with the trim.
"""

import math

from matplotlib.figure import Figure
import numpy as np


def plot_identification(identification, stall, path):
    """Write the identification figure to `path`; return the path."""
    fig = Figure(figsize=(9.0, 8.0))
    axes = fig.subplots(3, 1)
    for side, color in (('left', 'tab:blue'), ('right', 'tab:orange')):
        fit = identification.ratio_fits[side]
        t = np.arange(1, len(fit.rate_rad_s) + 1) * 0.005
        valid = fit.valid
        axes[0].plot(t[valid], fit.rate_rad_s[valid], color=color, lw=0.8,
                     label=f'{side}: measured (encoder)')
        axes[0].plot(t[valid], fit.model_rate_rad_s[valid], color='k', lw=0.5, ls='--')
        axes[1].plot(t[valid], (fit.rate_rad_s - fit.model_rate_rad_s)[valid], color=color,
                     lw=0.6, label=f'{side}: measured - model')
    axes[0].plot([], [], color='k', lw=0.5, ls='--', label='fitted model')
    axes[0].set_ylabel('wheel rate (rad/s)')
    axes[0].legend(fontsize=7, loc='upper right')
    axes[0].set_title('lifted wheels: voltage steps, then a chirp')
    axes[1].set_ylabel('residual (rad/s)')
    axes[1].set_xlabel('time (s)')
    axes[1].legend(fontsize=7)
    volts = np.abs(stall['volts'])
    for side, color in (('left', 'tab:blue'), ('right', 'tab:orange')):
        currents = np.abs(stall['currents_a'][side])
        est = identification.wheels[side]['resistance']
        axes[2].plot(volts, currents, '.', ms=2, color=color, label=f'{side} (MD25 reading)')
        line = np.linspace(0.0, volts.max(), 2)
        axes[2].plot(line, line / est.value + identification.stall_intercepts_a[side],
                     color=color, lw=0.8, label=f'{side}: Ra = {est.value:.3f} ohm')
    axes[2].set_xlabel('stall voltage (V)')
    axes[2].set_ylabel('current (A)')
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path


def plot_trim(result, path):
    """Write the trim figure to `path`; return the path."""
    fig = Figure(figsize=(9.0, 3.5))
    ax = fig.subplots(1, 1)
    t = np.asarray(result['times_s'][:len(result['tilts_rad'])])
    ax.plot(t, np.degrees(result['tilts_rad']), lw=0.6, label='accelerometer tilt')
    ax.axhline(math.degrees(result['trim_rad']), color='k', ls='--',
               label=f'trim {math.degrees(result["trim_rad"]):+.3f} deg')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('tilt (deg)')
    ax.set_title('balancing in place')
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path
