"""The main job end to end: twowheel_report runs the graph, records a bag, scores and plots."""

import json
import os
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages

from twowheel_ros.ros.recording.report import lost_samples
from twowheel_ros.scenarios.run_log import read_run_log_csv


def test_report_runs_the_graph_and_writes_scored_recorded_runs(tmp_path, ros_env):
    out = tmp_path / 'report'
    proc = subprocess.run(
        [sys.executable, '-m', 'twowheel_ros.ros.recording.report', '--out', str(out),
         '--scenarios', 'step', '--controllers', 'paper_pd', '--duration', '2.0',
         '--wall-timeout', '60'],
        env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run_dir = out / 'step_paper_pd'

    graph = json.loads((run_dir / 'metrics.json').read_text())
    headless = json.loads((run_dir / 'headless' / 'metrics.json').read_text())
    for result in (graph, headless):
        assert result['scenario'] == 'step'
        assert result['controller'] == 'paper_pd'
        assert result['duration_s'] == 2.0
    # The graph's totals came through sim/totals, not a default.
    assert graph['energy_j'] is not None and graph['energy_j'] > 0.0
    assert graph['roller_contact_s'] == 0.0
    assert graph['fell'] is False

    log = read_run_log_csv(run_dir / 'graph.csv')
    t = log.column('t_s')
    # 200 Hz samples from t = 0 to the 2 s end, every one with ground truth.
    assert t[0] == 0.0 and abs(t[-1] - 2.0) < 1e-6
    assert len(log) == 401
    for name in ('true_theta_rad', 'est_theta_rad', 'volts_left', 'energy_j'):
        column = log.column(name)
        assert not any(v != v for v in column), name

    topics = {}
    for message in read_ros2_messages(str(run_dir / 'run.mcap')):
        topics[message.channel.topic] = topics.get(message.channel.topic, 0) + 1
    assert topics.get('/sim/state', 0) >= 400
    assert topics.get('/wheel_cmd', 0) >= 400
    assert topics.get('/imu/data', 0) > 0

    index = (out / 'index.md').read_text()
    assert '| step | paper_pd | graph |' in index and '| step | paper_pd | headless |' in index
    assert os.path.getsize(run_dir / 'plot.png') > 10_000
    assert (out / 'index.html').read_text().startswith('<!DOCTYPE html>')


def test_lost_samples_counts_what_the_recorder_missed():
    # A 100 s run at 200 Hz logs 20001 truth samples, t = 0 to 100 s.
    assert lost_samples(100.0, 20001) == 0
    assert lost_samples(100.0, 18543) == 1458
    assert lost_samples(20.0, 4001) == 0
