"""
Coulomb friction compensation that knows when a wheel sticks: the pitch mode 'slip'.

The motor's Coulomb friction (the vehicle file's `coulomb_friction`, as volts
`linear_model.friction_volts`) is the same at breakaway and while slipping, and
opposes the shaft's motion relative to the body. A slipping shaft needs the friction
voltage in its direction of motion; a stuck one needs it only to break away, in the
direction the law pushes. The two shares differ: the friction left while slipping
damps the pitch mode's rocking, while the friction left at rest is a band of wheel
angle inside which the wheels stick and around which they wander.

Which of the two a wheel is in is read from the estimated relative rate (wheel rate
less tilt rate), which the encoder counts make noisy near zero: `SlipLatch` holds a
slip once the rate has passed `on_rad_s` until it falls below `off_rad_s` or turns, so
that the feed-forward does not flip with the noise of a wheel that creeps.

`TickDither` is a square wave that changes sign at every MD25 tick: the board takes
one command per 25 ms tick, so this is the fastest dither the motors can see.
"""

import math

from twowheel_ros.devices.md25 import output as md25_output


class SlipLatch:
    """One wheel's slip state with hysteresis: +1 or -1 slipping that way, 0 stuck."""

    def __init__(self):
        """Start stuck."""
        self.direction = 0

    def reset(self):
        """Forget the slip (the wheel is taken as stuck)."""
        self.direction = 0

    def update(self, w_rel_rad_s, on_rad_s, off_rad_s):
        """Return the state after the estimated relative rate `w_rel_rad_s` (rad/s)."""
        if abs(w_rel_rad_s) >= on_rad_s:
            self.direction = 1 if w_rel_rad_s > 0.0 else -1
        elif self.direction and (abs(w_rel_rad_s) < off_rad_s
                                 or w_rel_rad_s * self.direction < 0.0):
            self.direction = 0
        return self.direction


def slip_feedforward_v(direction, v_law, friction_v, band_v, slip_share, breakaway_share,
                       brake_share=0.0):
    """
    Return the friction feed-forward (V) of one wheel in the slip state `direction`.

    Slipping the way the law pushes (`v_law`, V): `slip_share` of the friction voltage
    in the direction of motion. Slipping while the law brakes: `brake_share` of it
    (default nothing: the friction brakes too, and cancelling it there takes the
    damping the tilt needs). Stuck:
    `breakaway_share` of it in the direction the law pushes, ramped over `band_v` so
    that a law output near zero does not chatter between the two breakaways.
    """
    if direction:
        share = brake_share if direction * v_law < 0.0 else slip_share
        return math.copysign(share * friction_v, direction)
    return breakaway_share * friction_v * min(max(v_law / band_v, -1.0), 1.0)


class TickDither:
    """A square wave that changes sign once per MD25 tick, whatever the tick's phase."""

    def __init__(self, period_s, tick_s=md25_output.RAMP_TICK_S):
        """Create for the control period (s): the sign holds for one tick of periods."""
        self.periods_per_half = max(1, round(tick_s / period_s))
        self.reset()

    def reset(self):
        """Restart the wave at +1."""
        self._count = 0

    def next_sign(self):
        """Return +1.0 or -1.0 for this period and advance."""
        sign = 1.0 if (self._count // self.periods_per_half) % 2 == 0 else -1.0
        self._count = (self._count + 1) % (2 * self.periods_per_half)
        return sign
