"""
`trim`: the tilt at which the body really balances, from a short balancing run.

With the accelerometer corrected (axis map, offsets, mounting pitch), the robot
balances in place for a few seconds; a body whose centre of mass sits off its axis
settles leaning so that the centre of mass is over the axle, and the controller's
upright must be that tilt. The trim is the mean accelerometer tilt over the second
half of the run (its uncertainty the standard error over that half, taking the samples
within one rocking period as one); the chassis centre-of-mass offset that explains
it is tan(-trim) * sum(m r) / Mc.
"""

import math

import numpy as np

from twowheel_ros.commission.balance_run import balance_for

BALANCE_S = 8.0
# A trim above this is refused: the body would be visibly leaning.
MAX_TRIM_RAD = math.radians(8.0)
# Samples within this window are treated as one when estimating the mean's error.
CORRELATION_S = 0.5


class TrimFailed(Exception):
    """The robot did not balance, or the trim is implausible (the message says why)."""


def com_offset_m(vehicle, trim_rad, payload_q_m=0.0):
    """Return the chassis centre-of-mass offset (m, + forward) a balance tilt implies."""
    parts = vehicle.body_parts(payload_q_m)
    moment = sum(m * r for m, r, _, _, _ in parts)
    return -math.tan(trim_rad) * moment / vehicle.chassis_mass


def run_trim(robot, vehicle, calibration, duration_s=BALANCE_S):
    """Balance, measure the trim; return (new Calibration, changes, result dict, lines)."""
    untrimmed = calibration.replace(tilt_trim_rad=0.0)
    robot.operator.place('ground')
    times, tilts, tripped = balance_for(robot, untrimmed, vehicle, duration_s)
    if tripped is not None:
        raise TrimFailed(f'the robot did not balance ({tripped}) after '
                         f'{times[-1] if times else 0.0:.2f} s: run polarity and imu first, '
                         f'and identify if the motors differ from the vehicle file')
    tilts = np.asarray([t for t in tilts if t is not None], dtype=float)
    half = tilts[len(tilts) // 2:]
    period = times[1] - times[0] if len(times) > 1 else 0.005
    n_eff = max(1.0, len(half) * period / CORRELATION_S)
    trim = float(half.mean())
    sigma = float(half.std(ddof=1) / math.sqrt(n_eff))
    if abs(trim) > MAX_TRIM_RAD:
        raise TrimFailed(f'the robot balances at {math.degrees(trim):+.1f} deg: more than '
                         f'{math.degrees(MAX_TRIM_RAD):.0f} deg is not a trim; check the '
                         f'payload and the accelerometer mounting')
    offset = com_offset_m(vehicle, trim)
    offset_sigma = abs(com_offset_m(vehicle, trim + sigma) - offset)
    new = calibration.replace(tilt_trim_rad=trim)
    lines = [f'balanced {duration_s:.1f} s; tilt over the last half: mean '
             f'{math.degrees(trim):+.3f} +- {math.degrees(sigma):.3f} deg, rms rocking '
             f'{math.degrees(float(half.std())):.3f} deg',
             f'trim {math.degrees(trim):+.3f} deg; it implies a chassis centre of mass '
             f'{1000 * offset:+.2f} +- {1000 * offset_sigma:.2f} mm ahead of the body axis']
    result = {'trim_rad': trim, 'trim_sigma_rad': sigma, 'com_offset_m': offset,
              'com_offset_sigma_m': offset_sigma, 'times_s': times,
              'tilts_rad': tilts.tolist()}
    return new, {'chassis_com_forward_offset': offset}, result, lines
