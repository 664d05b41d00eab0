"""
Generalised forces of doc/model.md on q = [dL, dR, theta, Q].

Each function returns the smooth (or the sign-law) force of one effect as a function
of the state, in the form the linear model and the tests use. The plant integrates
the same laws but treats the stiff and the sticking parts implicitly (see plant.py);
the numbers come from here so both agree.
"""

import math

from twowheel_ros.model import kinematics


def sign(x):
    """Return -1.0, 0.0 or 1.0: the sign law of Coulomb friction (zero at rest)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


def motor_current_a(volts, w_rel_rad_s, params):
    """Return the armature current i = (V - Ke w) / Ra (A), inductance neglected."""
    return (volts - params.motor_back_emf_constant * w_rel_rad_s) / params.motor_resistance


def motor_torque(volts, w_rel_rad_s, params, friction=True):
    """
    Return (torque_nm, current_a) of one motor at the output shaft.

    w_rel_rad_s is the wheel rate relative to the body, d' - theta'. The torque is
    Kt i - b w, minus tc sign(w) when `friction` is on (the Coulomb part; off for a
    linear design model, which must not linearise it). It acts +torque on the wheel's
    equation and -torque on the theta equation. At w = 0 the sign law gives no
    Coulomb torque: whether the shaft sticks is decided by the integrator, which knows
    the other forces (plant.py).
    """
    current = motor_current_a(volts, w_rel_rad_s, params)
    torque = params.motor_torque_constant * current - params.motor_viscous_friction * w_rel_rad_s
    if friction:
        torque -= params.motor_coulomb_friction * sign(w_rel_rad_s)
    return torque, current


def motor_stall_torque_nm(volts, params, friction=True):
    """Return the output torque at w = 0 for `volts` (breakaway friction subtracted)."""
    torque = params.motor_torque_constant * volts / params.motor_resistance
    if friction:
        torque = math.copysign(max(abs(torque) - params.motor_coulomb_friction, 0.0), volts)
    return torque


def motor_no_load_speed_rad_s(volts, params, friction=True):
    """
    Return the relative speed at which the motor's torque is zero at `volts`.

    Solves Kt (V - Ke w) / Ra - b w - tc sign(w) = 0 for w with the sign of V; zero if
    the voltage cannot overcome the Coulomb friction.
    """
    kt = params.motor_torque_constant
    ra = params.motor_resistance
    slope = kt * params.motor_back_emf_constant / ra + params.motor_viscous_friction
    drive = kt * abs(volts) / ra
    if friction:
        drive -= params.motor_coulomb_friction
    return math.copysign(max(drive, 0.0) / slope, volts)


def electrical_power_w(volts, w_rel_rad_s, params):
    """Return the electrical power V i drawn by one motor (W; negative when braking)."""
    return volts * motor_current_a(volts, w_rel_rad_s, params)


def yaw_scrub_moment_nm(phi_rate_rad_s, params, coulomb=True):
    """Return the ground scrub moment M_fg = cv phi' + cc sign(phi') (N m)."""
    moment = params.yaw_viscous * phi_rate_rad_s
    if coulomb:
        moment += params.yaw_coulomb * sign(phi_rate_rad_s)
    return moment


def yaw_scrub_forces(d_l_rate, d_r_rate, params, coulomb=True):
    """
    Return the scrub's generalised forces (on dL, on dR), N m.

    Virtual work -M_fg dphi with dphi = Rw (ddR - ddL) / H gives +M_fg Rw / H on dL
    and -M_fg Rw / H on dR.
    """
    moment = yaw_scrub_moment_nm(kinematics.yaw(d_l_rate, d_r_rate, params), params, coulomb)
    lever = kinematics.yaw_per_wheel(params)
    return moment * lever, -moment * lever


def disturbance_forces(force_n, height_m, theta_rad, params):
    """
    Return the generalised forces (on dL, dR, theta) of a horizontal push on the body.

    A force F_d along +x at height h_d on the body axis moves with
    x = s + h_d sin(theta): +F_d Rw / 2 on each wheel, +F_d h_d cos(theta) on theta.
    """
    half = 0.5 * force_n * params.wheel_radius
    return half, half, force_n * height_m * math.cos(theta_rad)


def stand_up_angle_rad(params):
    """Return theta_o = atan((Rw - Raw) / D) - atan(B / D): the tilt resting on a roller."""
    d = params.aux_wheel_horizontal_offset
    return (math.atan((params.wheel_radius - params.aux_wheel_radius) / d)
            - math.atan(params.aux_wheel_vertical_offset / d))


def roller_contact_torque_nm(theta_rad, theta_rate_rad_s, params, stiffness_nm_per_rad,
                             damping_nm_s_per_rad):
    """
    Return the roller's torque on the theta equation (one-sided, stiff, damped).

    Penetration p = |theta| - theta_o past the stand-up angle; the roller pushes back
    with k p + c p' but never pulls (the torque is clamped at zero while separating).
    """
    theta_o = stand_up_angle_rad(params)
    side = sign(theta_rad)
    pen = abs(theta_rad) - theta_o
    if pen <= 0.0:
        return 0.0
    push = stiffness_nm_per_rad * pen + damping_nm_s_per_rad * side * theta_rate_rad_s
    return -side * max(push, 0.0)
