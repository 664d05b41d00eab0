"""The control-rate study's rule (bench/perf/bench_control_rate.py), on made-up figures."""

import importlib.util
import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = importlib.util.spec_from_file_location(
    'bench_control_rate', os.path.join(HERE, '..', 'bench', 'perf', 'bench_control_rate.py'))
bench = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(bench)


def _figures(**values):
    out = dict.fromkeys(bench.FIGURES)
    out.update(values)
    out.setdefault('fell', False)
    return out


def test_a_rate_within_ten_percent_and_the_slack_meets_the_rule():
    runs = {'sine': {100.0: _figures(rms_tilt_deg=0.54), 200.0: _figures(rms_tilt_deg=0.45)}}
    verdicts = bench.judge(runs, [100.0, 200.0])
    # 0.45 x 1.1 + 0.05 = 0.545.
    assert verdicts[100.0] == (True, [])
    assert verdicts[200.0] == (True, [])


def test_a_worse_figure_or_a_fall_misses_the_rule():
    runs = {'sine': {100.0: _figures(rms_tilt_deg=0.55), 200.0: _figures(rms_tilt_deg=0.45)},
            'step': {100.0: _figures(fell=True), 200.0: _figures()}}
    meets, reasons = bench.judge(runs, [100.0, 200.0])[100.0]
    assert not meets
    assert any(r.startswith('sine rms_tilt_deg') for r in reasons)
    assert 'step: fell' in reasons


def test_seed_mean_averages_and_a_fall_at_any_seed_counts():
    mean = bench.seed_mean([_figures(rms_tilt_deg=0.4, settling_time_s=1.0),
                            _figures(rms_tilt_deg=0.6, fell=True)])
    assert mean['rms_tilt_deg'] == pytest.approx(0.5)
    # A figure missing at one seed is missing for the rate.
    assert mean['settling_time_s'] is None
    assert mean['fell'] is True


def test_physics_step_divides_every_period():
    for period_s in (0.005, 0.01, 0.0125, 0.02):
        dt_s = bench.physics_dt_s(period_s)
        assert dt_s <= 1e-3 + 1e-15
        assert period_s / dt_s == pytest.approx(round(period_s / dt_s))
    assert bench.physics_dt_s(0.01) == pytest.approx(1e-3)
