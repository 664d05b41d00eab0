"""
The simulated robot behind its real device interfaces: the simulator joined to all emulators.

`SimRig(params, sim_config)` owns a `Simulator` and the three device emulators and
exposes the bus ends the real drivers open on the robot:

- `.md25_bus`: the MD25 emulator's smbus2-like front end (`md25.Md25Driver.open_i2c`
  style: `Md25Driver(Md25I2c(rig.md25_bus))`);
- `.sca3000_spi`: the SCA3000 emulator's spidev-like front end (`Sca3000Driver`);
- `.stepper_port`: the node-side end of a `serial_pipe` pair whose other end the
  stepper firmware emulator serves (`StepperLink`).

`advance(duration_s)` steps the physics at the simulator's rate (1 kHz). Each
physics step, in this order: the MD25 emulator's output stage advances and its
motor volts drive the plant; the stepper firmware advances and its step position
(pulse count) becomes the plant's payload step command; the plant steps; the
relative wheel angles go back to the MD25 as encoder counts and the motor
currents as its current registers (in `advance`, after its last step only: no bus
read can come in between); steps the plant lost are reported to the
firmware's stall hook; and, at the accelerometer's own sample rate (250 Hz for a
D01 in normal mode), the simulator's accelerometer codes are loaded into the
SCA3000 emulator's data registers. The home switch the firmware sees is the
plant's actual payload position at 0.

Drivers that time their checks (the MD25 encoder plausibility check) must be
given the rig's `clock` (simulated seconds), not the wall clock.

`wiring` (a `sim.wiring.Wiring`) builds the robot with wiring mistakes (crossed
motor channels, reversed motor leads or encoders, a turned accelerometer chip)
between the devices and the mechanics; the default is a correct build.

Ground truth: `true_state()`, `t_s`, and the parts themselves (`simulator`,
`md25`, `sca3000`, `stepper`). The MD25 battery follows changes of the
simulator's (`simulator.set_battery_v`); a brown-out injected on the MD25
emulator stays until then.
"""

import math
import threading

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import DEFAULT_MAX_ACCEL_STEPS_S2
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator
from twowheel_ros.sim.wiring import Wiring


class SimRig:
    """A `Simulator` wired to an MD25, an SCA3000 and a stepper-board emulator."""

    def __init__(self, params, sim_config=None, md25_revision=4, md25_address=0x58,
                 stepper_max_accel_steps_s2=DEFAULT_MAX_ACCEL_STEPS_S2, stepper_pty=False,
                 wiring=None):
        """
        Build the simulated robot for vehicle `params` and its three device emulators.

        With `stepper_pty` the stepper firmware is also served on a real pseudo-
        terminal, `.stepper_device` (a path for `serial.Serial`); `close()` ends it.
        """
        config = sim_config if sim_config is not None else SimConfig()
        self.params = params
        self.config = config
        self.wiring = wiring if wiring is not None else Wiring()
        self._miswired = not self.wiring.is_correct
        self.simulator = Simulator(params, config)
        self.dt_s = self.simulator.dt_s
        self._lock = threading.RLock()

        self.md25 = Md25Emulator(revision=md25_revision, address=md25_address,
                                 battery_v=self.simulator.battery_v)
        self.md25_bus = self.md25.i2c_bus()
        self._battery_synced_v = self.simulator.battery_v

        variant = self.simulator.accelerometer.variant
        self.sca3000 = Sca3000Emulator(variant)
        self.sca3000_spi = self.sca3000.spi_device()
        self._accel_phase_s = 0.0

        plant = self.simulator.plant
        limits = MotionLimits.from_params(params, stepper_max_accel_steps_s2)
        # The rig starts where the plant starts, with the position known.
        self.stepper = StepperEmulator(limits, position_steps=plant.payload_steps, homed=True,
                                       home_switch=lambda: plant.payload_steps <= 0)
        self.stepper_port, self._stepper_device_end = serial_pipe_pair('stepper')
        self.stepper.attach(self._stepper_device_end)
        self.stepper_pty = self.stepper.open_pty() if stepper_pty else None
        self.stepper_device = self.stepper_pty.device if stepper_pty else None
        self._lost_seen = plant.lost_steps

        self._feed_sensors()
        self._load_accel_sample()

    # ------------------------------------------------------------------ stepping
    @property
    def t_s(self):
        """Return the simulated time, s."""
        return self.simulator.t_s

    def clock(self):
        """Return the simulated time, s: the `clock` to give drivers that time things."""
        return self.simulator.t_s

    def step(self):
        """Advance one physics step with every device in the loop."""
        self._step(True)

    def _step(self, feed_md25):
        # Only the bus reads the MD25's encoder and current registers, and never in the
        # middle of `advance`: loading them after its last step alone changes nothing
        # a driver sees and saves four loads per 5 ms control period.
        with self._lock:
            sim = self.simulator
            dt = self.dt_s
            if sim.battery_v != self._battery_synced_v:
                # Only a change of the simulated battery is copied, so that a brown-out
                # injected on the MD25 emulator itself is not undone at the next step.
                self._battery_synced_v = sim.battery_v
                self.md25.battery_v = sim.battery_v
            self.md25.advance(dt)
            volts_1, volts_2 = self.md25.motor_volts()
            if self._miswired:
                volts_1, volts_2 = self.wiring.motor_volts(volts_1, volts_2)
            sim.set_motor_volts(volts_1, volts_2)
            self.stepper.advance(dt)
            sim.set_payload_step_command(self.stepper.step_position)
            sim.step()
            if feed_md25:
                self._feed_sensors()
            self._report_lost_steps()
            self._accel_phase_s += dt
            period = 1.0 / self.sca3000.sample_rate_hz
            if self._accel_phase_s >= period - 1e-9:
                self._accel_phase_s -= period
                self._load_accel_sample()

    def advance(self, duration_s):
        """Advance by duration_s, a whole number of physics steps."""
        duration_s = float(duration_s)
        n = round(duration_s / self.dt_s) if math.isfinite(duration_s) else -1
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
            raise ValueError(f'advance({duration_s}) is not a whole number of '
                             f'{self.dt_s} s physics steps')
        for i in range(n):
            self._step(i == n - 1)

    def refresh_sensors(self):
        """
        Load the encoder, current and accelerometer registers from the simulator now.

        For after the state was set by hand (a placed or released body), so that the next
        read does not return the sample of before.
        """
        with self._lock:
            self._feed_sensors()
            self._load_accel_sample()

    def _feed_sensors(self):
        sim = self.simulator
        left, right = sim.encoder_counts()
        # An ideal simulator gives fractional counts; the board's counters are whole.
        left, right = int(round(left)), int(round(right))
        current_l, current_r = sim.plant.motor_currents_a
        if self._miswired:
            left, right = self.wiring.encoder_counts(left, right)
            current_l, current_r = self.wiring.motor_currents(current_l, current_r)
        self.md25.set_encoders(left, right)
        self.md25.set_currents(abs(current_l), abs(current_r))

    def _load_accel_sample(self):
        codes = self.simulator.accel_counts()
        if self._miswired:
            codes = self.wiring.accel_codes(codes)
        self.sca3000.set_sample(*codes)

    def _report_lost_steps(self):
        plant = self.simulator.plant
        lost = plant.lost_steps - self._lost_seen
        if lost <= 0:
            return
        self._lost_seen = plant.lost_steps
        # Lost steps leave the command ahead of the load in the direction of travel.
        behind = plant.payload_step_command - plant.payload_steps
        self.stepper.report_lost_steps(lost if behind >= 0 else -lost)

    # ------------------------------------------------------------------ truth
    def true_state(self):
        """Return the simulator's ground truth (`simulator.TrueState`)."""
        with self._lock:
            return self.simulator.true_state()

    @property
    def payload_q_m(self):
        """Return the true payload stroke Q, m."""
        return self.simulator.plant.q[3]

    def close(self):
        """Close the stepper pipe (both ends) and the stepper pty, if any."""
        self.stepper_port.close()
        self._stepper_device_end.close()
        if self.stepper_pty is not None:
            self.stepper_pty.close()

    def __enter__(self):
        """Return the rig (closed on leaving the `with` block)."""
        return self

    def __exit__(self, *exc_info):
        """Close the rig."""
        self.close()
