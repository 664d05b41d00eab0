"""
The robot the commissioning steps talk to: the project's drivers and an operator.

`Robot` holds an `Md25Driver`, an `Sca3000Driver` and a `StepperLink` (not yet
initialised: `check` does that), an `operator` (who places the robot and answers
what they see), `advance(duration_s)` (the time the steps wait between bus
transactions) and `clock()`. `open_hardware_robot` opens the real buses (smbus2,
spidev, pyserial); `open_sim_robot` opens the same drivers on the emulated devices
of the simulated robot (`sim.rig.SimRig`), which waits by stepping its physics.
"""

import time

from twowheel_ros.commission.operators import SimOperator
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.driver import Sca3000Error
from twowheel_ros.devices.stepper.driver import StepperError
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.sim.rig import SimRig
from twowheel_ros.sim.simulator import SimConfig


class Robot:
    """The drivers of one robot, its operator and its notion of waiting."""

    def __init__(self, md25_bus, md25_driver, imu, stepper, operator, advance, clock,
                 close=None, rig=None):
        """Hold the opened parts; `md25_bus` is the raw smbus-like bus (for the scan)."""
        self.md25_bus = md25_bus
        self.md25 = md25_driver
        self.imu = imu
        self.stepper = stepper
        self.operator = operator
        self._advance = advance
        self.clock = clock
        self._close = close
        self.rig = rig

    @property
    def simulated(self):
        """Return True for the simulated robot."""
        return self.rig is not None

    def advance(self, duration_s):
        """Let duration_s pass (sleep on the robot, physics steps in the simulator)."""
        self._advance(duration_s)

    def stop_motors(self):
        """Command 0 V on both motors; errors are left to the caller's report."""
        self.md25.write_speeds(0, 0)

    def close(self):
        """Stop the motors where possible and close the buses."""
        try:
            if self.md25.mode is not None:
                self.stop_motors()
        finally:
            if self._close is not None:
                self._close()


def open_sim_robot(sim_params, wiring=None, rig_settings=None, seed=0):
    """
    Open the drivers on the simulated robot built from vehicle `sim_params`.

    `wiring` is a `sim.wiring.Wiring`; `rig_settings` (dict) may set `md25_address`,
    `md25_revision`, `sca3000_revid`, `battery_v`, `imu_variant` (the part fitted,
    whatever the vehicle file says) and `md25_unplugged` (no answer at any address) to
    build a robot with those faults.
    """
    settings = dict(rig_settings or {})
    config = SimConfig(seed=seed, battery_v=settings.pop('battery_v', None),
                       imu_variant=settings.pop('imu_variant', None))
    rig = SimRig(sim_params, config, md25_revision=settings.pop('md25_revision', 4),
                 md25_address=settings.pop('md25_address', 0x58), wiring=wiring)
    if settings.pop('md25_unplugged', False):
        # No 7-bit address matches: every transaction is refused as by an empty bus.
        rig.md25.address = -1
    if 'sca3000_revid' in settings:
        rig.sca3000.revid = settings.pop('sca3000_revid')
    if settings:
        raise ValueError(f'unknown simulated-rig settings: {", ".join(sorted(settings))}')
    md25 = Md25Driver(Md25I2c(rig.md25_bus, name='simulated MD25'), clock=rig.clock)
    imu = Sca3000Driver(rig.sca3000_spi, variant=sim_params.imu_variant)
    stepper = StepperLink(rig.stepper_port)
    return Robot(rig.md25_bus, md25, imu, stepper, SimOperator(rig), rig.advance, rig.clock,
                 close=rig.close, rig=rig)


def open_hardware_robot(vehicle, operator, i2c_bus='/dev/i2c-1', md25_address=0x58,
                        spi_bus=0, spi_device=0, stepper_port='/dev/ttyACM0'):
    """Open the real buses (smbus2, spidev, pyserial); errors name what could not open."""
    import smbus2
    try:
        bus = smbus2.SMBus(i2c_bus)
    except (OSError, FileNotFoundError) as err:
        raise OSError(f'cannot open the I2C bus {i2c_bus}: {err} (is i2c enabled, and may '
                      f'this user open the device file? try: ls -l {i2c_bus})') from err
    md25 = Md25Driver(Md25I2c(bus, address=md25_address, name=str(i2c_bus)))
    try:
        imu = Sca3000Driver.open_spidev(spi_bus, spi_device, variant=vehicle.imu_variant)
    except (Sca3000Error, OSError) as err:
        bus.close()
        raise OSError(f'cannot open SPI /dev/spidev{spi_bus}.{spi_device}: {err} (is SPI '
                      f'enabled, and may this user open the device file?)') from err
    try:
        stepper = StepperLink.open_serial(stepper_port)
    except (StepperError, OSError) as err:
        bus.close()
        raise OSError(f'cannot open the stepper serial port {stepper_port}: {err} (is the '
                      f'board plugged in, and is this user in the dialout group?)') from err

    def close():
        stepper.close()
        bus.close()

    pace = {'deadline_s': None}

    def advance(duration_s):
        # Paced on deadlines, so the bus time of each sample is inside its period; after
        # a stall of more than 0.1 s the pacing restarts from now.
        now = time.monotonic()
        deadline = (pace['deadline_s'] if pace['deadline_s'] is not None else now)
        deadline += duration_s
        if deadline < now - 0.1:
            deadline = now
        time.sleep(max(0.0, deadline - now))
        pace['deadline_s'] = deadline

    return Robot(bus, md25, imu, stepper, operator, advance, time.monotonic, close=close)
