"""The main job end to end: twowheel_report runs the graph, records a bag, scores and plots."""

import io
import json
import os
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from twowheel_ros.ros.recording.progress import ProgressBoard
from twowheel_ros.ros.recording.report import lost_samples
from twowheel_ros.ros.recording.run_recorder import _header_stamp_ns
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
    assert '| step | reaches the target orientation' in index
    assert '| step | paper_pd | settles < 2 s |' in index
    assert 'Targets (issue' not in index
    assert os.path.getsize(run_dir / 'plot.png') > 10_000
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['provenance']['command'].startswith('twowheel_report --out')
    assert [(r['scenario'], r['controller']) for r in summary['runs']] == [('step', 'paper_pd')]
    assert summary['runs'][0]['metrics'] == graph
    assert summary['runs'][0]['headless'] == headless
    assert summary['failures'] == []
    assert (out / 'index.html').read_text().startswith('<!DOCTYPE html>')


def test_lost_samples_counts_what_the_recorder_missed():
    # A 100 s run at 200 Hz logs 20001 truth samples, t = 0 to 100 s.
    assert lost_samples(100.0, 20001) == 0
    assert lost_samples(100.0, 18543) == 1458
    assert lost_samples(20.0, 4001) == 0


def test_progress_is_plain_lines_off_a_terminal_and_redrawn_on_one():
    plain = io.StringIO()
    board = ProgressBoard(stream=plain, interactive=False, plain_every_s=25.0)
    board.update('sine_lqr', 'running', 0.0, 100.0, None, 0.0)
    for sim_s in (5.0, 10.0, 24.0):
        board.update('sine_lqr', 'running', sim_s, 100.0, 1.5, sim_s / 1.5)
    board.update('sine_lqr', 'running', 26.0, 100.0, 1.5, 17.3)
    board.update('sine_lqr', 'done', 100.0, 100.0, 1.4, 71.0)
    lines = plain.getvalue().splitlines()
    # The start, one line per 25 simulated seconds, the end; no escape codes.
    assert len(lines) == 3, lines
    assert '\x1b' not in plain.getvalue()
    assert lines[1].startswith('sine_lqr') and '26.0 / 100.0 s simulated' in lines[1]
    assert '1.50x real time' in lines[1]
    assert 'done' in lines[2] and '1.40x real time' in lines[2]

    tty = io.StringIO()
    board = ProgressBoard(stream=tty, interactive=True)
    board.update('step_lqr', 'running', 1.0, 20.0, 1.2, 0.8)
    board.update('step_paper_pd', 'running', 2.0, 20.0, 1.3, 1.5)
    # The second update redraws both lines in place: cursor up over the one drawn.
    assert '\x1b[1F\x1b[J' in tty.getvalue()
    assert tty.getvalue().count('step_lqr') == 2


def test_header_stamp_is_read_from_the_raw_message():
    msg = JointState()
    msg.header.stamp.sec = 12
    msg.header.stamp.nanosec = 345_000_000
    msg.name = ['a']
    msg.position = [1.0]
    assert _header_stamp_ns(serialize_message(msg)) == 12_345_000_000
