"""
Benchmark (diagnosis): the wheel tracking error split into its yaw and pitch modes.

    .venv/bin/python bench/experiments/bench_yaw.py [--scenarios step,staged,sine]
        [--controller lqr] [--sensors realistic|ideal] [--io rig|direct]
        [--seeds 0,1,2,3] [--duration S] [--set NAME=VALUE ...]
        [--weight NAME=VALUE ...] [--vehicle FILE] [--jobs N] [--out FILE]

Runs each scenario with `scenario_runner.run_scenario` and prints, per run, the
headline tracking RMS (deg, mean of both wheels, as metrics.json) and the RMS after the
first second of the differential (yaw) part (e_R - e_L) / 2 and the common (pitch) part
(e_R + e_L) / 2 of the absolute wheel-angle errors from the simulator's truth, then the
means over the seeds, and writes both to `bench/results/bench_yaw.json` (the options
are those of `study_options`). The yaw integral of `lqr` acts on the first; the
pitch rocking is the second.
"""

import sys
import time

import numpy as np
import study_options  # bench/experiments/study_options.py, next to this script
import study_runs
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario

COLUMNS = (
    ('scenario', 'scenario', '{}'),
    ('seed', 'seed', '{}'),
    ('fell', 'fell', '{}'),
    ('tracking_rms_deg', 'track_deg', '{:.3f}'),
    ('yaw_rms_deg', 'yaw_deg', '{:.3f}'),
    ('pitch_rms_deg', 'pitch_deg', '{:.3f}'),
    ('max_tilt_deg', 'tilt_max', '{:.2f}'),
)
FOLD = {'fell': 'count', 'tracking_rms_deg': 'mean', 'yaw_rms_deg': 'mean',
        'pitch_rms_deg': 'mean', 'max_tilt_deg': 'mean'}


def mode_errors_deg(log):
    """Return (yaw rms, pitch rms) in deg of a RunLog's wheel errors after t = 1 s."""
    # true_*_rad are the absolute wheel angles, the ones metrics.tracking_rms_deg scores.
    t = log.column('t_s')
    e_l = log.column('ref_left_rad') - log.column('true_left_rad')
    e_r = log.column('ref_right_rad') - log.column('true_right_rad')
    keep = t >= 1.0
    yaw = 0.5 * (e_r - e_l)[keep]
    pitch = 0.5 * (e_r + e_l)[keep]
    return (float(np.degrees(np.sqrt(np.mean(yaw ** 2)))),
            float(np.degrees(np.sqrt(np.mean(pitch ** 2)))))


def _run(job):
    study, name, seed = job
    params = study.vehicle_params()
    scenario = build_scenario(name, params, duration_s=study.duration_s)
    result = run_scenario(scenario, params, study.controllers[0], study.path(study.sensors[0]),
                          seed, loop_config=study.loop_config)
    m = result.metrics
    yaw, pitch = mode_errors_deg(result.log)
    return {'scenario': name, 'seed': seed, 'fell': m['fell'],
            'tracking_rms_deg': m['tracking_rms_deg'], 'yaw_rms_deg': yaw,
            'pitch_rms_deg': pitch, 'max_tilt_deg': m['max_tilt_deg']}


def main(argv=None):
    """Run the scenarios, print the split errors and write the JSON."""
    parser = study_options.study_parser('bench_yaw', __doc__.strip().splitlines()[0],
                                        scenarios='step,staged,sine,drive,combined',
                                        seeds='0,1,2,3')
    _, study = study_options.resolve(parser, argv, single=('controllers', 'sensors'))
    started = time.perf_counter()
    runs = study_runs.run_jobs(_run, [(study, name, seed) for name in study.scenarios
                                      for seed in study.seeds], study.jobs)
    rows = []
    n = len(study.seeds)
    for i, name in enumerate(study.scenarios):
        group = runs[i * n:(i + 1) * n]
        rows += group + [dict(scenario=name, seed='mean', **study_runs.fold_seeds(group, FOLD))]
    title = (f'{study.controllers[0]}, {study.sensors[0]} sensors, '
             f'{study.path(study.sensors[0])} path, seeds {list(study.seeds)}: the wheel '
             'tracking error split into its yaw and pitch parts (deg RMS after 1 s)')
    return study_runs.report(study, COLUMNS, rows, title, argv=argv, started=started)


if __name__ == '__main__':
    sys.exit(main())
