"""
One MD25 output channel: the acceleration ramp and the speed-byte to volts stage.

Shared by the MD25 register emulator and the simulator so that there is one model of
what the H-bridge does with a speed byte, and the one home of the byte/volts scale
(`volts_to_speed`, `speed_to_volts`, `quantised_volts`) and the ramp rate
(`ramp_v_per_s`) that the controllers, the control loop and the nodes use. Speeds are
held in the signed mode-1 scale (-128..127, 0 = stop); other modes convert to it
before they reach this stage.
"""

import math

# The MD25 updates its output ramp every 25 ms (the Devantech documentation).
RAMP_TICK_S = 0.025
SPEED_MIN = -128
SPEED_MAX = 127
# Full forward (127) gives about the battery voltage with regulation off.
FULL_SCALE = 127.0
# The acceleration register's top setting (units per 25 ms tick).
ACCEL_MAX = 10


class Md25OutputStage:
    """
    The output of one MD25 motor channel in signed speed units.

    With `ramp` on, the output moves toward the target by `accel` units every 25 ms
    tick (the register semantics of acceleration rate 1..10). With `quantise` off the
    target may be fractional and is not rounded (the simulator's ideal mode).
    """

    def __init__(self, accel=5, ramp=True, quantise=True):
        """Create a stopped channel with the given acceleration setting (1..10)."""
        self.set_accel(accel)
        self.ramp = bool(ramp)
        self.quantise = bool(quantise)
        self.target = 0.0
        self.output = 0.0
        self._tick_phase_s = 0.0

    def set_accel(self, accel):
        """Set the acceleration register value (1..10 units per 25 ms tick)."""
        accel = int(accel)
        if not 1 <= accel <= ACCEL_MAX:
            raise ValueError(f'MD25 acceleration must be 1..{ACCEL_MAX}, got {accel}')
        self.accel = accel

    def set_target(self, speed):
        """Set the commanded signed speed (-128..127; rounded when quantising)."""
        speed = float(speed)
        if not math.isfinite(speed):
            raise ValueError(f'MD25 speed must be finite, got {speed}')
        speed = min(max(speed, SPEED_MIN), SPEED_MAX)
        if self.quantise:
            speed = float(int(round(speed)))
        self.target = speed
        if not self.ramp:
            self.output = speed

    def stop(self):
        """Command zero speed."""
        self.set_target(0.0)

    def advance(self, dt_s):
        """Advance the ramp by dt_s seconds (whole 25 ms ticks only)."""
        if not self.ramp:
            self.output = self.target
            return
        self._tick_phase_s += dt_s
        # A small epsilon keeps float accumulation from dropping a tick at 25.000 ms.
        while self._tick_phase_s >= RAMP_TICK_S - 1e-9:
            self._tick_phase_s -= RAMP_TICK_S
            delta = self.target - self.output
            if abs(delta) <= self.accel:
                self.output = self.target
            else:
                self.output += math.copysign(self.accel, delta)

    def volts(self, battery_v):
        """Return the motor voltage for the present output at battery voltage battery_v."""
        return speed_to_volts(self.output, battery_v)


def speed_to_volts(speed, battery_v):
    """Return the volts the board applies for signed speed `speed` at battery_v."""
    return speed * (battery_v / FULL_SCALE)


def quantised_volts(volts, battery_v):
    """Return the volts the board applies when asked for `volts`: a whole speed byte."""
    return speed_to_volts(volts_to_speed(volts, battery_v), battery_v)


def ramp_v_per_s(battery_v, accel=ACCEL_MAX):
    """Return the output slew rate in V/s for acceleration register `accel`."""
    return accel / RAMP_TICK_S / FULL_SCALE * battery_v


def volts_to_speed(volts, battery_v, quantise=True):
    """
    Convert a voltage command to the signed speed byte (clamped, rounded to nearest).

    Rounding to nearest keeps the voltage error within half a byte step
    (battery_v / 254, about 47 mV at 12 V). A non-positive battery reading cannot
    give a meaningful conversion and raises ValueError.
    """
    if not battery_v > 0.0:
        raise ValueError(f'battery voltage must be positive to convert volts, got {battery_v}')
    speed = volts / battery_v * FULL_SCALE
    speed = min(max(speed, float(SPEED_MIN)), float(SPEED_MAX))
    if quantise:
        return int(round(speed))
    return speed
