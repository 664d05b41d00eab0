"""
Benchmark (diagnosis): which estimate limits the tracking, by handing the loop the truth.

    .venv/bin/python bench/experiments/bench_oracle.py [--scenario sine] [--duration S]
        [--seeds 0,1] [--io direct|rig] [--jobs N] [--set NAME=VALUE ...]
        [--weight NAME=VALUE ...] [--vehicle FILE] [--out FILE]

Runs `lqr` on the realistic plant once per row of ROWS. A row replaces some of the
estimates the controller gets with the simulator's ground truth (the tilt and its
rate; the absolute wheel angles and rates), or gives the tilt filter itself a true
input it otherwise models (the volts the MD25 really applied over the period, where
the loop knows only its command; the relative wheel rates its Coulomb friction model
decides stick or slip from). It prints, per row, the mean over the seeds of the
tracking RMS (deg, both wheels) split into its common (pitch) and differential (yaw)
parts, the filter's own tilt error (deg RMS, whatever the controller got) and the
largest tilt (deg), and writes them to `bench/results/bench_oracle.json` (the
options are those of `study_options`).

The truth is injected by wrapping `TiltEstimator.update` (and, for the friction row,
`TiltEstimator._friction_inputs`) in this process only: a diagnosis, never a score.
"""

import dataclasses
import math
import sys
import time

import numpy as np
import study_options  # bench/experiments/study_options.py, next to this script
import study_runs
from twowheel_ros.control import estimator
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


COLUMNS = (
    ('what', 'what is true', '{}'),
    ('fell', 'fell', '{:d}'),
    ('tracking_rms_deg', 'track', '{:.2f}'),
    ('common_rms_deg', 'common', '{:.2f}'),
    ('yaw_rms_deg', 'yaw', '{:.2f}'),
    ('filter_error_deg', 'filter_err', '{:.3f}'),
    ('max_tilt_deg', 'tilt_max', '{:.2f}'),
)
FOLD = {'fell': 'count', 'tracking_rms_deg': 'mean', 'common_rms_deg': 'mean',
        'yaw_rms_deg': 'mean', 'filter_error_deg': 'mean', 'max_tilt_deg': 'max'}


def _run(job):
    study, seed, what = job
    scenario_runner.make_io = _make_io
    estimator.TiltEstimator.update = _update
    estimator.TiltEstimator._friction_inputs = _friction_inputs
    _STATE.update(what=what, errors=[])
    params = study.vehicle_params()
    scenario = build_scenario(study.scenarios[0], params, duration_s=study.duration_s)
    result = scenario_runner.run_scenario(scenario, params, controller='lqr', io=study.io,
                                          seed=seed, loop_config=study.loop_config)
    log = result.log
    after = log.column('t_s') > 1.0
    err_l = np.degrees(log.column('ref_left_rad') - log.column('true_left_rad'))[after]
    err_r = np.degrees(log.column('ref_right_rad') - log.column('true_right_rad'))[after]
    period = scenario_runner.CONTROL_PERIOD_S
    own = np.degrees(np.array(_STATE['errors'][int(round(1.0 / period)):]))
    m = result.metrics
    return {'fell': m['fell'], 'tracking_rms_deg': m['tracking_rms_deg'],
            'common_rms_deg': _rms(0.5 * (err_l + err_r)),
            'yaw_rms_deg': _rms(0.5 * (err_r - err_l)), 'filter_error_deg': _rms(own),
            'max_tilt_deg': m['max_tilt_deg']}


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def main(argv=None):
    """Run the rows, print the table and write the JSON."""
    parser = study_options.study_parser('bench_oracle', __doc__.split('\n')[1],
                                        scenarios='sine', duration=20.0, seeds='0,1',
                                        io='direct')
    _, study = study_options.resolve(parser, argv, single=('scenarios',))
    if study.controllers != ('lqr',):
        parser.error('--controllers: this study runs lqr only')
    started = time.perf_counter()
    # One fresh process per run: the wrappers read process-global state.
    runs = study_runs.run_jobs(_run, [(study, seed, what) for _, what in ROWS
                                      for seed in study.seeds], study.jobs,
                               fresh_process=True)
    n = len(study.seeds)
    rows = [dict(what=name, **study_runs.fold_seeds(runs[i * n:(i + 1) * n], FOLD))
            for i, (name, _) in enumerate(ROWS)]
    changed = ', '.join(study.changes)
    title = (f'{study.scenarios[0]}, lqr, realistic, {study.duration_s:g} s, seeds '
             f'{list(study.seeds)}, {study.io} path{f", with {changed}" if changed else ""};'
             ' means over the seeds (deg), tilt_max the largest')
    return study_runs.report(study, COLUMNS, rows, title, argv=argv, started=started)


if __name__ == '__main__':
    sys.exit(main())
