"""
Pair the sensor messages of one control sample and hand each sample to the loop once.

The balance controller gets its sample in two messages: the wheel angles
(joint_states) and the tilt (imu/data), both stamped with the sample's time. In
lockstep (doc/architecture.md, ROS graph rules) it steps once per sample, when both
halves of the same stamp are in; a sample the sim re-sends (same stamps) is
answered with the same command, not a second step. On the timer it steps on the
newest data, and a sample already used is handed to the loop as missing (None), so
the estimator predicts instead of fusing the same sample twice. `SamplePairing`
holds that logic, free of ROS.
"""

import dataclasses

from twowheel_ros.control.control_loop import Measurement

NS_PER_S = 1_000_000_000
# Complete samples in a row older than the last one computed: the sensor side restarted
# (its clock began again). One alone is a stray, ignored.
RESTART_SAMPLES = 3
# Lone halves kept at most (a longer gap restarts the estimate instead).
LONE_LIMIT = 64


@dataclasses.dataclass(frozen=True)
class SampleDecision:
    """
    What to do with the messages in: `step` at stamp_ns, `resend` the last command, or wait.

    `restart`: the sensor side's time began again at stamp_ns (a restarted driver or sim).
    """

    action: str
    stamp_ns: int = None


WAIT = SampleDecision('wait')


class SamplePairing:
    """The newest wheels, tilt and payload samples, and which of them the loop has used."""

    def __init__(self, keep_lone=False):
        """
        Create with no sample.

        With `keep_lone` (stepping on samples) the half of a sample whose other half
        never came is kept for `lone_halves`, so that the estimator can fuse it.
        """
        self.wheels = None    # ((left, right) rad, stamp ns)
        self.tilt = None      # (TiltEstimate, specific force (fx, fy, fz) or None, stamp ns)
        self.payload = None   # (Q m, stamp ns)
        self._fresh_wheels = False
        self._fresh_tilt = False
        self._used_ns = (None, None)
        self.last_computed_ns = None
        self.mismatches = 0
        self.resends = 0
        self.restarts = 0
        self._older_in_a_row = 0
        self._keep_lone = keep_lone
        self._lone = {}       # stamp ns -> {'wheels': (l, r)} and/or {'accel': (fx, fy, fz)}

    @property
    def ready(self):
        """Return True once wheels and tilt have both arrived at least once."""
        return self.wheels is not None and self.tilt is not None

    def put_wheels(self, angles_rad, stamp_ns):
        """Store the wheel encoder angles (rad, relative to the body) of a sample."""
        if self._fresh_wheels:
            self._keep('wheels', self.wheels[0], self.wheels[1])
        self.wheels = (tuple(angles_rad), stamp_ns)
        self._fresh_wheels = True

    def put_tilt(self, tilt, accel_mps2, stamp_ns):
        """Store a sample's TiltEstimate and its specific force (or None)."""
        if self._fresh_tilt:
            self._keep('accel', self.tilt[1], self.tilt[2])
        self.tilt = (tilt, accel_mps2, stamp_ns)
        self._fresh_tilt = True

    def _keep(self, kind, value, stamp_ns):
        last = self.last_computed_ns
        if not self._keep_lone or value is None or (last is not None and stamp_ns <= last):
            return
        if len(self._lone) >= LONE_LIMIT:
            del self._lone[min(self._lone)]
        self._lone.setdefault(stamp_ns, {})[kind] = value

    def lone_halves(self, after_ns, before_ns):
        """Return {stamp ns: {'wheels' or 'accel': value}} kept between the two; forget all."""
        lone = {k: v for k, v in self._lone.items() if after_ns < k < before_ns}
        self._lone = {}
        return lone

    def put_payload(self, q_m, stamp_ns):
        """Store the payload stroke Q (m) of a sample."""
        self.payload = (q_m, stamp_ns)

    def offer_again(self):
        """Treat the stored halves as new (the sample a waiting sim holds may be here)."""
        if self.ready:
            self._fresh_wheels = self._fresh_tilt = True

    def decide(self):
        """Return the SampleDecision for the halves in (lockstep rule, module docstring)."""
        if not (self._fresh_wheels and self._fresh_tilt):
            return WAIT
        wheel_ns = self.wheels[1]
        tilt_ns = self.tilt[2]
        if wheel_ns != tilt_ns:
            self.mismatches += 1
            # Keep the newer one and wait for its partner.
            if wheel_ns > tilt_ns:
                self._keep('accel', self.tilt[1], tilt_ns)
                self._fresh_tilt = False
            else:
                self._keep('wheels', self.wheels[0], wheel_ns)
                self._fresh_wheels = False
            return WAIT
        self._fresh_wheels = self._fresh_tilt = False
        last = self.last_computed_ns
        if last is not None and wheel_ns <= last:
            if wheel_ns == last:
                self.resends += 1
                return SampleDecision('resend', wheel_ns)
            self._older_in_a_row += 1
            if self._older_in_a_row < RESTART_SAMPLES:
                return WAIT
            self._older_in_a_row = 0
            self.restarts += 1
            return SampleDecision('restart', wheel_ns)
        self._older_in_a_row = 0
        return SampleDecision('step', wheel_ns)

    def computed(self, stamp_ns):
        """Note that the command for the sample at stamp_ns has left."""
        self.last_computed_ns = stamp_ns

    def measurement(self, use_imu_tilt):
        """
        Return the Measurement for a step on the newest halves; mark them used.

        With `use_imu_tilt` (or when imu/data carried no specific force) the loop
        controls on the tilt estimate; else it runs its own filter on the force.
        """
        wheels, wheel_ns = self.wheels
        tilt, accel, tilt_ns = self.tilt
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
