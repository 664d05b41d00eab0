"""
`polarity`: which MD25 channel drives which wheel, which way, and where the sensor points.

With the wheels lifted, each MD25 channel in turn gets a low voltage for a moment:
the operator says which wheel turned and which way (the simulated operator reads
the truth), the encoders say which counter moved and with what sign. That gives the
channel of the left wheel, and per wheel whether its motor and its encoder are
reversed. Then the body is tipped onto each roller: the chip axis that reads gravity
when upright is body z, the one that swings with the tilt is body x, and y
completes a right-handed frame (the axis map); the tilt on each roller is compared
with the stand-up angle of the design.
"""

import math

from twowheel_ros.commission.calibration import Calibration
from twowheel_ros.commission.static_poses import read_pose
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.devices.sca3000.driver import parse_axis_map
from twowheel_ros.model.forces import stand_up_angle_rad

SPIN_V = 2.5
SPIN_S = 0.5
SETTLE_S = 0.7
# Counts an encoder must move in the spin to count as moving (a wheel turns ~100).
MIN_COUNTS = 10
# Disagreement with the design stand-up angle that is reported as a warning.
STAND_UP_WARN_RAD = math.radians(3.0)
_AXES = 'xyz'


class PolarityFailed(Exception):
    """The wiring cannot be described by the calibration (the message says why)."""


def _spin_channel(robot, channel, battery_v):
    md25 = robot.md25
    byte = volts_to_speed(SPIN_V, battery_v)
    before = md25.read_counters()
    mark = robot.operator.mark()
    md25.write_speeds(byte if channel == 1 else 0, byte if channel == 2 else 0)
    robot.operator.say(f'    spinning MD25 channel {channel} at {SPIN_V} V ...')
    robot.advance(SPIN_S)
    robot.stop_motors()
    robot.advance(SETTLE_S)
    after = md25.read_counters()
    seen = robot.operator.wheel_motion(mark)
    return (after[0] - before[0], after[1] - before[1]), seen


def find_wheel_wiring(robot):
    """Spin each channel; return (Calibration with the md25 fields, report lines)."""
    robot.operator.place('stand')
    battery_v = robot.md25.read_battery_v()
    sides = {}
    lines = []
    for channel in (1, 2):
        moved, seen = _spin_channel(robot, channel, battery_v)
        encoder = 0 if abs(moved[0]) >= abs(moved[1]) else 1
        if abs(moved[encoder]) < MIN_COUNTS:
            raise PolarityFailed(
                f'MD25 channel {channel} at {SPIN_V} V moved no encoder (counts '
                f"{moved[0]:+d}, {moved[1]:+d}): check that motor's cable and that the "
                f'encoder cable is plugged in; is the wheel free?')
        if encoder + 1 != channel:
            raise PolarityFailed(
                f'MD25 motor {channel} moved encoder {encoder + 1}: the encoder cables are '
                f"crossed against the motor cables; plug each motor's encoder lead into "
                f'the encoder connector of the same channel')
        if seen is None:
            # No one to ask (--yes on hardware): keep the documented wiring, left = motor 1.
            side, direction = ('left' if channel == 1 else 'right'), 1
            lines.append(f'channel {channel}: not watched (--yes); assumed the {side} wheel '
                         f'turning forward')
        else:
            side, direction = seen
            if side is None:
                raise PolarityFailed(f'MD25 channel {channel} moved its encoder but no wheel '
                                     f'was seen turning: answer again with the wheels in view')
        if side in sides:
            raise PolarityFailed(f'both channels turned the {side} wheel: check the wiring')
        count_sign = 1 if moved[encoder] > 0 else -1
        sides[side] = (channel, direction < 0, count_sign * direction < 0)
        lines.append(f'MD25 channel {channel}: the {side} wheel turned '
                     f'{"forward" if direction > 0 else "backward"} for +{SPIN_V} V, encoder '
                     f'{encoder + 1} counted {moved[encoder]:+d}')
    calibration = Calibration(
        left_channel=sides['left'][0],
        invert_motor_left=sides['left'][1], invert_motor_right=sides['right'][1],
        invert_encoder_left=sides['left'][2], invert_encoder_right=sides['right'][2])
    lines.append(f'correction: left wheel on channel {calibration.left_channel}; motor '
                 f'reversed left {calibration.invert_motor_left}, right '
                 f'{calibration.invert_motor_right}; encoder reversed left '
                 f'{calibration.invert_encoder_left}, right {calibration.invert_encoder_right}')
    return calibration, lines


def axis_map_from_poses(stand, front, rear):
    """
    Return the driver axis_map from chip-axis readings upright, on the front and rear roller.

    Upright, body z reads +g; tipped forward, body x reads -g sin(tilt) < 0.
    """
    up = max(range(3), key=lambda i: abs(stand.mean_mps2[i]))
    z_sign = 1.0 if stand.mean_mps2[up] > 0 else -1.0
    swing = [front.mean_mps2[i] - rear.mean_mps2[i] for i in range(3)]
    forward = max((i for i in range(3) if i != up), key=lambda i: abs(swing[i]))
    if abs(swing[forward]) < 0.2 * abs(stand.mean_mps2[up]):
        raise PolarityFailed('tipping onto the rollers hardly changed the accelerometer '
                             f'reading ({swing}): is the sensor fixed to the body?')
    x_sign = -1.0 if swing[forward] > 0 else 1.0
    lateral = 3 - up - forward
    for y_sign in (1.0, -1.0):
        names = []
        for index, sign in ((forward, x_sign), (lateral, y_sign), (up, z_sign)):
            names.append(('-' if sign < 0 else '') + _AXES[index])
        try:
            parse_axis_map(names)
        except ValueError:
            continue
        return tuple(names)
    raise PolarityFailed('no right-handed axis map fits the readings')


def roller_tilts_rad(front, rear):
    """Return the tilts (front, rear) the body-frame readings show on the rollers."""
    return tuple(math.atan2(-r.mean_mps2[0], r.mean_mps2[2]) for r in (front, rear))


def find_axis_map(robot, vehicle):
    """Tip onto the rollers; return (axis map, roller tilts (rad), report lines)."""
    stand = read_pose(robot, 'stand')
    front = read_pose(robot, 'front_roller')
    rear = read_pose(robot, 'rear_roller')
    axis_map = axis_map_from_poses(stand, front, rear)
    parsed = parse_axis_map(axis_map)

    def to_body(reading):
        return type(reading)(reading.pose, tuple(s * reading.mean_mps2[i] for i, s in parsed),
                             reading.sigma_mps2, reading.samples)

    tilts = roller_tilts_rad(to_body(front), to_body(rear))
    design = stand_up_angle_rad(vehicle)
    lines = [f'accelerometer axis map (body x, y, z from chip axes): {list(axis_map)}']
    for name, tilt, expect in (('front', tilts[0], design), ('rear', tilts[1], -design)):
        flag = '' if abs(tilt - expect) <= STAND_UP_WARN_RAD else (
            ' -- WARNING: check the roller geometry (aux_wheels.*) in the vehicle file')
        lines.append(f'{name} roller: tilt {math.degrees(tilt):+.2f} deg, design '
                     f'{math.degrees(expect):+.2f} deg{flag}')
    return axis_map, tilts, lines


def run_polarity(robot, vehicle, calibration):
    """Find the wheel wiring and the axis map; return (new Calibration, report lines)."""
    wiring, lines = find_wheel_wiring(robot)
    axis_map, _, more = find_axis_map(robot, vehicle)
    new = calibration.replace(
        left_channel=wiring.left_channel, invert_motor_left=wiring.invert_motor_left,
        invert_motor_right=wiring.invert_motor_right,
        invert_encoder_left=wiring.invert_encoder_left,
        invert_encoder_right=wiring.invert_encoder_right, axis_map=axis_map)
    return new, lines + more
