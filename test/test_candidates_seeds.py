"""The rule for a new default in bench/experiments/candidates_seeds.py, on made-up runs."""

import importlib.util
import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
EXPERIMENTS = os.path.join(HERE, '..', 'bench', 'experiments')
# The script imports its sibling settings_seeds.py, as it does when run from there.
sys.path.insert(0, EXPERIMENTS)
SPEC = importlib.util.spec_from_file_location(
    'candidates_seeds', os.path.join(EXPERIMENTS, 'candidates_seeds.py'))
bench = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(bench)
sys.path.remove(EXPERIMENTS)

SEEDS = [0, 1, 2, 3]
# Per seed: a default within every target the defaults meet; the push's misses.
BASE = {'common_rms_deg': 4.0, 'diff_rms_deg': 0.4, 'rms_tilt_deg': 0.4,
        'estimator_rms_deg': 0.12, 'heading_settling_time_s': 0.2,
        'heading_overshoot_pct': 0.0, 'max_tilt_deg': 1.5, 'max_impulse_ns': 0.02,
        'fell': False}


def _runs(label, change=None):
    runs = {}
    for case in bench.CASES:
        for seed in SEEDS:
            run = dict(BASE, common_rms_deg=BASE['common_rms_deg'] + 0.01 * seed)
            run.update((change or {}).get((case, seed), {}))
            runs[bench._run_key(case, label, seed)] = run
    return runs


def _misses(change):
    runs = _runs('defaults')
    runs.update(_runs('v', change))
    return bench.judge(runs, SEEDS, 'v')


def test_the_same_runs_qualify():
    assert _misses({}) == []


def test_a_worse_worst_beyond_the_spread_is_a_miss_though_the_target_is_met():
    misses = _misses({('step', 2): {'heading_overshoot_pct': 3.0}})
    assert [(case, key) for case, key, _ in misses] == [('step', 'heading_overshoot_pct')]
    assert 'worst 3.000 against 0.000' in misses[0][2]


def test_a_lost_target_and_a_fall_are_misses():
    misses = _misses({('sine', seed): {'estimator_rms_deg': 0.16} for seed in SEEDS}
                     | {('payload', 1): {'fell': True}})
    texts = [(case, key, text) for case, key, text in misses]
    assert any(case == 'sine' and 'target 0.15 met by the defaults' in text
               for case, key, text in texts)
    assert ('payload', 'fell', '1 of 4 runs fell') in texts


def test_what_motion_adds_over_the_sine_is_judged_from_both_runs():
    # The sweep wanders 5 deg against the sine's 4: 3 deg added, beyond its 0.5 target.
    misses = _misses({('sweep', seed): {'common_rms_deg': 5.0} for seed in SEEDS})
    assert ('sweep', bench.ADDED_OVER_SINE) in {(case, key) for case, key, _ in misses}


def test_a_push_within_the_bisection_tolerance_is_not_worse_and_missing_runs_fail():
    assert _misses({('push', seed): {'max_impulse_ns': 0.019} for seed in SEEDS}) == []
    runs = _runs('defaults')
    assert all(text == 'runs missing' for _, _, text in bench.judge(runs, SEEDS, 'v'))


def test_what_drive_adds_over_the_lifted_sine_comes_from_that_run():
    runs = _runs('v', {('drive', 0): {'common_rms_deg': 5.0},
                       ('sine_lifted', 0): {'common_rms_deg': 4.8}})
    # Over the sine (4.0): 3 deg; over the sine at drive's stroke (4.8): 1.4 deg.
    over_sine, over_lifted = (bench.setting_values(runs, 'drive', key, 'v', [0])[0]
                              for key in (bench.ADDED_OVER_SINE, bench.ADDED_OVER_LIFTED))
    assert over_sine == pytest.approx(3.0)
    assert over_lifted == pytest.approx(1.4)
    assert bench.ADDED_OVER_LIFTED in bench._case_keys('drive')
    assert bench.ADDED_OVER_LIFTED not in bench._case_keys('sweep')
