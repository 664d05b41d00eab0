"""Tests of the headless runner: ordering, determinism, outputs, CLI, push search."""

import json
import math

import numpy as np
import pytest

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import runner as scenario_runner
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import METRIC_KEYS
from twowheel_ros.scenarios.metrics import compute_metrics
from twowheel_ros.scenarios.reference_file import write_reference_csv
from twowheel_ros.scenarios.run_log import read_run_log_csv
from twowheel_ros.scenarios.run_log import RUN_LOG_COLUMNS
from twowheel_ros.scenarios.runner import main
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import run_smallest_push
from twowheel_ros.scenarios.runner import RunResult
from twowheel_ros.scenarios.runner import search_push
from twowheel_ros.scenarios.runner import SimulatorIo
from twowheel_ros.sim.simulator import SimConfig

PARAMS = default_vehicle_params()


def test_same_seed_gives_the_same_run_bit_for_bit_and_another_seed_does_not():
    sc = build_scenario('sine', PARAMS, duration_s=1.0)
    a = run_scenario(sc, PARAMS, 'lqr', 'direct', seed=4).log
    b = run_scenario(sc, PARAMS, 'lqr', 'direct', seed=4).log
    c = run_scenario(sc, PARAMS, 'lqr', 'direct', seed=5).log
    assert len(a) == 201
    for name in RUN_LOG_COLUMNS:
        if name == 'status':
            assert a.column(name) == b.column(name)
        else:
            np.testing.assert_array_equal(a.column(name), b.column(name), err_msg=name)
    assert not np.array_equal(a.column('naive_theta_rad'), c.column('naive_theta_rad'))


class _RecordingIo(SimulatorIo):
    """The ideal path, recording what was applied and when."""

    instances = []

    def __init__(self, params, seed, ideal):
        super().__init__(params, seed, ideal)
        self.commands = []
        self.applied_at_read = []
        _RecordingIo.instances.append(self)

    def read(self, t_s):
        assert self.sim.t_s == pytest.approx(t_s, abs=1e-9)
        self.applied_at_read.append(self.sim.applied_volts)
        return super().read(t_s)

    def command(self, volts_l, volts_r, payload_target_m):
        self.commands.append((volts_l, volts_r))
        super().command(volts_l, volts_r, payload_target_m)


def test_sample_ordering_sensors_at_tk_volts_applied_over_the_next_period(monkeypatch):
    _RecordingIo.instances.clear()
    monkeypatch.setattr(scenario_runner, 'make_io',
                        lambda kind, params, seed, *options: _RecordingIo(
                            params, seed, ideal=True))
    sc = build_scenario('step', PARAMS, duration_s=1.5)
    log = run_scenario(sc, PARAMS, 'lqr', 'ideal', seed=0).log
    (io,) = _RecordingIo.instances
    vl = log.column('volts_left')
    # The volts computed at t_k are what the plant ran on over [t_k, t_k+1].
    assert len(io.commands) == len(log) - 1
    np.testing.assert_array_equal([c[0] for c in io.commands], vl[:-1])
    np.testing.assert_array_equal([a[0] for a in io.applied_at_read[1:]], vl[:-1])
    # Ideal encoders read at t_k are the true relative angle at t_k.
    rel = np.radians(log.column('enc_left_counts'))
    np.testing.assert_allclose(rel, log.column('true_left_rad') - log.column('true_theta_rad'),
                               atol=1e-12)
    np.testing.assert_allclose(log.column('t_s'), np.arange(len(log)) * 5e-3, atol=1e-12)
    # The reference logged is the scenario's step at 1 s.
    ref = log.column('ref_left_rad')
    t = log.column('t_s')
    assert np.all(ref[t < 1.0 - 1e-9] == 0.0)
    np.testing.assert_allclose(ref[t >= 1.0 - 1e-9], math.radians(5.0))


def test_cli_rig_path_writes_metrics_and_a_csv_that_rescores_the_same(tmp_path, capsys):
    out = tmp_path / 'run'
    rc = main(['--scenario', 'step', '--controller', 'lqr', '--seed', '1', '--duration', '2',
               '--out', str(out)])
    assert rc == 0
    assert 'step lqr realistic seed 1' in capsys.readouterr().out
    data = json.loads((out / 'metrics.json').read_text())
    assert list(data)[:len(METRIC_KEYS)] == list(METRIC_KEYS)
    assert data['sensors'] == 'realistic' and data['seed'] == 1 and data['duration_s'] == 2.0
    assert data['max_impulse_ns'] is None and data['payload_max_error_mm'] is None
    assert data['real_time_factor'] > 0.0
    # The better controller holds the realistic robot through the start of the step.
    assert data['fell'] is False
    assert data['max_tilt_deg'] < 5.0
    log = read_run_log_csv(out / 'run.csv')
    assert len(log) == 401
    # Through the real MD25 driver the counts are whole.
    counts = log.column('enc_left_counts')
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    again = compute_metrics(log, build_scenario('step', PARAMS, duration_s=2.0), 'lqr',
                            'realistic', 1, supervisor_tripped=data['fell'] and
                            bool(data.get('trip_reason')))
    for key in METRIC_KEYS:
        if isinstance(again[key], float):
            assert again[key] == pytest.approx(data[key], rel=1e-12, abs=1e-12), key
        else:
            assert again[key] == data[key], key


def test_cli_reference_file_and_ideal_sensors(tmp_path):
    ref = tmp_path / 'turn.csv'
    write_reference_csv(ref, [0.0, 0.5, 1.0], [[0.0, 0.0], [0.0, 0.0], [0.05, -0.05]])
    out = tmp_path / 'file_run'
    rc = main(['--scenario', 'file', '--reference-file', str(ref), '--controller', 'paper_pd',
               '--ideal-sensors', '--out', str(out)])
    assert rc == 0
    data = json.loads((out / 'metrics.json').read_text())
    assert data['scenario'] == 'turn.csv' and data['sensors'] == 'ideal'
    assert data['controller'] == 'paper_pd' and data['duration_s'] == 1.0
    assert data['settling_time_s'] is None
    log = read_run_log_csv(out / 'run.csv')
    assert log.column('ref_left_rad')[-1] == pytest.approx(0.05)


def test_cli_refuses_bad_arguments(tmp_path, capsys):
    for argv in (['--scenario', 'wobble', '--controller', 'lqr'],
                 ['--scenario', 'step', '--controller', 'pid'],
                 ['--scenario', 'file', '--controller', 'lqr'],
                 ['--scenario', 'step', '--controller', 'lqr', '--duration', '-1'],
                 ['--scenario', 'step', '--controller', 'lqr', '--seed', '-3']):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
    bad = tmp_path / 'vehicle.yaml'
    bad.write_text('wheel: {radius: -1}\n')
    capsys.readouterr()
    rc = main(['--scenario', 'step', '--controller', 'lqr', '--vehicle', str(bad),
               '--out', str(tmp_path / 'x')])
    assert rc == 2
    assert 'vehicle.yaml' in capsys.readouterr().err
    ref = tmp_path / 'bad.csv'
    ref.write_text('time_s,left_wheel_joint,right_wheel_joint\n1,0,0\n0,0,0\n')
    rc = main(['--scenario', 'file', '--reference-file', str(ref), '--controller', 'lqr',
               '--out', str(tmp_path / 'y')])
    assert rc == 2
    assert 'bad.csv:3:' in capsys.readouterr().err


def _fake_runner(limit_ns, calls):
    def run(scenario, params, controller, io, seed, loop_config, stop_on_fall=False,
            true_tilt=False):
        impulse = scenario.disturbances[0].impulse_ns
        calls.append(impulse)
        fell = impulse > limit_ns
        metrics = {'fell': fell, 'max_impulse_ns': None if fell else impulse,
                   'recovery_time_s': None if fell else 0.1 * impulse}
        assert stop_on_fall
        return RunResult(scenario, None, metrics, fell, '', 1.0)
    return run


def test_push_search_finds_the_limit_within_tolerance():
    calls = []
    best, tried = search_push(PARAMS, tolerance_ns=0.02, run=_fake_runner(1.37, calls))
    assert best is not None
    assert 1.37 - 0.02 <= best.metrics['max_impulse_ns'] <= 1.37
    assert best.metrics['recovery_time_s'] == pytest.approx(0.1 * best.metrics[
        'max_impulse_ns'])
    assert [c for c, _ in tried] == calls
    assert calls[:3] == [0.5, 1.0, 2.0]
    assert all(fell == (i > 1.37) for i, fell in tried)
    # A robot that cannot take the first impulse: the search goes below it.
    weak, tried = search_push(PARAMS, run=_fake_runner(0.1, []))
    assert tried[0] == (0.5, True)
    assert 0.08 <= weak.metrics['max_impulse_ns'] <= 0.1
    strong, _ = search_push(PARAMS, run=_fake_runner(100.0, []))
    assert strong.metrics['max_impulse_ns'] == 16.0 and strong.metrics['push_search_capped']
    assert best.metrics['push_search_capped'] is False
    hopeless, tried = search_push(PARAMS, tolerance_ns=0.1, run=_fake_runner(-1.0, []))
    assert hopeless is None and all(fell for _, fell in tried)


def test_true_tilt_diagnosis_hands_the_controller_the_true_tilt():
    sc = build_scenario('sine', PARAMS, duration_s=1.0)
    log = run_scenario(sc, PARAMS, 'lqr', 'direct', seed=0, true_tilt=True).log
    np.testing.assert_array_equal(log.column('est_theta_rad'), log.column('true_theta_rad'))
    plain = run_scenario(sc, PARAMS, 'lqr', 'direct', seed=0).log
    assert not np.array_equal(plain.column('est_theta_rad'), plain.column('true_theta_rad'))


def test_a_search_that_survived_nothing_keeps_the_smallest_impulse_run():
    result = run_smallest_push(PARAMS, 'lqr', 'ideal', 0, [(0.5, True), (0.25, True)],
                               duration_s=3.5)
    assert result.scenario.disturbances[0].impulse_ns == pytest.approx(0.25)
    assert result.metrics['max_impulse_ns'] == 0.0
    assert result.metrics['push_impulses_tried_ns'] == [0.5, 0.25]
    assert result.log.column('disturbance_force_n').max() == pytest.approx(2.5)


def test_sim_config_and_initial_tilt_reach_the_simulator():
    # sim_config (direct path only, seed replaced) switches realisms off: without the
    # MD25 ramp and ticks the output follows a command at once.
    config = SimConfig(seed=99, md25_ramp=False)
    io = scenario_runner.make_io('direct', PARAMS, 3, sim_config=config)
    assert io.sim.config.seed == 3 and io.sim.config.md25_ramp is False
    io.command(6.0, 6.0, 0.0)
    assert io.sim.applied_volts[0] > 5.0
    ticked = scenario_runner.make_io('direct', PARAMS, 3)
    ticked.command(6.0, 6.0, 0.0)
    assert ticked.sim.applied_volts[0] < 1.0
    for kind in ('rig', 'ideal'):
        with pytest.raises(ValueError, match='sim_config'):
            scenario_runner.make_io(kind, PARAMS, 0, sim_config=config)
    # initial_tilt_rad starts the body tilted on every path
    for kind in ('direct', 'ideal', 'rig'):
        tilted = scenario_runner.make_io(kind, PARAMS, 0, initial_tilt_rad=0.05)
        assert tilted.true_state().q[2] == pytest.approx(0.05)


def test_cli_set_overrides_a_loop_parameter_and_refuses_a_bad_one(tmp_path, capsys):
    out = tmp_path / 'run'
    argv = ['--scenario', 'step', '--controller', 'lqr', '--io', 'direct', '--duration',
            '1.5', '--out', str(out), '--set', 'friction_ff_fraction=0.8']
    assert main(argv) == 0
    data = json.loads((out / 'metrics.json').read_text())
    assert data['loop_overrides'] == {'friction_ff_fraction': 0.8}
    assert main(argv[:-1] + ['friction_ff_fraction=3']) == 2
    assert 'friction_ff_fraction' in capsys.readouterr().err
    assert main(argv[:-1] + ['no_equals_sign']) == 2
    assert 'NAME=VALUE' in capsys.readouterr().err
    assert main(argv[:-1] + ['controller=paper_pd']) == 2
    assert '--controller' in capsys.readouterr().err
