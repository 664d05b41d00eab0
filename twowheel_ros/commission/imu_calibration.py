"""
`imu`: accelerometer offsets, scales and mounting pitch from still poses, with the residual.

Still, the sensor reads gravity only. The poses turn the body about its pitch axis, so
in the pitch plane each reading is (o_x - s_x g sin(phi), o_z + s_z g cos(phi)), phi
the body's tilt plus the mounting pitch: the points lie on an ellipse around the
offsets whose half-axes are the scales times g. The three poses every session takes
(upright on the stand, which holds the body axis vertical so that phi is the pitch
there, and resting on each roller at a tilt that is fitted) give o_x, o_z and the
pitch with the scales at the vehicle file's values (one degree of freedom left).
Optional extra poses (`EXTRA_POSES`: lying on the front and on the back, where x
reads about -g and +g; upside down, where z reads about -g) each add one unknown
tilt and two readings: with both lying poses the x scale is fitted, with the upside
down pose the z scale. o_y is the mean lateral reading; the lateral scale needs the
robot on its sides, and the balance loop does not use that axis, so it stays at the
vehicle file's value. The report gives each pose's |reading - offset| / (scale g) as
the check of the scales kept.
"""

import math

import numpy as np

from twowheel_ros.commission.static_poses import read_pose

POSES = ('stand', 'front_roller', 'rear_roller')
# Pose: the tilt it starts the fit from (rad; None: the design roller angle).
EXTRA_POSES = {'lying_front': 0.5 * math.pi, 'lying_back': -0.5 * math.pi,
               'inverted': math.pi}
# The scale a set of poses makes identifiable: both ends of the axis must read gravity.
SCALE_POSES = {0: ('lying_front', 'lying_back'), 2: ('inverted',)}
# A residual above this (m/s^2) means a pose was not still or the fit does not hold.
MAX_RESIDUAL_MPS2 = 0.05
MAX_OFFSET_MPS2 = 1.5
# A fitted scale this far from 1 is not a calibration error but a wrong variant.
MAX_SCALE_ERROR = 0.15


class ImuCalibrationFailed(Exception):
    """The poses do not give a plausible calibration (the message says why)."""


def fitted_scale_axes(poses):
    """Return the sensor axes (0 = x, 2 = z) whose scale the poses make identifiable."""
    return tuple(axis for axis, need in SCALE_POSES.items() if all(p in poses for p in need))


def fit_accelerometer(readings, gravity, tilt_guess_rad, scale_prior=(1.0, 1.0, 1.0)):
    """
    Fit offsets, scales and mounting pitch to still-pose readings (axis-mapped, m/s^2).

    `readings` start with (stand, front_roller, rear_roller) and go on with any
    `EXTRA_POSES`; `tilt_guess_rad` is the design roller tilt; `scale_prior` gives the
    scales the poses cannot fit. Returns a dict: offset_mps2 (x, y, z), offset_sigma,
    scale (x, y, z), scale_sigma (0 where kept), scale_fitted (axes), mounting_pitch_rad,
    pitch_sigma, tilts_rad and tilt_sigma (per pose after the stand), residual_mps2
    (rms), dof (the residual's degrees of freedom), scale_check (per pose).
    """
    from scipy.optimize import least_squares
    poses = [r.pose for r in readings]
    if tuple(poses[:3]) != POSES or any(p not in EXTRA_POSES for p in poses[3:]):
        raise ValueError(f'poses must be {", ".join(POSES)} then any of '
                         f'{", ".join(EXTRA_POSES)}, got {", ".join(poses)}')
    scaled = fitted_scale_axes(poses)
    data = np.array([[r.mean_mps2[0], r.mean_mps2[2]] for r in readings])
    sigma = np.array([[r.sigma_mps2[0], r.sigma_mps2[2]] for r in readings])
    n_tilts = len(readings) - 1

    def unpack(p):
        scale = [scale_prior[0], scale_prior[2]]
        for i, axis in enumerate(scaled):
            scale[axis // 2] = p[3 + n_tilts + i]
        return p[0], p[1], p[2], np.concatenate([[0.0], p[3:3 + n_tilts]]), scale

    def model(p):
        ox, oz, pitch, tilts, (sx, sz) = unpack(p)
        phis = tilts + pitch
        return np.column_stack([ox - sx * gravity * np.sin(phis),
                                oz + sz * gravity * np.cos(phis)])

    def residual(p):
        return ((model(p) - data) / sigma).ravel()

    guesses = [tilt_guess_rad, -tilt_guess_rad] + [EXTRA_POSES[p] for p in poses[3:]]
    start = np.array([0.0, 0.0, 0.0] + guesses + [scale_prior[a] for a in scaled])
    sol = least_squares(residual, start)
    cov = np.linalg.inv(sol.jac.T @ sol.jac)
    dof = sol.fun.size - start.size
    chi2 = float(sol.fun @ sol.fun)
    # Scale the covariance by the reduced chi-square when the fit is worse than the noise.
    cov *= max(1.0, chi2 / max(1, dof))
    sig = np.sqrt(np.diag(cov))
    ox, oz, pitch, tilts, (sx, sz) = unpack(sol.x)
    scale = (float(sx), float(scale_prior[1]), float(sz))
    scale_sigma = [0.0, 0.0, 0.0]
    for i, axis in enumerate(scaled):
        scale_sigma[axis] = float(sig[3 + n_tilts + i])
    lateral = np.array([r.mean_mps2[1] for r in readings])
    oy = float(lateral.mean())
    oy_sigma = float(math.sqrt(sum(r.sigma_mps2[1] ** 2 for r in readings)) / len(readings))
    resid = np.concatenate([(model(sol.x) - data).ravel(), lateral - oy])
    offset = (float(ox), oy, float(oz))
    check = [math.sqrt(sum(((m - o) / s) ** 2 for m, o, s in zip(r.mean_mps2, offset, scale)))
             / gravity for r in readings]
    return {
        'offset_mps2': offset,
        'offset_sigma': (float(sig[0]), oy_sigma, float(sig[1])),
        'scale': scale, 'scale_sigma': tuple(scale_sigma), 'scale_fitted': scaled,
        'mounting_pitch_rad': float(pitch), 'pitch_sigma': float(sig[2]),
        'poses': tuple(poses), 'tilts_rad': tuple(float(t) for t in tilts[1:]),
        'tilt_sigma': tuple(float(s) for s in sig[3:3 + n_tilts]),
        'residual_mps2': float(np.sqrt(np.mean(resid ** 2))),
        'dof': int(dof + len(readings) - 1), 'scale_check': check,
    }


def run_imu(robot, vehicle, calibration, extra_poses=(), samples=250):
    """Read the poses, fit; return (new Calibration, fit dict, report lines)."""
    from twowheel_ros.model.forces import stand_up_angle_rad
    poses = POSES + tuple(extra_poses)
    readings = [read_pose(robot, pose, calibration.axis_map, samples) for pose in poses]
    prior_scale = (vehicle.imu_scale_x, vehicle.imu_scale_y, vehicle.imu_scale_z)
    fit = fit_accelerometer(readings, robot.imu.gravity_mps2, stand_up_angle_rad(vehicle),
                            prior_scale)
    if fit['residual_mps2'] > MAX_RESIDUAL_MPS2:
        raise ImuCalibrationFailed(
            f'the poses do not fit one offset, scale and pitch (rms residual '
            f'{fit["residual_mps2"]:.3f} m/s^2 > {MAX_RESIDUAL_MPS2}): was the robot still '
            f'in each pose, the stand upright? Repeat the step')
    if max(abs(v) for v in fit['offset_mps2']) > MAX_OFFSET_MPS2:
        raise ImuCalibrationFailed(
            f'offsets {fit["offset_mps2"]} m/s^2 exceed {MAX_OFFSET_MPS2} m/s^2: is the axis '
            f'map right (run polarity first) and the variant the one fitted?')
    for axis in fit['scale_fitted']:
        if abs(fit['scale'][axis] - 1.0) > MAX_SCALE_ERROR:
            raise ImuCalibrationFailed(
                f'the {"xyz"[axis]} axis reads {fit["scale"][axis]:.3f} g per g: more than '
                f'{100 * MAX_SCALE_ERROR:.0f} % off is not a calibration error; is the '
                f'variant the one fitted (imu.variant), and was the robot still?')
    new = calibration.replace(offset_mps2=fit['offset_mps2'], scale=fit['scale'],
                              mounting_pitch_rad=fit['mounting_pitch_rad'])
    return new, fit, _report_lines(readings, fit, stand_up_angle_rad(vehicle))


def _report_lines(readings, fit, design_tilt_rad):
    lines = []
    for reading in readings:
        lines.append(f'pose {reading.pose}: mean {_vec(reading.mean_mps2)} m/s^2 '
                     f'(+- {_vec(reading.sigma_mps2, 4)}, {reading.samples} samples)')
    o, s = fit['offset_mps2'], fit['offset_sigma']
    lines.append('offsets x, y, z: ' + ', '.join(f'{v:+.4f} +- {e:.4f}' for v, e in zip(o, s))
                 + ' m/s^2')
    cells = []
    for axis, name in enumerate('xyz'):
        value = fit['scale'][axis]
        if axis in fit['scale_fitted']:
            cells.append(f'{name} {value:.4f} +- {fit["scale_sigma"][axis]:.4f}')
        else:
            cells.append(f'{name} {value:.4f} (kept: {_scale_needs(axis)})')
    lines.append('scales (reading per g): ' + '; '.join(cells))
    lines.append(f'mounting pitch {math.degrees(fit["mounting_pitch_rad"]):+.3f} +- '
                 f'{math.degrees(fit["pitch_sigma"]):.3f} deg')
    tilts = ', '.join(f'{p} {math.degrees(t):+.3f} +- {math.degrees(e):.3f}' for p, t, e in
                      zip(fit['poses'][1:], fit['tilts_rad'], fit['tilt_sigma']))
    lines.append(f'pose tilts (deg): {tilts} (design roller tilt '
                 f'+-{math.degrees(design_tilt_rad):.3f})')
    lines.append(f'residual {fit["residual_mps2"]:.4f} m/s^2 rms ({fit["dof"]} degrees of '
                 f'freedom); |g| per pose / g: '
                 + ', '.join(f'{v:.4f}' for v in fit['scale_check']))
    return lines


def _scale_needs(axis):
    if axis == 1:
        return 'no pose turns the lateral axis to gravity'
    return 'needs the poses ' + ' and '.join(SCALE_POSES[axis])


def _vec(values, digits=3):
    return '(' + ', '.join(f'{v:+.{digits}f}' for v in values) + ')'
