"""The runner's command delay, and the balance with two extra periods of it on the rig."""

import pytest

from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios import runner as scenario_runner
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario
from twowheel_ros.scenarios.runner import SimulatorIo

PARAMS = default_vehicle_params()


class _RecordingIo(SimulatorIo):
    """The direct path, recording each command that reaches it."""

    def __init__(self):
        super().__init__(PARAMS, 0, ideal=False)
        self.commands = []

    def command(self, volts_l, volts_r, payload_target_m):
        self.commands.append((volts_l, volts_r, payload_target_m))
        super().command(volts_l, volts_r, payload_target_m)


def _volts_sent(result):
    return list(zip(result.log.column('volts_left'), result.log.column('volts_right')))


@pytest.mark.parametrize('delay', [1, 3])
def test_each_command_reaches_the_plant_delay_periods_late_and_zero_volts_before(delay):
    sc = build_scenario('sine', PARAMS, duration_s=0.5)
    io = _RecordingIo()
    result = run_scenario(sc, PARAMS, 'lqr', plant_io=io, command_delay_periods=delay)
    sent = _volts_sent(result)
    applied = [c[:2] for c in io.commands]
    assert len(applied) == len(sent) - 1
    assert applied[:delay] == [(0.0, 0.0)] * delay
    assert applied[delay:] == [(float(a), float(b)) for a, b in sent[:len(applied) - delay]]
    # The volts change from period to period, so an undelayed path could not match.
    assert applied != [(float(a), float(b)) for a, b in sent[:len(applied)]]


def test_no_delay_applies_each_command_in_its_own_period():
    sc = build_scenario('sine', PARAMS, duration_s=0.5)
    io = _RecordingIo()
    result = run_scenario(sc, PARAMS, 'lqr', plant_io=io)
    sent = [(float(a), float(b)) for a, b in _volts_sent(result)[:-1]]
    assert [c[:2] for c in io.commands] == sent


@pytest.mark.parametrize('bad', [-1, 1.5, 'two'])
def test_a_delay_that_is_not_a_whole_number_of_periods_is_refused(bad):
    sc = build_scenario('sine', PARAMS, duration_s=0.1)
    with pytest.raises((ValueError, TypeError)):
        run_scenario(sc, PARAMS, 'lqr', io='direct', command_delay_periods=bad)


def test_the_cli_refuses_a_negative_delay(capsys):
    with pytest.raises(SystemExit):
        scenario_runner.main(['--scenario', 'sine', '--controller', 'lqr',
                              '--command-delay-periods', '-2'])
    assert 'command-delay-periods' in capsys.readouterr().err


def test_two_extra_periods_of_delay_keep_the_sine_balanced_on_the_rig():
    # A loaded computer adds about 10 ms; the loop is designed for its own period and is
    # not told. Ground-truth scores, realistic sensors through the device emulators.
    sc = build_scenario('sine', PARAMS, duration_s=30.0)
    plain = run_scenario(sc, PARAMS, 'lqr', io='rig', seed=0).metrics
    late = run_scenario(sc, PARAMS, 'lqr', io='rig', seed=0, command_delay_periods=2).metrics
    assert not plain['fell'] and not late['fell']
    assert late['common_rms_deg'] <= 1.5 * plain['common_rms_deg']
    assert late['max_tilt_deg'] < 5.0
