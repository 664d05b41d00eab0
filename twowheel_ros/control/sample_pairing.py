"""
Pair the sensor messages of one control sample and hand each sample to the loop once.

The balance controller gets its sample in two messages: the wheel angles
(joint_states) and the tilt (imu/data), both stamped with the sample's time. In
lockstep (doc/architecture.md, ROS graph rules) it steps once per sample, when both
halves of the same stamp are in; a sample the sim re-sends (same stamps) is
answered with the same command, not a second step. A sample whose other half was
lost is stepped when the first half of a newer sample arrives (that half cannot
come any more): on the half in hand, the lost one held from the sample before, for
at most `MAX_HELD_SAMPLES` samples in a row. So the loop steps once per sample
period, as its filter and laws assume, however DDS loses a message. On the timer it
steps on the newest data, and a sample already used is handed to the loop as missing
(None), so the estimator predicts instead of fusing the same sample twice.
`SamplePairing` holds that logic, free of ROS.
"""

import dataclasses

from twowheel_ros.control.control_loop import Measurement

NS_PER_S = 1_000_000_000
# Samples in a row a lost half may be held for: beyond, the loop gets no step and the
# motor side's command timeout stops the motors.
MAX_HELD_SAMPLES = 2


@dataclasses.dataclass(frozen=True)
class SampleDecision:
    """What to do with the messages in: `step` at stamp_ns, `resend` the last command, or wait."""

    action: str
    stamp_ns: int = None


WAIT = SampleDecision('wait')


class SamplePairing:
    """The newest wheels, tilt and payload samples, and which of them the loop has used."""

    def __init__(self):
        """Create with no sample."""
        self.wheels = None    # ((left, right) rad, stamp ns)
        self.tilt = None      # (TiltEstimate, specific force (fx, fy, fz) or None, stamp ns)
        self.payload = None   # (Q m, stamp ns)
        self._fresh_wheels = False
        self._fresh_tilt = False
        self._used_ns = (None, None)
        self.last_computed_ns = None
        self.mismatches = 0
        self.resends = 0
        # A sample left with one half when a newer one began, or with none (the
        # stamps skip one): (stamp ns, the lost half's name or 'both', the wheels or
        # None, the tilt or None), stepped by decide().
        self._incomplete = None
        self._stepping = None
        self._held = {'wheels': 0, 'tilt': 0}
        self._used_wheels = None
        self._used_tilt = None
        self._interval_ns = None
        self.partial_steps = 0

    @property
    def ready(self):
        """Return True once wheels and tilt have both arrived at least once."""
        return self.wheels is not None and self.tilt is not None

    def put_wheels(self, angles_rad, stamp_ns):
        """Store the wheel encoder angles (rad, relative to the body) of a sample."""
        self._note_incomplete(stamp_ns)
        self.wheels = (tuple(angles_rad), stamp_ns)
        self._fresh_wheels = True

    def put_tilt(self, tilt, accel_mps2, stamp_ns):
        """Store a sample's TiltEstimate and its specific force (or None)."""
        self._note_incomplete(stamp_ns)
        self.tilt = (tilt, accel_mps2, stamp_ns)
        self._fresh_tilt = True

    def _note_incomplete(self, stamp_ns):
        """Keep the pending sample if `stamp_ns` begins a newer one before it was complete."""
        if not self.ready or self._fresh_wheels == self._fresh_tilt:
            return
        half = self.wheels if self._fresh_wheels else self.tilt
        pending_ns = half[-1]
        last = self.last_computed_ns
        if stamp_ns <= pending_ns or (last is not None and pending_ns <= last):
            return
        held = 'tilt' if self._fresh_wheels else 'wheels'
        if self._held[held] >= MAX_HELD_SAMPLES or self._used_tilt is None:
            return
        self._incomplete = (pending_ns, held, self.wheels if self._fresh_wheels else None,
                            self.tilt if self._fresh_tilt else None)

    def _note_lost_sample(self):
        """Step a sample both of whose halves were lost (the stamps skip one) on both held."""
        last = self.last_computed_ns
        if self._interval_ns is None or last is None or self._used_tilt is None:
            return
        newest = max(half[-1] for half, fresh in ((self.wheels, self._fresh_wheels),
                                                  (self.tilt, self._fresh_tilt)) if fresh) \
            if (self._fresh_wheels or self._fresh_tilt) else None
        if newest is None or newest - last < 1.5 * self._interval_ns:
            return
        if max(self._held.values()) >= MAX_HELD_SAMPLES:
            return
        self._incomplete = (last + self._interval_ns, 'both', None, None)

    def put_payload(self, q_m, stamp_ns):
        """Store the payload stroke Q (m) of a sample."""
        self.payload = (q_m, stamp_ns)

    def offer_again(self):
        """Treat the stored halves as new (the sample a waiting sim holds may be here)."""
        if self.ready:
            self._fresh_wheels = self._fresh_tilt = True

    def decide(self):
        """Return the SampleDecision for the halves in (lockstep rule, module docstring)."""
        if self._incomplete is None:
            self._note_lost_sample()
        if self._incomplete is not None:
            self._stepping = self._incomplete
            self._incomplete = None
            self.mismatches += 1
            self.partial_steps += 1
            return SampleDecision('step', self._stepping[0])
        if not (self._fresh_wheels and self._fresh_tilt):
            return WAIT
        wheel_ns = self.wheels[1]
        tilt_ns = self.tilt[2]
        if wheel_ns != tilt_ns:
            self.mismatches += 1
            # Keep the newer one and wait for its partner.
            if wheel_ns > tilt_ns:
                self._fresh_tilt = False
            else:
                self._fresh_wheels = False
            return WAIT
        self._fresh_wheels = self._fresh_tilt = False
        self._held = {'wheels': 0, 'tilt': 0}
        last = self.last_computed_ns
        if last is not None and wheel_ns <= last:
            if wheel_ns == last:
                self.resends += 1
                return SampleDecision('resend', wheel_ns)
            return WAIT
        return SampleDecision('step', wheel_ns)

    def computed(self, stamp_ns):
        """Note that the command for the sample at stamp_ns has left."""
        last = self.last_computed_ns
        if last is not None and stamp_ns > last:
            # The sample interval: the shortest step between two computed samples.
            gap = stamp_ns - last
            self._interval_ns = gap if self._interval_ns is None else min(self._interval_ns, gap)
        self.last_computed_ns = stamp_ns

    def measurement(self, use_imu_tilt):
        """
        Return the Measurement for a step on the newest halves; mark them used.

        With `use_imu_tilt` (or when imu/data carried no specific force) the loop
        controls on the tilt estimate; else it runs its own filter on the force. A
        step on an incomplete sample gets its half in hand; the lost half is the last
        one the loop used, marked not new (the filter predicts over it).
        """
        wheels, wheel_ns = self.wheels
        tilt, accel, tilt_ns = self.tilt
        if self._stepping is not None:
            _, held, wheels_in, tilt_in = self._stepping
            self._stepping = None
            for name in (('wheels', 'tilt') if held == 'both' else (held,)):
                self._held[name] += 1
            wheels, wheel_ns = wheels_in if wheels_in is not None else self._used_wheels
            tilt, accel, tilt_ns = tilt_in if tilt_in is not None else self._used_tilt
        self._used_wheels = (wheels, wheel_ns)
        self._used_tilt = (tilt, accel, tilt_ns)
        new_wheels = wheel_ns != self._used_ns[0]
        new_tilt = tilt_ns != self._used_ns[1]
        self._used_ns = (wheel_ns, tilt_ns)
        q = q_stamp_s = None
        if self.payload is not None:
            q, q_ns = self.payload
            q_stamp_s = q_ns / NS_PER_S
        return Measurement(
            wheel_rel_rad=wheels if new_wheels else None,
            accel_mps2=accel if new_tilt else None, payload_q_m=q,
            wheel_stamp_s=wheel_ns / NS_PER_S, accel_stamp_s=tilt_ns / NS_PER_S,
            payload_stamp_s=q_stamp_s,
            tilt=tilt if use_imu_tilt or accel is None else None,
            tilt_stamp_s=tilt_ns / NS_PER_S)
