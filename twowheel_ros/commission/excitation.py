"""
The identification excitation: MD25 speed bytes per sample, steps then a chirp.

Steps up and down through both directions give the speed-voltage line (damping and
Coulomb friction); a logarithmic chirp around a running speed, its amplitude held
within what the MD25 ramp can follow at acceleration 10 (400 units/s), shows the
lag that the inertia makes. The wheel never reverses during the chirp, so the
friction is a known constant there.
"""

import math

import numpy as np

from twowheel_ros.devices.md25.output import RAMP_TICK_S

SAMPLE_S = 5e-3
STEP_BYTES = (25, 50, 75, 100, 50, 0, -25, -50, -75, -100, -50, 0)
STEP_HOLD_S = 0.8
CHIRP_BIAS_BYTE = 60
CHIRP_MAX_AMPLITUDE_BYTE = 35
CHIRP_F0_HZ = 1.0
CHIRP_F1_HZ = 12.0
CHIRP_S = 6.0
SETTLE_S = 0.6


def ramp_units_per_s(accel):
    """Return how fast the MD25 output can move at acceleration setting `accel`."""
    return accel / RAMP_TICK_S


def excitation_bytes(accel=10, sample_s=SAMPLE_S, scale=1.0):
    """
    Return the speed byte of every sample (numpy int array), steps then chirp.

    `scale` (0..1] shrinks every byte (a gentler test for a fragile mechanism).
    """
    out = []
    for byte in STEP_BYTES:
        out += [byte] * int(round(STEP_HOLD_S / sample_s))
    out += [CHIRP_BIAS_BYTE] * int(round(SETTLE_S / sample_s))
    n = int(round(CHIRP_S / sample_s))
    rate = ramp_units_per_s(accel)
    k = math.log(CHIRP_F1_HZ / CHIRP_F0_HZ) / CHIRP_S
    for i in range(n):
        t = i * sample_s
        f = CHIRP_F0_HZ * math.exp(k * t)
        phase = 2.0 * math.pi * CHIRP_F0_HZ * (math.exp(k * t) - 1.0) / k
        amplitude = min(CHIRP_MAX_AMPLITUDE_BYTE, 0.8 * rate / (2.0 * math.pi * f))
        out.append(CHIRP_BIAS_BYTE + amplitude * math.sin(phase))
    out += [0] * int(round(SETTLE_S / sample_s))
    return np.round(np.asarray(out, dtype=float) * scale).astype(int)


STALL_BYTES = tuple(range(4, 81, 2))
STALL_HOLD_S = 0.075


def stall_bytes(sample_s=SAMPLE_S):
    """Return the bytes of the stall test: a staircase up, in each direction, then 0."""
    out = []
    for sign in (1, -1):
        for byte in STALL_BYTES:
            out += [sign * byte] * int(round(STALL_HOLD_S / sample_s))
        out += [0] * int(round(STALL_HOLD_S / sample_s))
    return np.asarray(out, dtype=int)
