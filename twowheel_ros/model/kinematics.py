"""
Differential-drive kinematics of the two wheels and the body.

With absolute wheel angles d (against the ground, rad), wheel radius Rw and track H:

    forward   s = Rw (dL + dR) / 2
    yaw     phi = Rw (dR - dL) / H

Both maps are linear, so the same functions turn wheel rates (rad/s) into the body's
speed (m/s) and yaw rate (rad/s); `wheel_rates` is their inverse, the wheel rates a
cmd_vel asks for. The encoders measure the angle relative to the body,
alpha = d - theta, in counts of 2 pi / counts per revolution; the tilt is added back
(`wheel_angles_from_encoders`) before an encoder angle reaches these: forgetting it
turns every tilt into travel.
"""

import math


def encoder_count_rad(counts_per_rev):
    """Return the wheel angle of one encoder count, rad."""
    return 2.0 * math.pi / counts_per_rev


def encoder_counts_per_rad(counts_per_rev):
    """Return the encoder counts per radian of wheel angle."""
    return counts_per_rev / (2.0 * math.pi)


def wheel_angles_from_encoders(alpha_l_rad, alpha_r_rad, theta_rad):
    """Return the absolute wheel angles (dL, dR) = alpha + theta, rad."""
    return alpha_l_rad + theta_rad, alpha_r_rad + theta_rad


def forward(d_l, d_r, params):
    """Return Rw (dL + dR) / 2: axle travel (m) for angles, its speed (m/s) for rates."""
    return 0.5 * params.wheel_radius * (d_l + d_r)


def yaw(d_l, d_r, params):
    """Return Rw (dR - dL) / H: the heading (rad) for angles, its rate (rad/s) for rates."""
    return params.wheel_radius * (d_r - d_l) / params.wheel_track


def yaw_per_wheel(params):
    """Return Rw / H: the yaw (rad) of one radian of the right wheel against the left."""
    return params.wheel_radius / params.wheel_track


def wheel_rates(linear_m_s, angular_rad_s, params):
    """Return the (left, right) wheel rates, rad/s, for a body speed and yaw rate."""
    half = 0.5 * params.wheel_track * angular_rad_s
    return ((linear_m_s - half) / params.wheel_radius,
            (linear_m_s + half) / params.wheel_radius)
