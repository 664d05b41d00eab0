"""
`imu`: accelerometer offsets and mounting pitch from still poses, with the residual.

Upright on the stand and resting on each roller the sensor reads gravity only. In
the pitch plane each reading is (o_x, o_z) + g (-sin(phi), cos(phi)) with phi the
tilt plus the mounting pitch: three points on a circle of radius g around the
offsets. The fit (least squares, scale at the part's nominal counts/g) gives o_x,
o_z, the mounting pitch (the stand holds the body axis vertical: phi = pitch there)
and the two roller tilts; o_y is the mean lateral reading. The residual has one
degree of freedom in the pitch plane and two laterally; each pose's |reading -
offset| / g is reported as the check of the scale.
"""

import math

import numpy as np

from twowheel_ros.commission.static_poses import read_pose

POSES = ('stand', 'front_roller', 'rear_roller')
# A residual above this (m/s^2) means a pose was not still or the fit does not hold.
MAX_RESIDUAL_MPS2 = 0.05
MAX_OFFSET_MPS2 = 1.5


class ImuCalibrationFailed(Exception):
    """The poses do not give a plausible calibration (the message says why)."""


def fit_offsets(readings, gravity, tilt_guess_rad):
    """
    Fit offsets and mounting pitch to the (stand, front, rear) readings (body axes).

    Returns a dict: offset_mps2 (x, y, z), offset_sigma, mounting_pitch_rad,
    pitch_sigma, roller_tilts_rad, residual_mps2 (rms), scale_check (per pose).
    """
    from scipy.optimize import least_squares
    stand, front, rear = readings
    data = np.array([[r.mean_mps2[0], r.mean_mps2[2]] for r in readings])
    sigma = np.array([[r.sigma_mps2[0], r.sigma_mps2[2]] for r in readings])

    def model(p):
        ox, oz, pitch, tf, tr = p
        phis = np.array([pitch, tf + pitch, tr + pitch])
        return np.column_stack([ox - gravity * np.sin(phis), oz + gravity * np.cos(phis)])

    def residual(p):
        return ((model(p) - data) / sigma).ravel()

    start = np.array([0.0, 0.0, 0.0, tilt_guess_rad, -tilt_guess_rad])
    sol = least_squares(residual, start)
    jac = sol.jac
    cov = np.linalg.inv(jac.T @ jac)
    chi2 = float(sol.fun @ sol.fun)
    # Scale the covariance by the reduced chi-square when the fit is worse than the noise.
    cov *= max(1.0, chi2 / max(1, sol.fun.size - 5))
    sig = np.sqrt(np.diag(cov))
    ox, oz, pitch, tf, tr = sol.x
    lateral = np.array([r.mean_mps2[1] for r in readings])
    oy = float(lateral.mean())
    oy_sigma = float(math.sqrt(sum(r.sigma_mps2[1] ** 2 for r in readings)) / len(readings))
    resid = np.concatenate([(model(sol.x) - data).ravel(), lateral - oy])
    scale = [math.hypot(r.mean_mps2[0] - ox, r.mean_mps2[2] - oz, r.mean_mps2[1] - oy)
             / gravity for r in readings]
    return {
        'offset_mps2': (float(ox), oy, float(oz)),
        'offset_sigma': (float(sig[0]), oy_sigma, float(sig[1])),
        'mounting_pitch_rad': float(pitch), 'pitch_sigma': float(sig[2]),
        'roller_tilts_rad': (float(tf), float(tr)),
        'roller_sigma': (float(sig[3]), float(sig[4])),
        'residual_mps2': float(np.sqrt(np.mean(resid ** 2))), 'scale_check': scale,
    }


def run_imu(robot, vehicle, calibration, samples=250):
    """Read the three poses, fit; return (new Calibration, fit dict, report lines)."""
    from twowheel_ros.model.forces import stand_up_angle_rad
    readings = [read_pose(robot, pose, calibration.axis_map, samples) for pose in POSES]
    fit = fit_offsets(readings, robot.imu.gravity_mps2, stand_up_angle_rad(vehicle))
    if fit['residual_mps2'] > MAX_RESIDUAL_MPS2:
        raise ImuCalibrationFailed(
            f'the poses do not fit one offset and pitch (rms residual '
            f'{fit["residual_mps2"]:.3f} m/s^2 > {MAX_RESIDUAL_MPS2}): was the robot still '
            f'in each pose, the stand upright? Repeat the step')
    if max(abs(v) for v in fit['offset_mps2']) > MAX_OFFSET_MPS2:
        raise ImuCalibrationFailed(
            f'offsets {fit["offset_mps2"]} m/s^2 exceed {MAX_OFFSET_MPS2} m/s^2: is the axis '
            f'map right (run polarity first) and the variant the one fitted?')
    new = calibration.replace(offset_mps2=fit['offset_mps2'],
                              mounting_pitch_rad=fit['mounting_pitch_rad'])
    lines = []
    for reading in readings:
        lines.append(f'pose {reading.pose}: mean {_vec(reading.mean_mps2)} m/s^2 '
                     f'(+- {_vec(reading.sigma_mps2, 4)}, {reading.samples} samples)')
    o, s = fit['offset_mps2'], fit['offset_sigma']
    lines.append('offsets x, y, z: ' + ', '.join(f'{v:+.4f} +- {e:.4f}' for v, e in zip(o, s))
                 + ' m/s^2')
    lines.append(f'mounting pitch {math.degrees(fit["mounting_pitch_rad"]):+.3f} +- '
                 f'{math.degrees(fit["pitch_sigma"]):.3f} deg')
    tf, tr = fit['roller_tilts_rad']
    lines.append(f'roller tilts {math.degrees(tf):+.3f}, {math.degrees(tr):+.3f} deg +- '
                 f'{math.degrees(fit["roller_sigma"][0]):.3f} (design '
                 f'+-{math.degrees(stand_up_angle_rad(vehicle)):.3f})')
    lines.append(f'residual {fit["residual_mps2"]:.4f} m/s^2 rms; |g| per pose / g: '
                 + ', '.join(f'{v:.4f}' for v in fit['scale_check']))
    return new, fit, lines


def _vec(values, digits=3):
    return '(' + ', '.join(f'{v:+.{digits}f}' for v in values) + ')'
