"""The result tables in doc/ are what tools/results_tables.py makes of the committed JSON."""

import importlib.util
import json
import os
import shutil

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _tool():
    spec = importlib.util.spec_from_file_location(
        'results_tables', os.path.join(REPO, 'tools', 'results_tables.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PROVENANCE = {'command': 'twowheel_report --out report', 'commit': 'abc123def456',
              'date': '2026-01-02 03:04 UTC',
              'machine': {'cpu': 'Test CPU', 'cores': 2, 'load_average_1min': 1.5}}


def _demo():
    metrics = {'scenario': 'step', 'controller': 'lqr', 'fell': False,
               'settling_time_s': 1.25, 'overshoot_pct': 3.5, 'tracking_rms_deg': 0.4321,
               'max_tilt_deg': 1.19, 'rms_tilt_deg': 0.5, 'estimator_rms_deg': 0.12,
               'energy_j': 12.34}
    headless = dict(metrics, tracking_rms_deg=0.4)
    return {
        'provenance': PROVENANCE, 'jobs': 2, 'seed': 0, 'wall_s': 201.4,
        'runs': [{'scenario': 'step', 'controller': 'lqr', 'metrics': metrics,
                  'headless': headless, 'sim_s': 20.0, 'wall_s': 15.5, 'rtf': 1.31}],
        'paper_claims': [{'scenario': 'step', 'claim': 'reaches the target orientation',
                          'measure': 'settling time (s)', 'controller': 'lqr',
                          'value': 1.25, 'verdict': 'as the paper'}],
        'targets': [{'scenario': 'step', 'controller': 'lqr', 'target': 'settles < 2 s',
                     'value': 1.25, 'verdict': 'met'}],
    }


def _study():
    return {
        'study': 'bench_oracle', 'title': 'sine, lqr, 20 s', 'provenance': dict(
            PROVENANCE, command='.venv/bin/python bench/experiments/bench_oracle.py'),
        'columns': [{'key': 'what', 'header': 'what is true', 'format': '{}'},
                    {'key': 'tracking_rms_deg', 'header': 'track', 'format': '{:.2f}'}],
        'rows': [{'what': 'nothing', 'tracking_rms_deg': 2.4567},
                 {'what': 'true tilt', 'tracking_rms_deg': None}],
        'notes': [], 'tables': [],
    }


def _perf():
    return dict(PROVENANCE, command='.venv/bin/python bench/perf/run_perf.py', benches=[
        {'name': 'bench_md25', 'rc': 0, 'wall_s': 3.2, 'settings': {'cycles': 4000},
         'figures': [{'group': 'I2C', 'name': 'cycle p50', 'value': 13.04, 'unit': 'us'}]}],
        ratios=[{'group': 'lean', 'name': 'lockstep graph / headless runner',
                 'value': 0.1234, 'unit': 'ratio'}])


def _fixture_repo(tmp_path):
    data = tmp_path / 'doc' / 'data'
    data.mkdir(parents=True)
    for name, content in (('demo.json', _demo()), ('bench_oracle.json', _study()),
                          ('perf.json', _perf())):
        (data / name).write_text(json.dumps(content))
    return tmp_path


def test_the_committed_tables_are_those_of_the_committed_json(tmp_path):
    if not os.path.isdir(os.path.join(REPO, 'doc', 'data')):
        raise AssertionError('doc/data/ (the JSON behind the result tables) is missing')
    # The generator reads the copy, so the check cannot touch the checkout.
    shutil.copytree(os.path.join(REPO, 'doc'), tmp_path / 'doc')
    assert _tool().main(['--check', '--repo', str(tmp_path)]) == 0


def test_tables_carry_the_figures_the_command_and_the_commit(tmp_path):
    repo = _fixture_repo(tmp_path)
    tool = _tool()
    assert tool.main(['--repo', str(repo)]) == 0
    results = (repo / 'doc' / 'results.md').read_text()
    assert '| step | lqr | graph | no | 1.25 | 3.5 | 0.432 | 1.19 | 0.5 | 0.12 | 12.3 |' \
        in results
    assert '| step | lqr | headless | no | 1.25 | 3.5 | 0.4 |' in results
    assert '| step | lqr | settles < 2 s | 1.25 | met |' in results
    assert '| nothing | 2.46 |' in results and '| true tilt | - |' in results
    assert 'at commit `abc123def456`' in results
    assert '`twowheel_report --out report`' in results
    performance = (repo / 'doc' / 'performance.md').read_text()
    assert '| I2C | cycle p50 | 13 | us |' in performance
    assert '| lean | lockstep graph / headless runner | 0.123 | ratio |' in performance
    assert '`.venv/bin/python bench/perf/run_perf.py`' in performance


def test_prose_around_the_tables_stays_and_a_stale_table_is_found(tmp_path):
    repo = _fixture_repo(tmp_path)
    tool = _tool()
    tool.main(['--repo', str(repo)])
    doc = repo / 'doc' / 'results.md'
    doc.write_text(doc.read_text().replace('# Results', '# Results\n\nA word of prose.'))
    assert tool.main(['--check', '--repo', str(repo)]) == 0
    demo = _demo()
    demo['runs'][0]['metrics']['max_tilt_deg'] = 2.5
    (repo / 'doc' / 'data' / 'demo.json').write_text(json.dumps(demo))
    assert tool.main(['--check', '--repo', str(repo)]) == 1
    assert tool.main(['--repo', str(repo)]) == 0
    text = doc.read_text()
    assert 'A word of prose.' in text
    assert '| step | lqr | graph | no | 1.25 | 3.5 | 0.432 | 2.5 |' in text
    assert tool.main(['--check', '--repo', str(repo)]) == 0


def test_the_cpu_table_puts_each_robot_graph_beside_its_ros_floor():
    def run(pct, ms):
        return {'total_cpu_pct_at_rate': pct, 'total_ms_per_period': ms,
                'control_steps_per_s': 200.0,
                'processes': {'composed': {'own_pct': pct / 2.0}}}

    data = {'command': 'bench/perf/bench_cpu_graph.py', 'commit': 'abc123', 'cpu_count': 2,
            'baseline': 'def456',
            'results': {'robot-composed': run(20.0, 1.0),
                        'baseline-robot-composed': run(24.0, 1.2),
                        'sim-composed': run(25.0, 1.25)},
            'floor_ratios': {'robot-composed': {'floor': 'floor-robot-composed',
                                                'floor_cpu_pct_at_rate': 5.0,
                                                'floor_ms_per_period': 0.25,
                                                'ratio_at_rate': 4.0},
                             'baseline-robot-composed': {'ratio_at_rate': 4.8}}}
    lines = _tool().cpu_graph_tables(data, 'doc/data/cpu_graph.json')['cpu-graph'][1]
    rows = [line for line in lines if line.startswith('| robot, composed')
            or line.startswith('| sim, composed')]
    assert rows == ['| robot, composed | 24 | 20 | 1 | 10 | 5 | 0.25 | 4.8 | 4 | 200 | 20 |',
                    '| sim, composed | - | 25 | 1.25 | 12.5 | - | - | - | - | 200 | - |']


def test_one_core_tables_give_the_causes_beside_the_probe():
    traced = {'jitter_p50_s': 1e-4, 'jitter_p99_s': 5e-4, 'jitter_max_s': 9e-3,
              'missed_deadlines': 3, 'steps': 11990, 'expected_steps': 12000,
              'graph_cpu_pct': 22.0, 'load_average_start': 5.0, 'load_average_end': 6.0,
              'trace_missed_deadlines': 3,
              'missed_by_cause': {'core taken': 2, 'gc': 0, 'graph work': 1},
              'probe': {'late_over_2_5_ms': 7, 'late_total_s': 0.05}, 'core_steal_s': 0.06}
    probe = {'steps': 0, 'probe': {'late_over_2_5_ms': 4, 'late_total_s': 0.02},
             'core_steal_s': 0.02}
    data = {'command': 'bench/perf/bench_one_core.py', 'commit': 'abc123', 'cpu_count': 2,
            'results': {'composed-rt': traced, 'probe': probe}}
    tables = _tool().one_core_tables(data, 'doc/data/one_core.json')
    jitter = '\n'.join(tables['one-core'][1])
    assert '| composed-rt | 0.1 | 0.5 | 9 | 3 | 11990 of 12000 | 22 | 5 to 6 |' in jitter
    # The loop's own trace, where there is one, over what the observer received.
    traced['trace_jitter'] = dict(traced, jitter_max_s=7e-3, steps=11995)
    jitter = '\n'.join(_tool().one_core_tables(data, 'x')['one-core'][1])
    assert '| composed-rt | 0.1 | 0.5 | 7 | 3 | 11995 of 12000 | 22 | 5 to 6 |' in jitter
    assert '| probe |' not in jitter
    causes = '\n'.join(tables['one-core-causes'][1])
    # Only the causes some run met get a column.
    assert '| configuration | missed (loop trace) | core taken | graph work |' in causes
    assert '| composed-rt | 3 | 2 | 1 | 7 | 0.05 | 0.06 |' in causes
    assert '| probe | - | - | - | 4 | 0.02 | 0.02 |' in causes
