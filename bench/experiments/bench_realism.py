"""
Benchmark (diagnosis): which part of the realistic plant limits the tracking.

    .venv/bin/python bench/experiments/bench_realism.py [--scenario sine] [--controller lqr]
        [--duration S] [--seeds 0,1] [--jobs N] [--set NAME=VALUE ...]
        [--weight NAME=VALUE ...] [--vehicle FILE] [--out FILE]

Runs one scenario on the direct sensor path (`scenario_runner.run_scenario` with a
`SimConfig`) once per row of REALISMS: every sensor and output-stage realism off but
the accelerometer low-pass (the estimator models it), then each one switched on alone,
then all of them; each row with and without the motors' Coulomb friction (without it
the controller's and the estimator's friction feed-forwards are off as well). It
prints, per row, the mean over the seeds of the tracking RMS (deg, both wheels), the
RMS tilt (deg) and the estimator RMS (deg), and writes them to
`bench/results/bench_realism.json` (the options are those of `study_options`).

In the paper scenarios the wheels turn in opposite directions, so nothing in the
commanded motion excites the pitch: what a row adds to the ideal row is the pitch
rocking that its realism sustains through the estimator and the loop. `--set` changes
a balance loop parameter in every row (for example the filter's process noise,
`estimator_*`), `--weight` an LQR design weight (as `twowheel_gains --weight`), and
`--vehicle` another vehicle file for the simulator, the filter and the gains alike (for
example a different `imu.noise_counts`).
"""

import sys
import time

import study_options  # bench/experiments/study_options.py, next to this script
import study_runs
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.sim.simulator import SimConfig

ALL_OFF = {'md25_ramp': False, 'md25_quantise': False, 'encoder_quantise': False,
           'accel_noise': False, 'accel_quantise': False, 'accel_saturate': False}
# (row name, SimConfig switches turned back on)
REALISMS = (
    ('none (low-pass only)', {}),
    ('accelerometer noise', {'accel_noise': True}),
    ('accelerometer quantisation', {'accel_quantise': True, 'accel_saturate': True}),
    ('MD25 ticks, ramp and bytes', {'md25_ramp': True, 'md25_quantise': True}),
    ('encoder quantisation', {'encoder_quantise': True}),
    ('all (realistic)', dict.fromkeys(ALL_OFF, True)),
)
NO_FRICTION_LOOP = {'friction_ff_fraction': 0.0, 'pd_friction_ff_fraction': 0.0,
                    'diff_friction_ff_fraction': 0.0, 'estimator_friction_feedforward': False}
COLUMNS = (
    ('realism', 'realism on', '{}'),
    ('coulomb', 'Coulomb', '{}'),
    ('fell', 'fell', '{:d}'),
    ('tracking_rms_deg', 'track_rms', '{:.2f}'),
    ('rms_tilt_deg', 'tilt_rms', '{:.2f}'),
    ('estimator_rms_deg', 'est_rms', '{:.3f}'),
)
FOLD = {'fell': 'count', 'tracking_rms_deg': 'mean', 'rms_tilt_deg': 'mean',
        'estimator_rms_deg': 'mean'}


def _run(job):
    study, seed, switches, friction = job
    params = study.vehicle_params()
    config = dict(ALL_OFF)
    config.update(switches)
    sim_config = SimConfig(seed=seed, plant=PlantConfig(motor_coulomb=friction), **config)
    scenario = build_scenario(study.scenarios[0], params, duration_s=study.duration_s)
    loop_config = dict(study.loop_config)
    if not friction:
        loop_config.update(NO_FRICTION_LOOP)
    result = run_scenario(scenario, params, controller=study.controllers[0], io='direct',
                          seed=seed, loop_config=loop_config, sim_config=sim_config)
    return {key: result.metrics[key] for key in FOLD}


def main(argv=None):
    """Run the realism rows, print the table and write the JSON."""
    parser = study_options.study_parser('bench_realism', __doc__.split('\n')[1],
                                        scenarios='sine', duration=20.0, seeds='0,1')
    _, study = study_options.resolve(parser, argv, single=('scenarios', 'controllers'))
    cases = [(name, switches, friction) for friction in (True, False)
             for name, switches in REALISMS]
    started = time.perf_counter()
    runs = study_runs.run_jobs(_run, [(study, seed, switches, friction)
                                      for _, switches, friction in cases
                                      for seed in study.seeds], study.jobs)
    n = len(study.seeds)
    rows = [dict(realism=name, coulomb='on' if friction else 'off',
                 **study_runs.fold_seeds(runs[i * n:(i + 1) * n], FOLD))
            for i, (name, _, friction) in enumerate(cases)]
    changed = ', '.join(study.changes)
    title = (f'{study.scenarios[0]}, {study.controllers[0]}, {study.duration_s:g} s, seeds '
             f'{list(study.seeds)}, direct path{f", with {changed}" if changed else ""}; '
             'means over the seeds (deg)')
    return study_runs.report(study, COLUMNS, rows, title, argv=argv, started=started)


if __name__ == '__main__':
    sys.exit(main())
