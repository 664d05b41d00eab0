"""The model's feedforward for forward motion: its series, and the linear plant it carries."""

import numpy as np
import pytest

from twowheel_ros.control import gain_design
from twowheel_ros.model import linear_model
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.runner import run_scenario

PARAMS = default_vehicle_params()


def _exact_ratios(mode, s):
    """Return theta / c and V / c of the mode at the complex frequency s."""
    g = np.linalg.solve(s * np.eye(4) - mode.a, mode.b[:, 0])
    return g[1] / g[0], 1.0 / g[0]


@pytest.mark.parametrize('q_m', [0.0, 0.048])
def test_the_series_is_the_modes_exact_lean_and_volts_at_low_frequency(q_m):
    mode = linear_model.upright_model(PARAMS, q_m).common
    tilt, volts = gain_design.motion_feedforward_common(mode)
    rate_tilt, rate_volts = gain_design.steady_state_common(mode)
    for w in (0.3, 1.0):
        s = 1j * w
        powers = np.array([s ** n for n in gain_design.FEEDFORWARD_ORDERS])
        exact_tilt, exact_volts = _exact_ratios(mode, s)
        # Truncated after the fourth order: relative to the leading term (the lean's
        # second order, the volts' first) the rest is of order (w / 6 rad/s)^4.
        tol = 2.0 * (w / 6.0) ** 4
        assert abs(rate_tilt * s + tilt @ powers - exact_tilt) < tol * abs(exact_tilt)
        assert abs(rate_volts * s + volts @ powers - exact_volts) < tol * abs(exact_volts)


def test_its_acceleration_term_is_the_one_that_holds_the_tilt_still():
    mode = linear_model.upright_model(PARAMS, 0.02).common
    tilt, volts = gain_design.motion_feedforward_common(mode)
    assert (tilt[0], volts[0]) == pytest.approx(gain_design.accel_feedforward_common(mode))


def _sweep_common_rms_deg(fraction):
    # Ideal sensors and a vehicle without Coulomb friction: what is left is the linear
    # feedforward's.
    params = PARAMS.replace(motor_coulomb_friction=0.0)
    sc = build_scenario('sweep', params)
    return run_scenario(sc, params, 'lqr', io='ideal',
                        loop_config={'accel_ff_fraction': fraction}).metrics['common_rms_deg']


def test_the_feedforward_carries_the_common_mode_along_a_forward_sweep():
    without = _sweep_common_rms_deg(0.0)
    with_ff = _sweep_common_rms_deg(1.0)
    assert with_ff < 0.25 * without
    assert with_ff < 1.0


def _step_references(shape):
    from twowheel_ros.control.control_loop import BalanceLoop
    from twowheel_ros.control.control_loop import Measurement
    loop = BalanceLoop(PARAMS, {'shape_reference_steps': shape})
    # A 5 deg turn as a repeated knot at 0.1 s.
    a = np.radians(5.0)
    loop.set_trajectory([0.0, 0.1, 0.1, 3.0], [[0, 0], [0, 0], [-a, a], [-a, a]],
                        start_time_s=0.0)
    loop.enable(True)
    refs = []
    for k in range(400):
        still = Measurement(wheel_rel_rad=(0.0, 0.0), accel_mps2=(0.0, 0.0, 9.81),
                            payload_q_m=0.0)
        out = loop.step(k * 0.005, still)
        refs.append((out.status['ref_l_rad'], out.status['ref_r_rad']))
    return loop, np.array(refs)


def test_a_shaped_step_is_closed_within_the_acceleration_limits_and_arrives():
    loop, refs = _step_references(True)
    _, d_lim = loop.cmd_vel.wheel_acc_limits()
    diff = 0.5 * (refs[:, 1] - refs[:, 0])
    acc = np.diff(diff, n=2) / 0.005 ** 2
    assert np.max(np.abs(acc)) <= 1.001 * d_lim
    assert diff[-1] == pytest.approx(np.radians(5.0))
    # The blend's discrete approach may pass the goal by a hair, never by a count.
    assert np.max(diff) <= np.radians(5.0) + np.radians(0.01)
    _, raw = _step_references(False)
    assert np.max(np.abs(np.diff(0.5 * (raw[:, 1] - raw[:, 0])))) == pytest.approx(
        np.radians(5.0))
