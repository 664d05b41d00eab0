"""
Fault injectors: timed faults applied to a `SimRig`'s parts, its buses and its simulator.

Each injector acts where the fault lives on a real robot: on a device emulator (an I2C
NACK burst, a stuck bus, a board reset or brown-out, an SPI frame error, a stalled
stepper), or on the signal path between the simulated physics and the emulators (an
accelerometer reading frozen, spiking or saturated, an encoder that jumps or sticks, a
motor lead that comes off). The drivers, the device I/O and the controller see only
what the real parts would show them.

`FaultPlan` holds injectors with their start times and durations and applies and
clears them as the simulated time passes (`update(rig, t_s)`, once per control
period). `SignalTap` is the one place that wraps the simulator's sensor and motor
signals; the signal injectors register transforms on it.
"""

import dataclasses


class SignalTap:
    """
    Wraps one simulator's sensor outputs and motor input with optional transforms.

    `accel` maps (cx, cy, cz) counts, `encoders` (left, right) counts and `volts`
    (left_v, right_v) terminal volts; None passes the signal through unchanged.
    """

    def __init__(self, simulator):
        """Install the tap on `simulator` (instance attributes shadow its methods)."""
        self.accel = None
        self.encoders = None
        self.volts = None
        accel_counts = simulator.accel_counts
        encoder_counts = simulator.encoder_counts
        set_motor_volts = simulator.set_motor_volts

        def tapped_accel():
            counts = accel_counts()
            return counts if self.accel is None else self.accel(counts)

        def tapped_encoders():
            counts = encoder_counts()
            return counts if self.encoders is None else self.encoders(counts)

        def tapped_volts(volts_l, volts_r):
            if self.volts is not None:
                volts_l, volts_r = self.volts((volts_l, volts_r))
            set_motor_volts(volts_l, volts_r)

        simulator.accel_counts = tapped_accel
        simulator.encoder_counts = tapped_encoders
        simulator.set_motor_volts = tapped_volts

    @classmethod
    def on(cls, rig):
        """Return the rig's tap, installing it on first use."""
        tap = getattr(rig, '_signal_tap', None)
        if tap is None:
            tap = cls(rig.simulator)
            rig._signal_tap = tap
        return tap


class Injector:
    """A fault: `apply(rig)` at its start, `clear(rig)` at its end (if it ends)."""

    def apply(self, rig):
        """Start the fault on `rig`."""
        raise NotImplementedError

    def clear(self, rig):
        """End the fault (default: nothing to undo, e.g. a one-off event)."""


class AccelMiso(Injector):
    """The SCA3000's MISO line disconnected: every byte reads `level` (a dropout)."""

    def __init__(self, level=0xFF):
        """Read `level` (0x00 or 0xFF) on every byte while active."""
        self.level = level

    def apply(self, rig):
        """Disconnect MISO."""
        rig.sca3000.set_miso(self.level)

    def clear(self, rig):
        """Reconnect MISO."""
        rig.sca3000.set_miso(None)


class AccelStuck(Injector):
    """The SCA3000's data registers freeze at the present sample."""

    def apply(self, rig):
        """Freeze the registers."""
        rig.sca3000.set_stuck(True)

    def clear(self, rig):
        """Release them."""
        rig.sca3000.set_stuck(False)


class AccelSpikes(Injector):
    """Every `every`-th accelerometer sample is off by `size_counts` on X (alternating)."""

    def __init__(self, every=10, size_counts=3000):
        """Spike one sample in `every` by +-`size_counts` counts on the X axis."""
        self.every = int(every)
        self.size_counts = int(size_counts)

    def apply(self, rig):
        """Start spiking."""
        state = {'n': 0}

        def spike(counts):
            state['n'] += 1
            if state['n'] % self.every:
                return counts
            sign = 1 if (state['n'] // self.every) % 2 else -1
            return (counts[0] + sign * self.size_counts,) + tuple(counts[1:])
        SignalTap.on(rig).accel = spike

    def clear(self, rig):
        """Stop spiking."""
        SignalTap.on(rig).accel = None


class AccelSaturated(Injector):
    """The X axis reads its positive full scale (the 13-bit code saturates)."""

    FULL_SCALE_COUNTS = 4095

    def apply(self, rig):
        """Saturate X."""
        SignalTap.on(rig).accel = (
            lambda counts: (self.FULL_SCALE_COUNTS,) + tuple(counts[1:]))

    def clear(self, rig):
        """Release X."""
        SignalTap.on(rig).accel = None


class SpiFrameErrors(Injector):
    """The next `count` SPI frames are corrupted (write dropped, read garbled)."""

    def __init__(self, count):
        """Corrupt `count` frames."""
        self.count = int(count)

    def apply(self, rig):
        """Arm the frame errors."""
        rig.sca3000.inject_frame_errors(self.count)


class EncoderJump(Injector):
    """The left encoder count jumps by `counts` and keeps the offset (a counter glitch)."""

    def __init__(self, counts):
        """Jump the left count by `counts`."""
        self.counts = int(counts)

    def apply(self, rig):
        """Start the offset."""
        SignalTap.on(rig).encoders = lambda c: (c[0] + self.counts, c[1])

    def clear(self, rig):
        """Remove the offset."""
        SignalTap.on(rig).encoders = None


class EncoderStuck(Injector):
    """The left encoder count freezes at its present value (a broken channel)."""

    def apply(self, rig):
        """Freeze the left count."""
        held = {}

        def stuck(counts):
            held.setdefault('left', counts[0])
            return (held['left'], counts[1])
        SignalTap.on(rig).encoders = stuck

    def clear(self, rig):
        """Release it."""
        SignalTap.on(rig).encoders = None


class I2cNackBurst(Injector):
    """The MD25 NACKs the next `count` I2C transactions."""

    def __init__(self, count):
        """NACK `count` transactions."""
        self.count = int(count)

    def apply(self, rig):
        """Arm the NACKs."""
        rig.md25.inject_nack(self.count)


class I2cStuck(Injector):
    """The I2C bus is held (every transaction times out)."""

    def apply(self, rig):
        """Hold the bus."""
        rig.md25.set_stuck(True)

    def clear(self, rig):
        """Release the bus."""
        rig.md25.set_stuck(False)


class MotorDisconnected(Injector):
    """The left motor's leads are off: no volts reach it (modelled as 0 V at its terminals)."""

    def apply(self, rig):
        """Cut the left motor."""
        SignalTap.on(rig).volts = lambda v: (0.0, v[1])

    def clear(self, rig):
        """Reconnect it."""
        SignalTap.on(rig).volts = None


class BatterySag(Injector):
    """The battery sags to `volts` (the MD25 and the motors both see it)."""

    def __init__(self, volts):
        """Sag to `volts`."""
        self.volts = float(volts)
        self._before_v = None

    def apply(self, rig):
        """Lower the battery."""
        self._before_v = rig.simulator.battery_v
        rig.simulator.set_battery_v(self.volts)

    def clear(self, rig):
        """Restore it."""
        rig.simulator.set_battery_v(self._before_v)


class Md25PowerCycle(Injector):
    """The MD25 resets to its power-on state (a supply dip at full battery)."""

    def apply(self, rig):
        """Reset the board."""
        rig.md25.power_cycle()


class Md25Brownout(Injector):
    """The MD25's supply drops to `volts` (below its logic threshold it also resets)."""

    def __init__(self, volts=4.0):
        """Drop the board's supply to `volts`."""
        self.volts = float(volts)

    def apply(self, rig):
        """Drop the supply."""
        rig.md25.inject_brownout(self.volts)

    def clear(self, rig):
        """Return the supply to the battery's."""
        rig.md25.battery_v = rig.simulator.battery_v


class StepperStall(Injector):
    """The stepper board's stall detector trips (the load jammed)."""

    def apply(self, rig):
        """Trip the stall."""
        rig.stepper.inject_stall()


class StepperLostSteps(Injector):
    """The stepper load falls `count` steps behind its pulses."""

    def __init__(self, count):
        """Lose `count` steps."""
        self.count = int(count)

    def apply(self, rig):
        """Report the lost steps to the firmware."""
        rig.stepper.report_lost_steps(self.count)


@dataclasses.dataclass
class Timed:
    """One injector with its start (s of simulated time) and duration (None = permanent)."""

    injector: Injector
    start_s: float
    duration_s: float = None
    applied: bool = False
    cleared: bool = False


class FaultPlan:
    """Injectors applied and cleared on the simulated clock."""

    def __init__(self, entries=()):
        """Hold `entries`, a sequence of `Timed`."""
        self.entries = [dataclasses.replace(e) for e in entries]

    @property
    def onset_s(self):
        """Return the earliest start, s (None for an empty plan)."""
        return min((e.start_s for e in self.entries), default=None)

    def update(self, rig, t_s):
        """Apply what starts and clear what ends at or before `t_s`."""
        for entry in self.entries:
            if not entry.applied and t_s >= entry.start_s - 1e-9:
                entry.injector.apply(rig)
                entry.applied = True
            if (entry.applied and not entry.cleared and entry.duration_s is not None
                    and t_s >= entry.start_s + entry.duration_s - 1e-9):
                entry.injector.clear(rig)
                entry.cleared = True
