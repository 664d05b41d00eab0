"""
Benchmark (diagnosis): which estimate limits the tracking, by handing the loop the truth.

    .venv/bin/python bench/experiments/bench_oracle.py [--scenario sine] [--duration S]
        [--seeds 0,1] [--io direct|rig] [--jobs N]

Runs `lqr` on the realistic plant once per row of ROWS. A row replaces some of the
estimates the controller gets with the simulator's ground truth (the tilt and its
rate; the absolute wheel angles and rates), or gives the tilt filter itself a true
input it otherwise models (the volts the MD25 really applied over the period, where
the loop knows only its command; the relative wheel rates its Coulomb friction model
decides stick or slip from). It prints, per row, the mean over the seeds of the
tracking RMS (deg, both wheels) split into its common (pitch) and differential (yaw)
parts, the filter's own tilt error (deg RMS, whatever the controller got) and the
largest tilt (deg).

The truth is injected by wrapping `TiltEstimator.update` (and, for the friction row,
`TiltEstimator._friction_inputs`) in this process only: a diagnosis, never a score.
"""

import argparse
import dataclasses
import math
import multiprocessing
import sys
import time

import numpy as np

from twowheel_ros.control import estimator
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import runner as scenario_runner
from twowheel_ros.scenarios.catalogue import build_scenario

# (row name, what is true): 'tilt' and 'wheels' go to the controller ('relative': the
# filter's relative wheel angles and rates on the true tilt); 'volts' and 'friction' to
# the tilt filter.
ROWS = (
    ('realistic (nothing true)', ()),
    ('controller: true tilt', ('tilt',)),
    ('controller: true tilt, filter wheels', ('tilt', 'relative')),
    ('controller: true wheels', ('wheels',)),
    ('controller: true tilt + wheels', ('tilt', 'wheels')),
    ('filter: true applied volts', ('volts',)),
    ('filter: true friction rates', ('friction',)),
    ('filter: both of those', ('volts', 'friction')),
)

_STATE = {'io': None, 'what': (), 'errors': []}
_ORIGINAL_UPDATE = estimator.TiltEstimator.update
_ORIGINAL_FRICTION = estimator.TiltEstimator._friction_inputs
_ORIGINAL_MAKE_IO = scenario_runner.make_io


def _simulator(io):
    return io.sim if hasattr(io, 'sim') else io.rig.simulator


def _make_io(*args, **kwargs):
    io = _ORIGINAL_MAKE_IO(*args, **kwargs)
    _STATE['io'] = io
    return io


def _update(self, accel_xz, wheel_rel_rad, applied_volts, payload_q_m):
    what = _STATE['what']
    io = _STATE['io']
    if 'volts' in what:
        # The volts of the simulator's last physics step: the MD25 changes them only on
        # its 25 ms ticks, which fall on control-period boundaries in the simulator.
        applied_volts = _simulator(io).applied_volts
    est = _ORIGINAL_UPDATE(self, accel_xz, wheel_rel_rad, applied_volts, payload_q_m)
    truth = io.true_state()
    _STATE['errors'].append(est.theta_rad - truth.q[2])
    changes = {}
    if 'tilt' in what:
        changes.update(theta_rad=truth.q[2], rate_rad_s=truth.qd[2])
    if 'relative' in what:
        # The filter's wheel angles relative to the body on the true tilt: what a
        # perfect tilt sensor with these encoders would give.
        shift = truth.q[2] - est.theta_rad
        rate_shift = truth.qd[2] - est.rate_rad_s
        changes.update(wheel_l_rad=est.wheel_l_rad + shift, wheel_r_rad=est.wheel_r_rad + shift,
                       wheel_l_rate=est.wheel_l_rate + rate_shift,
                       wheel_r_rate=est.wheel_r_rate + rate_shift)
    if 'wheels' in what:
        changes.update(wheel_l_rad=truth.q[0], wheel_r_rad=truth.q[1],
                       wheel_l_rate=truth.qd[0], wheel_r_rate=truth.qd[1])
    return dataclasses.replace(est, **changes) if changes else est


def _friction_inputs(self, volts, q):
    if 'friction' not in _STATE['what']:
        return _ORIGINAL_FRICTION(self, volts, q)
    truth = _STATE['io'].true_state()
    saved = (self._kc.x.copy(), self._kd.x.copy())
    # The friction model reads the common and differential rates from the filter state.
    self._kc.x[2] = 0.5 * (truth.qd[0] + truth.qd[1])
    self._kc.x[3] = truth.qd[2]
    self._kd.x[1] = 0.5 * (truth.qd[1] - truth.qd[0])
    try:
        return _ORIGINAL_FRICTION(self, volts, q)
    finally:
        self._kc.x, self._kd.x = saved


def _run(job):
    scenario_name, duration, seed, io, what = job
    scenario_runner.make_io = _make_io
    estimator.TiltEstimator.update = _update
    estimator.TiltEstimator._friction_inputs = _friction_inputs
    _STATE.update(what=what, errors=[])
    params = default_vehicle_params()
    scenario = build_scenario(scenario_name, params, duration_s=duration)
    result = scenario_runner.run_scenario(scenario, params, controller='lqr', io=io, seed=seed)
    log = result.log
    after = log.column('t_s') > 1.0
    err_l = np.degrees(log.column('ref_left_rad') - log.column('true_left_rad'))[after]
    err_r = np.degrees(log.column('ref_right_rad') - log.column('true_right_rad'))[after]
    period = scenario_runner.CONTROL_PERIOD_S
    own = np.degrees(np.array(_STATE['errors'][int(round(1.0 / period)):]))
    m = result.metrics
    return (m['fell'], m['tracking_rms_deg'], _rms(0.5 * (err_l + err_r)),
            _rms(0.5 * (err_r - err_l)), _rms(own), m['max_tilt_deg'])


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def main(argv=None):
    """Run the rows and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default='sine')
    parser.add_argument('--duration', type=float, default=20.0, help='run length, s')
    parser.add_argument('--seeds', default='0,1', help='comma-separated simulator seeds')
    parser.add_argument('--io', choices=('direct', 'rig'), default='direct')
    parser.add_argument('--jobs', type=int, default=2)
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(',') if s.strip()]
    jobs = [(args.scenario, args.duration, seed, args.io, what)
            for _, what in ROWS for seed in seeds]
    wall0 = time.perf_counter()
    # One fresh process per run: the wrappers read process-global state.
    with multiprocessing.Pool(max(1, args.jobs), maxtasksperchild=1) as pool:
        results = pool.map(_run, jobs)
    print(f'{args.scenario}, lqr, realistic, {args.duration:g} s, seeds {seeds}, '
          f'{args.io} path; means over the seeds (deg)')
    print(f'{"what is true":32s} {"fell":>4s} {"track":>7s} {"common":>7s} {"yaw":>6s} '
          f'{"filter_err":>10s} {"tilt_max":>8s}')
    for i, (name, _) in enumerate(ROWS):
        rows = results[i * len(seeds):(i + 1) * len(seeds)]
        cols = np.array([r[1:] for r in rows], dtype=float)
        mean = cols.mean(axis=0)
        print(f'{name:32s} {sum(r[0] for r in rows):4d} {mean[0]:7.2f} {mean[1]:7.2f} '
              f'{mean[2]:6.2f} {mean[3]:10.3f} {cols[:, 4].max():8.2f}')
    print(f'wall {time.perf_counter() - wall0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
