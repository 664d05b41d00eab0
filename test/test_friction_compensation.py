"""Tests of the slip-aware friction feed-forward (mode 'slip') and the tick dither."""

import pytest

from twowheel_ros.control import controllers
from twowheel_ros.control import friction_compensation
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.model.vehicle import default_vehicle_params

PERIOD = 5e-3
FV = 1.09


def _inp(**kw):
    base = {'ref_l_rad': 0.0, 'ref_r_rad': 0.0, 'ref_l_rate': 0.0, 'ref_r_rate': 0.0,
            'wheel_l_rad': 0.0, 'wheel_r_rad': 0.0, 'wheel_l_rate': 0.0, 'wheel_r_rate': 0.0,
            'tilt_rad': 0.0, 'tilt_rate': 0.0}
    base.update(kw)
    return controllers.ControlInput(**base)


def _controller(**limits):
    base = {'max_volts': 1e3, 'ramp_v_per_s': 1e9, 'friction_volts': FV,
            'friction_ff_mode': 'slip', 'friction_ff_fraction': 0.8,
            'friction_breakaway_fraction': 1.0}
    base.update(limits)
    # Tilt gain only: the law's output is 100 V/rad of tilt, the same on both wheels.
    gains = controllers.ControllerGains(0, 0, 0, 0, 100, 0)
    return controllers.PaperPd(gains, PERIOD, controllers.ControllerLimits(**base))


def test_slip_latch_holds_a_slip_between_its_thresholds():
    latch = friction_compensation.SlipLatch()
    rates = [0.2, 0.35, 0.2, 0.05, -0.2, -0.35, -0.15, 0.15]
    states = [latch.update(w, 0.3, 0.1) for w in rates]
    # Stuck below the on threshold; slipping from it until below the off threshold;
    # a slip that turns ends at once, even above the off threshold.
    assert states == [0, 1, 1, 0, 0, -1, -1, 0]
    latch.reset()
    assert latch.update(0.2, 0.3, 0.1) == 0


def test_slip_feedforward_shares():
    ff = friction_compensation.slip_feedforward_v
    # Slipping the way the law pushes: the slip share in the direction of motion.
    assert ff(1, 0.5, FV, 0.3, 0.8, 1.0) == pytest.approx(0.8 * FV)
    assert ff(-1, -0.01, FV, 0.3, 0.8, 1.0) == pytest.approx(-0.8 * FV)
    # Slipping while the law brakes: nothing, or the brake share in the direction of motion.
    assert ff(1, -0.5, FV, 0.3, 0.8, 1.0) == 0.0
    assert ff(1, -0.5, FV, 0.3, 0.8, 1.0, 0.5) == pytest.approx(0.5 * FV)
    assert ff(-1, 0.5, FV, 0.3, 0.8, 1.0, 0.5) == pytest.approx(-0.5 * FV)
    # Stuck: the breakaway share the way the law pushes, ramped over the band.
    assert ff(0, -0.5, FV, 0.3, 0.8, 1.0) == pytest.approx(-FV)
    assert ff(0, 0.15, FV, 0.3, 0.8, 1.2) == pytest.approx(0.5 * 1.2 * FV)


def test_slip_mode_in_the_law():
    forward = {'wheel_l_rate': 1.0, 'wheel_r_rate': 1.0}
    # Stuck, the law pushes forward by 1 V: the whole breakaway share is added.
    assert _controller().compute(_inp(tilt_rad=0.01), 0.0)[0] == pytest.approx(1.0 + FV)
    # Slipping forward with the law: the slip share only.
    assert _controller().compute(_inp(tilt_rad=0.01, **forward), 0.0)[0] == \
        pytest.approx(1.0 + 0.8 * FV)
    # Slipping forward while the law brakes: the friction brakes too.
    assert _controller().compute(_inp(tilt_rad=-0.01, **forward), 0.0)[0] == \
        pytest.approx(-1.0)
    assert _controller(friction_brake_fraction=0.5).compute(
        _inp(tilt_rad=-0.01, **forward), 0.0)[0] == pytest.approx(-1.0 + 0.5 * FV)
    # Between the thresholds the state decides: a wheel that slipped keeps slipping,
    # one that stuck stays stuck.
    creeping = _inp(tilt_rad=0.01, wheel_l_rate=0.2, wheel_r_rate=0.2)
    ctl = _controller()
    ctl.compute(_inp(tilt_rad=0.01, **forward), 0.0)
    assert ctl.compute(creeping, 0.0)[0] == pytest.approx(1.0 + 0.8 * FV)
    assert _controller().compute(creeping, 0.0)[0] == pytest.approx(1.0 + FV)
    # reset forgets the slip.
    ctl.reset()
    assert ctl.compute(creeping, 0.0)[0] == pytest.approx(1.0 + FV)
    # The relative rate is what slips: wheels turning with the body are stuck.
    with_body = _inp(tilt_rad=0.01, tilt_rate=1.0, **forward)
    assert _controller().compute(with_body, 0.0)[0] == pytest.approx(1.0 + FV)


def test_tick_dither_changes_sign_once_per_md25_tick():
    ctl = _controller(friction_ff_fraction=0.0, friction_breakaway_fraction=0.0,
                      friction_dither_fraction=0.5)
    outs = [ctl.compute(_inp(), 0.0)[0] for _ in range(20)]
    # 25 ms ticks at a 5 ms period: five periods of each sign.
    expected = ([0.5 * FV] * 5 + [-0.5 * FV] * 5) * 2
    assert outs == pytest.approx(expected)
    # The dither does not wind the output stage: without it the law's zero comes back.
    ctl.limits.friction_dither_fraction = 0.0
    assert ctl.compute(_inp(), 0.0)[0] == pytest.approx(0.0)


def test_slip_thresholds_are_checked_together():
    loop = BalanceLoop(default_vehicle_params())
    before = loop.params
    with pytest.raises(ValueError, match='friction_slip_off_rad_s'):
        loop.set_params({'friction_slip_off_rad_s': 0.5})
    assert loop.params == before
    loop.set_params({'friction_slip_on_rad_s': 0.6, 'friction_slip_off_rad_s': 0.5,
                     'friction_ff_mode': 'slip'})
    assert loop.controller.limits.friction_slip_off_rad_s == 0.5
    assert loop.controller.limits.friction_ff_mode == 'slip'


def test_friction_band_sets_where_a_stuck_wheel_gets_the_full_breakaway():
    # Tilt 1 mrad: the law asks 0.1 V; at rest the feed-forward ramps over the band.
    narrow = _controller(friction_ff_mode='drive', friction_ff_fraction=1.0,
                         friction_band_v=0.1)
    wide = _controller(friction_ff_mode='drive', friction_ff_fraction=1.0,
                       friction_band_v=0.3)
    assert narrow.compute(_inp(tilt_rad=1e-3), 0.0)[0] == pytest.approx(0.1 + FV)
    assert wide.compute(_inp(tilt_rad=1e-3), 0.0)[0] == pytest.approx(0.1 + FV / 3.0)


def test_friction_band_and_brake_share_are_loop_parameters_with_their_ranges():
    loop = BalanceLoop(default_vehicle_params())
    loop.set_params({'friction_band_v': 0.1})
    assert loop.params['friction_band_v'] == 0.1
    before = loop.params
    with pytest.raises(ValueError, match='friction_band_v'):
        loop.set_params({'friction_band_v': 0.0})
    assert loop.params == before
    loop.set_params({'friction_brake_fraction': 0.5})
    assert loop.controller.limits.friction_brake_fraction == 0.5
    with pytest.raises(ValueError, match='friction_brake_fraction'):
        loop.set_params({'friction_brake_fraction': -0.1})
