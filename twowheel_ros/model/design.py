"""
Static design calculations of the paper's section III, and the `twowheel_design` command.

For a vehicle resting on an auxiliary roller at the stand-up angle theta_o
(doc/model.md): the roller and main-wheel reactions, the moment about the roller that
keeps it from tipping over, the force components when starting from rest, and the
motor torque needed to lift the body from theta_o to upright against what two EMG30s
give at the battery voltage.
"""

import argparse
import json
import math
import sys

from twowheel_ros.model.forces import motor_stall_torque_nm
from twowheel_ros.model.forces import stand_up_angle_rad
from twowheel_ros.model.vehicle import default_vehicle_params_path
from twowheel_ros.model.vehicle import load_vehicle_params

# EMG30 rated (continuous) output torque, N m: 1.5 kg cm (doc/hardware.md).
EMG30_RATED_TORQUE_NM = 0.147


def static_design(params, payload_q_m):
    """
    Return the section III quantities at payload stroke payload_q_m (m) as a dict.

    Keys (SI): theta_o = atan((Rw - Raw) / D) - atan(B / D); Lg the body centre of
    mass height; Mv the vehicle mass; F3 = Lg sin(theta_o) Mv g / D the roller
    reaction; F = Mv g (1 - Lg sin(theta_o) / D) / 2 on each main wheel;
    M_C3 = Mv g (D - Lg sin(theta_o)) the moment about the roller;
    F_perp, F_par = Mv g sin, cos(theta_o). The stand-up torque is the body's weight
    moment about the axle at theta_o, Mb g Lg sin(theta_o) (the wheels do not tilt),
    shared by the two motors; each motor gives Kt V / Ra at stall, less its Coulomb
    friction.
    """
    q = float(payload_q_m)
    if not (math.isfinite(q) and 0.0 <= q <= params.actuator_stroke + 1e-12):
        raise ValueError(f'payload_q_m must be within the stroke 0..{params.actuator_stroke} '
                         f'm, got {payload_q_m}')
    g = params.gravity
    d = params.aux_wheel_horizontal_offset
    theta_o = stand_up_angle_rad(params)
    lg = params.body_com_height_m(q)
    mv = params.vehicle_mass_kg
    mb = params.body_mass_kg
    arm = lg * math.sin(theta_o)
    weight = mv * g
    stand_up = mb * g * arm
    battery = params.motor_battery_voltage
    stall = motor_stall_torque_nm(battery, params, friction=False)
    net = motor_stall_torque_nm(battery, params, friction=True)
    return {
        'payload_q_m': q,
        'stand_up_angle_rad': theta_o,
        'stand_up_angle_deg': math.degrees(theta_o),
        'body_com_height_m': lg,
        'body_mass_kg': mb,
        'vehicle_mass_kg': mv,
        'roller_reaction_n': arm * weight / d,
        'main_wheel_reaction_n': 0.5 * weight * (1.0 - arm / d),
        'fall_over_moment_nm': weight * (d - arm),
        'tips_over_roller': arm >= d,
        'start_force_perpendicular_n': weight * math.sin(theta_o),
        'start_force_parallel_n': weight * math.cos(theta_o),
        'stand_up_torque_nm': stand_up,
        'stand_up_torque_per_motor_nm': 0.5 * stand_up,
        'motor_stall_torque_nm': stall,
        'motor_net_stall_torque_nm': net,
        'two_motor_torque_nm': 2.0 * net,
        'stand_up_margin': 2.0 * net / stand_up,
        'can_stand_up': 2.0 * net > stand_up,
        'emg30_rated_torque_nm': EMG30_RATED_TORQUE_NM,
        'stand_up_within_rated': 2.0 * EMG30_RATED_TORQUE_NM > stand_up,
    }


_LINES = (
    ('payload_q_m', 'payload stroke Q', 'm', '.4f'),
    ('stand_up_angle_deg', 'stand-up angle theta_o', 'deg', '.3f'),
    ('stand_up_angle_rad', 'stand-up angle theta_o', 'rad', '.5f'),
    ('body_com_height_m', 'body COM height Lg', 'm', '.5f'),
    ('body_mass_kg', 'body mass', 'kg', '.4f'),
    ('vehicle_mass_kg', 'vehicle mass Mv', 'kg', '.4f'),
    ('roller_reaction_n', 'roller reaction F3', 'N', '.4f'),
    ('main_wheel_reaction_n', 'each main wheel F', 'N', '.4f'),
    ('fall_over_moment_nm', 'moment about the roller M_C3', 'N m', '.4f'),
    ('start_force_perpendicular_n', 'start from rest F_perp', 'N', '.4f'),
    ('start_force_parallel_n', 'start from rest F_par', 'N', '.4f'),
    ('stand_up_torque_nm', 'torque to stand up (both motors)', 'N m', '.4f'),
    ('stand_up_torque_per_motor_nm', 'torque to stand up per motor', 'N m', '.4f'),
    ('motor_stall_torque_nm', 'EMG30 stall torque Kt V/Ra', 'N m', '.4f'),
    ('motor_net_stall_torque_nm', 'EMG30 stall torque less friction', 'N m', '.4f'),
    ('two_motor_torque_nm', 'two EMG30s at stall', 'N m', '.4f'),
    ('stand_up_margin', 'stall torque / stand-up torque', '', '.3f'),
    ('emg30_rated_torque_nm', 'EMG30 rated torque (each)', 'N m', '.3f'),
)


def format_design(result):
    """Return the design dict as aligned text lines."""
    lines = []
    for key, label, unit, fmt in _LINES:
        lines.append(f'{label:<36} {format(result[key], fmt):>10} {unit}'.rstrip())
    verdict = 'yes' if result['can_stand_up'] else 'NO'
    lines.append(f'{"two EMG30s can stand it up":<36} {verdict:>10}')
    rated = 'yes' if result['stand_up_within_rated'] else 'no (needs near-stall torque)'
    lines.append(f'{"within the rated torque":<36} {rated:>10}')
    if result['tips_over_roller']:
        lines.append('WARNING: the centre of mass is beyond the roller: it tips over')
    return lines


def main(argv=None):
    """Print the static design calculations for a vehicle file."""
    parser = argparse.ArgumentParser(
        prog='twowheel_design',
        description='Static design calculations (paper section III) for a vehicle file.')
    parser.add_argument('--vehicle', default=None,
                        help='vehicle parameter file (default: the installed vehicle.yaml)')
    parser.add_argument('--payload-q', type=float, default=0.0, dest='payload_q',
                        help='payload stroke Q in metres (default 0)')
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')
    args = parser.parse_args(argv)
    path = args.vehicle if args.vehicle is not None else default_vehicle_params_path()
    try:
        params = load_vehicle_params(path)
        result = static_design(params, args.payload_q)
    except ValueError as err:
        print(f'twowheel_design: {err}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        print(f'vehicle: {path}')
        for line in format_design(result):
            print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
