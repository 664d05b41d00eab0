"""
`identify`: the motor constants from the lifted wheels, checked, as vehicle-file values.

Two runs through the MD25, the body on the stand: a stall staircase with the wheels
wedged (the board's current readings against the voltage give Ra), then, wheels
free, voltage steps and a chirp (`excitation`); each wheel is fitted on its own
(`motor_fit`), and the vehicle file gets the mean of the two. What the data separate:
Kt/Ra, Kt Ke/Ra + b, the Coulomb friction and the reflected inertia (the wheel's spin
inertia plus the motor's) from the encoders, Ra from the stall; Ke (= Kt) then
follows from the damping with b taken from the prior (b is a few percent of the
damping and the MD25's 0.1 A readings cannot resolve it; the running currents give
a cross-check of Ke). Results outside physical bounds, far from the prior, or
with the two wheels disagreeing are refused.
"""

import dataclasses
import math

from twowheel_ros.commission import motor_fit
from twowheel_ros.commission.excitation import excitation_bytes
from twowheel_ros.commission.excitation import SAMPLE_S
from twowheel_ros.commission.excitation import stall_bytes
from twowheel_ros.commission.lifted_run import record_lifted_run

# A constant more than this factor away from the prior is refused as implausible.
MAX_PRIOR_FACTOR = 3.0
# The two wheels' motors are the same model: a larger relative difference is refused.
MAX_WHEEL_SPREAD = 0.15
# The prior on b is trusted to this fraction when it pins Ke.
VISCOUS_PRIOR_FRACTION = 0.5
NAMES = ('torque_per_volt', 'damping', 'coulomb', 'inertia', 'resistance', 'back_emf')
UNITS = {'torque_per_volt': 'N m/V', 'damping': 'N m s/rad', 'coulomb': 'N m',
         'inertia': 'kg m^2', 'resistance': 'ohm', 'back_emf': 'V s/rad',
         'viscous': 'N m s/rad', 'torque_constant': 'N m/A'}
LABELS = {'torque_per_volt': 'Kt/Ra', 'damping': 'Kt Ke/Ra + b', 'coulomb': 'Coulomb tc',
          'inertia': 'Jw + Jm (reflected)', 'resistance': 'Ra', 'back_emf': 'Ke',
          'torque_constant': 'Kt (= Ke)', 'viscous': 'b (prior)'}


class IdentifyFailed(Exception):
    """The fit is not plausible (the message says which constant and why)."""


def prior_constants(vehicle):
    """Return the prior's values of the identified quantities (same keys as a fit)."""
    p = vehicle
    k = p.motor_torque_constant / p.motor_resistance
    return {'torque_per_volt': k,
            'damping': p.motor_torque_constant * p.motor_back_emf_constant
            / p.motor_resistance + p.motor_viscous_friction,
            'coulomb': p.motor_coulomb_friction,
            'inertia': p.wheel_spin_inertia + p.motor_rotor_inertia,
            'resistance': p.motor_resistance, 'back_emf': p.motor_back_emf_constant,
            'torque_constant': p.motor_torque_constant, 'viscous': p.motor_viscous_friction}


@dataclasses.dataclass
class Identification:
    """Per-wheel estimates, the mean, the cross-checks and the records behind them."""

    wheels: dict
    mean: dict
    ke_from_currents: dict
    ratio_fits: dict
    stall_intercepts_a: dict
    stall: dict


def _fit_one(vehicle, lifted, stall, index):
    ratios = motor_fit.fit_ratios(lifted.counts[:, index], lifted.bytes_per_sample,
                                  lifted.sample_s, lifted.battery_v, lifted.accel,
                                  vehicle.wheel_encoder_counts_per_rev)
    stall_v = motor_fit.applied_volts(stall.bytes_per_sample, stall.sample_s,
                                      stall.battery_v, stall.accel, ratios.ramp_phase_s)
    ra, intercept = motor_fit.fit_stall_resistance(stall_v, stall.currents_a[:, index])
    b = vehicle.motor_viscous_friction
    ke = motor_fit.back_emf_from_damping(ratios, ra, b, VISCOUS_PRIOR_FRACTION * b)
    ke_currents = motor_fit.fit_back_emf(ratios.volts, ratios.rate_rad_s,
                                         lifted.currents_a[:, index], ra.value, ratios.valid)
    return motor_fit.combine(ratios, ra, ke), ratios, ke_currents, intercept


def check_plausible(identification, prior):
    """Raise IdentifyFailed for an implausible result."""
    for name in NAMES:
        for side, est in identification.wheels.items():
            value = est[name].value
            if not (math.isfinite(value) and value > 0.0):
                raise IdentifyFailed(f'{side} wheel: {LABELS[name]} came out {value:.4g} '
                                     f'{UNITS[name]}, not positive: is the wheel free, the '
                                     f'encoder on its own motor (run polarity)?')
            factor = value / prior[name]
            if not 1.0 / MAX_PRIOR_FACTOR <= factor <= MAX_PRIOR_FACTOR:
                raise IdentifyFailed(
                    f'{side} wheel: {LABELS[name]} = {value:.4g} {UNITS[name]} is {factor:.2f} '
                    f'x the prior {prior[name]:.4g}: implausible for this motor class; check '
                    f'that the wheels were free (and wedged for the stall), the battery, '
                    f'and the vehicle file')
        left = identification.wheels['left'][name].value
        right = identification.wheels['right'][name].value
        spread = abs(left - right) / (0.5 * (left + right))
        if spread > MAX_WHEEL_SPREAD:
            raise IdentifyFailed(
                f'{LABELS[name]}: left {left:.4g} and right {right:.4g} {UNITS[name]} differ '
                f'by {100 * spread:.0f} % (> {100 * MAX_WHEEL_SPREAD:.0f} %): a dragging '
                f'wheel or gearbox? free it and repeat')


def _mean(left, right):
    out = {}
    for name in left:
        a, b = left[name], right[name]
        out[name] = motor_fit.Estimate(0.5 * (a.value + b.value),
                                       0.5 * math.hypot(a.sigma, b.sigma))
    return out


def run_identify(robot, vehicle, calibration, scale=1.0):
    """Run the stall and lifted runs, fit, check; return an Identification."""
    robot.operator.place('blocked')
    stall = record_lifted_run(robot, calibration, stall_bytes(), SAMPLE_S)
    robot.operator.place('stand')
    lifted = record_lifted_run(robot, calibration, excitation_bytes(scale=scale), SAMPLE_S)
    wheels, ratios, ke_cur, intercepts = {}, {}, {}, {}
    for index, side in enumerate(('left', 'right')):
        wheels[side], ratios[side], ke_cur[side], intercepts[side] = _fit_one(
            vehicle, lifted, stall, index)
    stall_v = motor_fit.applied_volts(stall.bytes_per_sample, stall.sample_s, stall.battery_v,
                                      stall.accel, ratios['left'].ramp_phase_s)
    record = {'volts': stall_v, 'currents_a': {'left': stall.currents_a[:, 0],
                                               'right': stall.currents_a[:, 1]}}
    ident = Identification(wheels, _mean(wheels['left'], wheels['right']), ke_cur, ratios,
                           intercepts, record)
    check_plausible(ident, prior_constants(vehicle))
    return ident


def viscous_from_currents(identification):
    """Return per wheel the b Estimate the running currents give: c - Ke^2 / Ra."""
    out = {}
    for side, ke in identification.ke_from_currents.items():
        est = identification.wheels[side]
        ra, damping = est['resistance'], est['damping']
        electrical = ke.value ** 2 / ra.value
        sigma = math.hypot(damping.sigma, electrical * math.hypot(2.0 * ke.relative,
                                                                  ra.relative))
        out[side] = motor_fit.Estimate(damping.value - electrical, sigma)
    return out


def proposed_motor(vehicle, identification):
    """Return the vehicle-file changes (attribute -> value) the identification gives."""
    m = identification.mean
    ke = m['back_emf'].value
    ra = m['resistance'].value
    return {
        'motor_resistance': ra,
        'motor_torque_constant': ke,
        'motor_back_emf_constant': ke,
        'motor_rotor_inertia': max(m['inertia'].value - vehicle.wheel_spin_inertia, 1e-7),
        'motor_viscous_friction': max(m['damping'].value - ke * ke / ra, 0.0),
        'motor_coulomb_friction': m['coulomb'].value,
    }
