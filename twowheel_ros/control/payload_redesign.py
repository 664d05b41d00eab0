"""
A payload redesign off the control loop: a design in a process of its own.

A new payload mass needs the controller's gain schedules and tilt filter designed
again (`design_for_payload`), or the driver side's tilt filter alone
(`tilt_filter_for_payload`): CPU that the loop's thread cannot spend, and which a
thread of the same process would take from it through the interpreter lock. A
worker process (spawned, so that no thread of the parent, DDS's
included, is copied into it) makes the design; the loop's owner asks for it between
two steps (`take`, constant time) and switches to it (the controller with
`BalanceLoop.adopt_payload_design`, the SCA3000 side with `ImuIo.adopt_estimator`).
The worker ends with each design.
"""

import concurrent.futures
import multiprocessing

from twowheel_ros.control.control_loop import design_for_payload
from twowheel_ros.control.control_loop import design_vehicle
from twowheel_ros.control.estimator import TiltEstimator


def tilt_filter_for_payload(vehicle, payload_mass_kg, period_s, config=None):
    """Return a TiltEstimator (EstimatorConfig `config`) of `vehicle` for a payload (kg)."""
    return TiltEstimator(design_vehicle(vehicle, payload_mass_kg), period_s, config)


class PayloadRedesign:
    """At most one payload design in the making; a newer request replaces an older one."""

    def __init__(self, design=design_for_payload):
        """
        Start without a worker: the first request spawns it.

        `design(vehicle, payload_mass_kg, *args)` makes the design (a module-level
        function, so that the worker can import it).
        """
        self._design = design
        self._pool = None
        self._job = None

    @property
    def pending_kg(self):
        """Return the payload mass (kg) being designed, or None."""
        return None if self._job is None else self._job[1]

    def submit(self, vehicle, payload_mass_kg, *args):
        """Start the design for a payload mass (kg); `args` follow it to `design`."""
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context('spawn'))
        if self._job is not None:
            # One already running finishes in the worker; its result is not used.
            self._job[0].cancel()
        mass = float(payload_mass_kg)
        future = self._pool.submit(self._design, vehicle, mass, *args)
        self._job = (future, mass)

    def take(self):
        """
        Return the finished PayloadDesign once, or None while none is ready.

        Raises RuntimeError with the reason when the design failed (the request is
        then dropped).
        """
        if self._job is None or not self._job[0].done():
            return None
        future, mass = self._job
        # The worker is not kept: an idle interpreter with numpy and scipy is memory a
        # small robot computer needs, and a payload changes rarely.
        self.close()
        error = future.exception()
        if error is not None:
            raise RuntimeError(f'the design for a payload of {mass:g} kg failed: {error}')
        return future.result()

    def close(self):
        """Stop the worker without waiting for a design in the making."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        self._job = None
