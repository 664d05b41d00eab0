"""
Study: why a payload mass other than the design's throws the robot, on the linear loop.

    .venv/bin/python bench/experiments/bench_payload_mass.py [--scales S ...]

The pitch mode's closed loop (`gain_design.filter_loop_matrix`): the lqr law on the
tilt filter's steady-state estimate, the plant the upright model with the
accelerometer's low-pass; no MD25 ticks, no friction. Prints, per true payload mass
scale (x the vehicle file's), the worst spectral radius per control period over the
bottom, middle and top of the stroke for:

- `nominal`: law and filter designed for the vehicle file's mass;
- `told`: both designed for the true mass (what `payload_mass_kg` does);
- `law_told`, `filter_told`: only the law, or only the filter, designed for it;
- `mass_only`, `gravity_only`: the nominal design on a plant that has only the mass
  matrix, or only the gravity stiffness, of the true mass;

then the frequency of the unstable pole, the filter tunings that might have helped
(each process noise scaled) and a random-walk pitch-torque state added to the filter
(walk rates in N m per sqrt(s)), and the mass range the nominal design keeps stable
(`gain_design.filter_mass_range`); last, what a run-time change costs: the design
(`control_loop.design_for_payload`, made off the loop) and the switch the loop's
thread makes (`BalanceLoop.adopt_payload_design`), best of 5 in this process, with
the control period beside them. Prints one JSON object.
"""

import argparse
import dataclasses
import json
import math
import time

import numpy as np

from twowheel_ros.control import gain_design
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import design_for_payload
from twowheel_ros.control.estimator import EstimatorConfig
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.model import linear_model
from twowheel_ros.model.vehicle import default_vehicle_params

STROKES_M = (0.0, 0.024, 0.048)
TUNINGS = {'tilt_accel_noise': (0.02, 1.0, 5.0), 'wheel_accel_noise': (0.5, 20.0),
           'offset_walk_v': (2.0, 100.0)}
TORQUE_WALKS = (0.01, 0.1, 1.0)


def _filter_model(estimator, q):
    *model, _ = estimator.common_model(q)
    return model


def _torque_state_model(estimator, q, walk):
    """Return the filter's model with a random-walk pitch torque (N m) as a seventh state."""
    _, _, _, h6, r = _filter_model(estimator, q)
    vehicle, cfg = estimator.params, estimator.config
    model = linear_model.upright_model(vehicle, q)
    a4, b4 = model.common.a, model.common.b
    t = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    acc = np.linalg.solve((t.T @ model.mass @ t)[np.ix_([0, 2], [0, 2])], [0.0, 1.0])
    lever = np.array([vehicle.wheel_radius, vehicle.imu_height])
    c_acc = lever @ a4[2:] + np.array([0.0, -vehicle.gravity, 0.0, 0.0])
    w_f = 2.0 * math.pi * cfg.accel_bandwidth_hz
    # [c, theta, c', theta', u_off, f_x, torque]: the filter's own layout plus the torque.
    a = np.zeros((7, 7))
    b = np.zeros((7, 1))
    a[:4, :4] = a4
    a[:4, 4] = b4[:, 0]
    b[:4, 0] = b4[:, 0]
    a[2:4, 6] = acc
    a[5, :4] = w_f * c_acc
    a[5, 4] = b[5, 0] = w_f * float(lever @ b4[2:, 0])
    a[5, 5] = -w_f
    a[5, 6] = w_f * float(lever @ acc)
    phi, gam = linear_model.discretise(a, b, CONTROL_PERIOD_S)
    noise = np.zeros((7, 4))
    noise[2, 0], noise[3, 1] = cfg.wheel_accel_noise, cfg.tilt_accel_noise
    noise[4, 2], noise[6, 3] = cfg.offset_walk_v, walk
    h = np.hstack([h6, np.zeros((2, 1))])
    return phi, gam[:, 0], noise @ noise.T * CONTROL_PERIOD_S, h, r


def _hybrid_mode(nominal, true, q, part):
    a = linear_model.upright_model(nominal, q)
    b = linear_model.upright_model(true, q)
    mass = b.mass if part == 'mass' else a.mass
    stiff = b.stiffness if part == 'gravity' else a.stiffness
    common, _ = linear_model._modal_from_matrices(mass, stiff, a.damping, a.input_matrix)
    return common


def _radius(model_at, plant, gains_at, mode_at=None):
    worst = 0.0
    for q in STROKES_M:
        mode = mode_at(q) if mode_at else linear_model.upright_model(plant, q).common
        loop = gain_design.filter_loop_matrix(
            model_at(q), gain_design.accel_plant(mode, plant), gains_at(q))
        worst = max(worst, gain_design.spectral_radius(loop))
    return worst


def _unstable_pole_hz(model_at, plant, gains_at):
    q = STROKES_M[0]
    loop = gain_design.filter_loop_matrix(
        model_at(q), gain_design.accel_plant(linear_model.upright_model(plant, q).common,
                                             plant), gains_at(q))
    poles = np.linalg.eigvals(loop)
    worst = poles[np.argmax(np.abs(poles))]
    return abs(float(np.angle(worst))) / (2.0 * math.pi * CONTROL_PERIOD_S)


def _change_cost(vehicle, repeats=5):
    loop = BalanceLoop(vehicle)
    design_s, adopt_s = [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        design = design_for_payload(vehicle, vehicle.payload_mass * (0.5 + 0.1 * k),
                                    loop.params, loop.period_s)
        t1 = time.perf_counter()
        loop.adopt_payload_design(design)
        adopt_s.append(time.perf_counter() - t1)
        design_s.append(t1 - t0)
    return {'design_s': min(design_s), 'adopt_ms': 1e3 * min(adopt_s),
            'control_period_ms': 1e3 * loop.period_s}


def main(argv=None):
    """Print the study as one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--scales', type=float, nargs='+',
                        default=[0.3, 0.5, 0.7, 1.0, 1.3, 1.5, 2.0],
                        help='true payload mass scales (x the vehicle file)')
    args = parser.parse_args(argv)
    nominal = default_vehicle_params()
    est_nominal = TiltEstimator(nominal, CONTROL_PERIOD_S)
    law_nominal = gain_design.design_schedule(nominal)
    out = {'vehicle': nominal.source, 'strokes_m': STROKES_M, 'rows': []}
    for scale in args.scales:
        true = nominal.replace(payload_mass=nominal.payload_mass * scale)
        est_true = TiltEstimator(true, CONTROL_PERIOD_S)
        law_true = gain_design.design_schedule(true)
        f_nom = (lambda q: _filter_model(est_nominal, q))
        f_true = (lambda q, e=est_true: _filter_model(e, q))
        row = {'scale': scale,
               'nominal': _radius(f_nom, true, law_nominal.at),
               'told': _radius(f_true, true, law_true.at),
               'law_told': _radius(f_nom, true, law_true.at),
               'filter_told': _radius(f_true, true, law_nominal.at)}
        for part in ('mass', 'gravity'):
            row[f'{part}_only'] = _radius(
                f_nom, true, law_nominal.at,
                lambda q, p=part, t=true: _hybrid_mode(nominal, t, q, p))
        if row['nominal'] >= 1.0:
            row['unstable_pole_hz'] = _unstable_pole_hz(f_nom, true, law_nominal.at)
        out['rows'].append(row)
    tunings = []
    for name, values in TUNINGS.items():
        for value in values:
            cfg = dataclasses.replace(EstimatorConfig(), **{name: value})
            est = TiltEstimator(nominal, CONTROL_PERIOD_S, cfg)
            radii = {}
            for scale in (0.5, 1.0, 1.5):
                true = nominal.replace(payload_mass=nominal.payload_mass * scale)
                radii[scale] = _radius(lambda q, e=est: _filter_model(e, q), true,
                                       law_nominal.at)
            tunings.append({'setting': name, 'value': value, 'radius': radii})
    out['filter_tunings'] = tunings
    torque = []
    for walk in TORQUE_WALKS:
        radii = {}
        for scale in (0.5, 1.0, 1.5):
            true = nominal.replace(payload_mass=nominal.payload_mass * scale)
            radii[scale] = _radius(lambda q, w=walk: _torque_state_model(est_nominal, q, w),
                                   true, law_nominal.at)
        torque.append({'walk_nm_per_sqrt_s': walk, 'radius': radii})
    out['pitch_torque_state'] = torque
    low, high = gain_design.filter_mass_range(nominal, law_nominal, est_nominal)
    out['stable_mass_scales'] = [low, high]
    out['run_time_change'] = _change_cost(nominal)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
