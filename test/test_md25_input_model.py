"""The loop's model of the volts the MD25 applies (control/md25_input_model.py)."""

import pytest

from twowheel_ros.control.md25_input_model import Md25InputModel
from twowheel_ros.devices.md25 import output as md25_output

BATTERY_V = 12.0
PERIOD_S = 0.005


def _byte_volts(volts):
    return md25_output.quantised_volts(volts, BATTERY_V)


def test_small_step_reaches_the_motors_over_six_periods():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    step_v = _byte_volts(0.5)
    shares = [model.period(step_v, -step_v) for _ in range(7)]
    # A uniformly unknown tick phase: 1/10 of the step in the first period, then 1/5
    # in each of four, the last 1/10 in the sixth.
    expected = [0.1, 0.3, 0.5, 0.7, 0.9, 1.0, 1.0]
    for (left, right), fraction in zip(shares, expected):
        assert left == pytest.approx(fraction * step_v)
        assert right == pytest.approx(-fraction * step_v)


def test_large_step_is_held_to_the_ramp():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    per_tick_v = md25_output.speed_to_volts(md25_output.ACCEL_MAX, BATTERY_V)
    volts = [model.period(12.0, 0.0)[0] for _ in range(5)]
    # After one tick interval each phase has ticked once, so the mean is one ramp
    # step (the phase that ticked last counts half of it).
    assert volts[-1] == pytest.approx(0.9 * per_tick_v)
    assert all(b >= a for a, b in zip(volts, volts[1:]))


def test_reset_stops_the_board():
    model = Md25InputModel(PERIOD_S, BATTERY_V)
    for _ in range(20):
        model.period(3.0, 3.0)
    model.reset()
    assert model.period(0.0, 0.0) == (0.0, 0.0)


def test_a_slower_loop_gets_the_same_settled_volts():
    # At 100 Hz a tick does not fall on a whole period; a step still arrives in full
    # and never overshoots.
    model = Md25InputModel(0.01, BATTERY_V)
    step_v = _byte_volts(0.5)
    volts = [model.period(step_v, step_v)[0] for _ in range(6)]
    assert volts[-1] == pytest.approx(step_v)
    assert all(0.0 < v <= step_v + 1e-12 for v in volts)
    assert volts[0] == pytest.approx(0.2 * step_v)


def _board_means(period_s, phase_s, commands):
    """Mean volts per period of one board whose ticks fall at phase_s + k 25 ms."""
    stage = md25_output.Md25OutputStage(md25_output.ACCEL_MAX, quantise=False)
    dt_s = 1e-5
    steps = round(period_s / dt_s)
    tick_steps = round(md25_output.RAMP_TICK_S / dt_s)
    phase_steps = round(phase_s / dt_s)
    means = []
    for k, volts in enumerate(commands):
        stage.set_target(md25_output.volts_to_speed(volts, BATTERY_V, quantise=False))
        total = 0.0
        for i in range(k * steps, (k + 1) * steps):
            if i % tick_steps == phase_steps:
                stage.advance(md25_output.RAMP_TICK_S)
            total += stage.volts(BATTERY_V)
        means.append(total / steps)
    return means


@pytest.mark.parametrize('period_s', [0.005, 0.01, 0.0125, 0.02])
def test_expected_volts_are_exact_over_a_uniform_tick_phase(period_s):
    # Brute force: boards ticking at 100 phases over the interval, integrated at 10 us.
    commands = [_byte_volts(v) for v in (0.5, 0.5, 3.0, -1.0, -1.0, 2.0, 2.0, 2.0, 0.0)]
    boards = [_board_means(period_s, (i + 0.5) * md25_output.RAMP_TICK_S / 100, commands)
              for i in range(100)]
    expected = [sum(b[k] for b in boards) / len(boards) for k in range(len(commands))]
    model = Md25InputModel(period_s, BATTERY_V)
    got = [model.period(v, v)[0] for v in commands]
    assert got == pytest.approx(expected, abs=1e-3)


def test_phases_follow_the_common_step_of_period_and_tick():
    assert Md25InputModel(0.005, BATTERY_V).phases == 5
    assert Md25InputModel(0.01, BATTERY_V).phases == 5
    assert Md25InputModel(0.0125, BATTERY_V).phases == 2
    assert Md25InputModel(0.025, BATTERY_V).phases == 1
    assert Md25InputModel(1.0 / 150.0, BATTERY_V).phases == 25


def test_the_spread_over_the_phases_is_the_models_own_error():
    model = Md25InputModel(0.01, BATTERY_V)
    step_v = _byte_volts(0.5)
    model.period(step_v, step_v)
    # A common step: the phases disagree on how much of it arrived, the wheels agree.
    assert model.common_var_v2 > 0.0 and model.diff_var_v2 == pytest.approx(0.0)
    for _ in range(5):
        model.period(step_v, step_v)
    # Settled: every phase applies the same byte.
    assert model.common_var_v2 == pytest.approx(0.0, abs=1e-20)
    model.period(step_v, -step_v)
    assert model.diff_var_v2 > 0.0


@pytest.mark.parametrize('period_s', [0.005, 0.01, 0.0125, 0.02, 0.025])
def test_the_spread_is_the_variance_over_a_uniform_tick_phase(period_s):
    # The same brute force: the variance of the 100 boards' means in each period, for
    # a common command and a turn on top (left and right differ).
    left = [_byte_volts(v) for v in (0.5, 0.5, 3.0, -1.0, -1.0, 2.0, 2.0, 2.0, 0.0)]
    right = [_byte_volts(v) for v in (0.5, -0.5, 2.0, -1.0, 1.0, 2.0, 4.0, 4.0, 0.0)]
    phases_s = [(i + 0.5) * md25_output.RAMP_TICK_S / 100 for i in range(100)]
    boards_l = [_board_means(period_s, phase, left) for phase in phases_s]
    boards_r = [_board_means(period_s, phase, right) for phase in phases_s]

    def variance(mode):
        values = [[mode(bl[k], br[k]) for bl, br in zip(boards_l, boards_r)]
                  for k in range(len(left))]
        return [sum((v - sum(vs) / len(vs)) ** 2 for v in vs) / len(vs) for vs in values]

    common = variance(lambda vl, vr: 0.5 * (vl + vr))
    diff = variance(lambda vl, vr: 0.5 * (vr - vl))
    model = Md25InputModel(period_s, BATTERY_V)
    got_common, got_diff = [], []
    for vl, vr in zip(left, right):
        model.period(vl, vr)
        got_common.append(model.common_var_v2)
        got_diff.append(model.diff_var_v2)
    assert max(common) > 0.01 and max(diff) > 0.01
    # The 100 boards sample the phase at 0.25 ms: they resolve the variance to about 1 %.
    assert got_common == pytest.approx(common, rel=0.02, abs=1e-5)
    assert got_diff == pytest.approx(diff, rel=0.02, abs=1e-5)
