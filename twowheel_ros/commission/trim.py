"""
`trim`: the tilt at which the body really balances, from a short balancing run.

With the accelerometer corrected (axis map, offsets, scales, mounting pitch), the
robot balances in place for a few seconds; a body whose centre of mass sits off its
axis settles leaning so that the centre of mass is over the axle, and the
controller's upright must be that tilt. The trim is the mean accelerometer tilt after
the release has settled, weighted by a Hann window: the body rocks slowly in the
motors' friction band, and a window that falls to zero at both ends leaves a far
smaller part of that rocking (and of the acceleration it reads) in the mean than a
plain average would. Its uncertainty is the sensor noise's share of the weighted
mean (the vehicle file's `imu.noise_counts` per sample, at the part's counts per g):
the rocking's share is not in it. The chassis centre-of-mass offset that explains
the trim is tan(-trim) * sum(m r) / Mc.
"""

import math

import numpy as np

from twowheel_ros.commission.balance_run import balance_for

BALANCE_S = 8.0
# The release from the hand is left out of the mean.
SETTLE_S = 1.0
# A trim above this is refused: the body would be visibly leaning.
MAX_TRIM_RAD = math.radians(8.0)


class TrimFailed(Exception):
    """The robot did not balance, or the trim is implausible (the message says why)."""


def com_offset_m(vehicle, trim_rad, payload_q_m=0.0):
    """Return the chassis centre-of-mass offset (m, + forward) a balance tilt implies."""
    parts = vehicle.body_parts(payload_q_m)
    moment = sum(m * r for m, r, _, _, _ in parts)
    return -math.tan(trim_rad) * moment / vehicle.chassis_mass


def weighted_tilt(times_s, tilts_rad, noise_rad):
    """
    Return (mean, sigma) of the tilts after SETTLE_S, Hann-weighted, rad.

    sigma is the share of a white sensor noise of `noise_rad` per sample.
    """
    times = np.asarray(times_s, dtype=float)
    tilts = np.asarray(tilts_rad, dtype=float)
    keep = np.isfinite(tilts) & (times >= times[0] + SETTLE_S)
    if keep.sum() < 10:
        raise TrimFailed(f'the balancing run is too short: {keep.sum()} samples after '
                         f'{SETTLE_S:.1f} s of settling')
    w = np.hanning(keep.sum() + 2)[1:-1]
    mean = float(w @ tilts[keep] / w.sum())
    return mean, noise_rad * math.sqrt(float(w @ w)) / float(w.sum())


def run_trim(robot, vehicle, calibration, duration_s=BALANCE_S):
    """Balance, measure the trim; return (new Calibration, changes, result dict, lines)."""
    untrimmed = calibration.replace(tilt_trim_rad=0.0)
    robot.operator.place('ground')
    times, tilts, tripped = balance_for(robot, untrimmed, vehicle, duration_s)
    if tripped is not None:
        raise TrimFailed(f'the robot did not balance ({tripped}) after '
                         f'{times[-1] if times else 0.0:.2f} s: run polarity and imu first, '
                         f'and identify if the motors differ from the vehicle file')
    tilts = np.asarray([math.nan if t is None else t for t in tilts], dtype=float)
    noise_rad = vehicle.imu_noise_counts / robot.imu.counts_per_g
    trim, sigma = weighted_tilt(times, tilts, noise_rad)
    settled = tilts[np.asarray(times) >= times[0] + SETTLE_S]
    if abs(trim) > MAX_TRIM_RAD:
        raise TrimFailed(f'the robot balances at {math.degrees(trim):+.1f} deg: more than '
                         f'{math.degrees(MAX_TRIM_RAD):.0f} deg is not a trim; check the '
                         f'payload and the accelerometer mounting')
    offset = com_offset_m(vehicle, trim)
    offset_sigma = abs(com_offset_m(vehicle, trim + sigma) - offset)
    new = calibration.replace(tilt_trim_rad=trim)
    lines = [f'balanced {duration_s:.1f} s; tilt after {SETTLE_S:.1f} s (Hann-weighted mean): '
             f'{math.degrees(trim):+.4f} +- {math.degrees(sigma):.4f} deg (sensor noise), '
             f'rms rocking {math.degrees(float(np.nanstd(settled))):.3f} deg',
             f'trim {math.degrees(trim):+.4f} deg; it implies a chassis centre of mass '
             f'{1000 * offset:+.3f} +- {1000 * offset_sigma:.3f} mm ahead of the body axis']
    result = {'trim_rad': trim, 'trim_sigma_rad': sigma, 'com_offset_m': offset,
              'com_offset_sigma_m': offset_sigma, 'times_s': times,
              'tilts_rad': tilts.tolist()}
    return new, {'chassis_com_forward_offset': offset}, result, lines
