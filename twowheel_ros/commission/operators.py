"""
Who places the robot and reports what it did: a person at a console, or the simulator.

Poses (`POSES`): `stand` (the body held upright on a stand, both wheels off the
ground), `blocked` (on the stand with both wheels wedged), `front_roller` /
`rear_roller` (tipped forward / back onto that roller), `ground` (upright on its
wheels, held, ready to balance), and for the accelerometer's scales `lying_front` /
`lying_back` (the body lying on its front / back) and `inverted` (held upside
down). `ConsoleOperator` prints the instruction and waits for Enter (with `yes`, it
prints and goes on: the robot must already be placed); `SimOperator` puts the
simulated robot there itself and answers questions from the simulator's ground truth.
"""

import math
import sys

from twowheel_ros.model.forces import stand_up_angle_rad

POSES = {
    'stand': 'Put the robot on a stand: body upright and still, both wheels free of the '
             'ground and of anything they could catch.',
    'front_roller': 'Take the robot off the stand and tip it forward onto its front '
                    'roller, wheels on the ground; let go and keep it still.',
    'rear_roller': 'Tip the robot back onto its rear roller, wheels on the ground; let go '
                   'and keep it still.',
    'blocked': 'Keep the robot on the stand and wedge both wheels so that they cannot turn '
               '(a block against each tyre); the motors will push against them for 3 s.',
    'ground': 'Stand the robot upright on its wheels on a flat floor with 1 m of room '
              'ahead and behind; hold it lightly until it balances, then let go.',
    'lying_front': 'Lay the robot on its front on a flat surface, body horizontal and '
                   'wheels free; keep it still.',
    'lying_back': 'Lay the robot on its back on a flat surface, body horizontal and wheels '
                  'free; keep it still.',
    'inverted': 'Hold or clamp the robot upside down, body axis vertical and wheels free; '
                'keep it still.',
}
WHEEL_ANSWERS = {'lf': ('left', 1), 'lb': ('left', -1), 'rf': ('right', 1),
                 'rb': ('right', -1), 'n': (None, 0)}
# Wheel turn (rad) below which the simulated operator says nothing turned.
_SEEN_RAD = math.radians(5.0)


class ConsoleOperator:
    """A person at the console: instructions out, answers in (or none with `yes`)."""

    def __init__(self, yes=False, read=input, stream=None):
        """Ask through `read` (input); with `yes` never ask, assume the default."""
        self.yes = bool(yes)
        self._read = read
        self._stream = stream if stream is not None else sys.stdout

    def say(self, text):
        """Tell the operator something."""
        print(text, file=self._stream, flush=True)

    def place(self, pose):
        """Ask for the robot in `pose` and wait until the operator says it is there."""
        self.say(f'\n>>> {POSES[pose]}')
        if not self.yes:
            self._read('    Press Enter when done (Ctrl-C aborts; motors stop). ')

    def confirm(self, question, default=True):
        """Ask a yes/no question; with `yes` return `default`."""
        if self.yes:
            self.say(f'{question} [assumed {"yes" if default else "no"}: --yes]')
            return default
        while True:
            answer = self._read(f'{question} [y/n] ').strip().lower()
            if answer in ('y', 'yes', 'n', 'no'):
                return answer.startswith('y')

    def mark(self):
        """Start watching the wheels (nothing to store for a person)."""
        return None

    def wheel_motion(self, mark):
        """Return (side, direction) the operator saw turn since `mark`, or (None, 0)."""
        if self.yes:
            return None
        while True:
            answer = self._read('    Which wheel turned, which way? lf = left forward, '
                                'lb = left back, rf, rb, n = none: ').strip().lower()
            if answer in WHEEL_ANSWERS:
                return WHEEL_ANSWERS[answer]


class SimOperator:
    """The simulated robot's operator: places it and reports its true wheel motion."""

    def __init__(self, rig, console=None):
        """Operate on the `SimRig`; a `console` operator also sees (and confirms) each pose."""
        self.rig = rig
        self.yes = True
        self.console = console

    def say(self, text):
        """Pass text on to the console operator, if any."""
        if self.console is not None:
            self.console.say(text)

    def place(self, pose):
        """Put the simulated robot in `pose` (held still, or released upright)."""
        if pose not in POSES:
            raise ValueError(f'unknown pose {pose!r}')
        if self.console is not None:
            self.console.place(pose)
        sim = self.rig.simulator
        theta_o = stand_up_angle_rad(self.rig.params)
        if pose == 'ground':
            q = sim.plant.q
            sim.set_state((q[0], q[1], 0.0, q[3]), (0.0, 0.0, 0.0, 0.0))
        else:
            tilt = {'stand': 0.0, 'blocked': 0.0, 'front_roller': theta_o,
                    'rear_roller': -theta_o, 'lying_front': 0.5 * math.pi,
                    'lying_back': -0.5 * math.pi, 'inverted': math.pi}[pose]
            sim.hold_body(tilt, wheels_blocked=pose == 'blocked')
        self.rig.refresh_sensors()
        self.say(f'[sim] robot placed: {pose}')

    def confirm(self, question, default=True):
        """Answer `default` (the simulated robot has nothing else to say)."""
        return default

    def mark(self):
        """Return the true absolute wheel angles now."""
        q = self.rig.true_state().q
        return (q[0], q[1])

    def wheel_motion(self, mark):
        """Return the wheel that turned most since `mark` and its direction."""
        q = self.rig.true_state().q
        moved = (q[0] - mark[0], q[1] - mark[1])
        index = 0 if abs(moved[0]) >= abs(moved[1]) else 1
        if abs(moved[index]) < _SEEN_RAD:
            return (None, 0)
        return (('left', 'right')[index], 1 if moved[index] > 0 else -1)
