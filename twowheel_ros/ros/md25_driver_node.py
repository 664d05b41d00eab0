"""
The md25_driver node: the MD25 motor driver on the ROS graph.

Publishes `joint_states` (left/right wheel: encoder angle relative to the body, rad,
and its rate, rad/s) and `md25/encoder_ticks` (raw counts) at `rate`; takes
`wheel_cmd` volts; serves `md25_driver/reset_encoders` (std_srvs/Trigger); reports
battery, currents, bus errors, command timeouts and faults on `diagnostics`.

Safety: the MD25's own 2 s no-traffic timeout stays enabled (the driver's
initialise() turns it on where the firmware allows). On top of it, a command
older than `command_timeout` (s, node clock) sets 0 V and raises a WARN
diagnostic. A malformed `wheel_cmd` (not exactly 2 finite values within
`max_voltage`) is rejected, counted and logged; the node keeps running. Every bus
or data error is retried by the driver and counted; `error_limit` failed cycles
in a row escalate to a safe stop: 0 V is attempted, diagnostics go to ERROR, and
the node tries to reconnect every `reconnect_period` s (never a crash loop). On
shutdown, on every path, the motors are set to 0 V.

`Md25Io` holds all of that behind a small interface (`cycle`, `read_and_publish`,
`write_command`, `shutdown`) with the time passed in, so that the `sim` node runs
the same code against the emulated MD25 in simulated time.
"""

from twowheel_ros.control.period import CONTROL_RATE_HZ
from twowheel_ros.devices.md25.emulator import Md25Emulator
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.device_io.md25_io import check_counts_per_rev
from twowheel_ros.ros.device_io.md25_io import hardware_id
from twowheel_ros.ros.device_io.md25_io import make_connect
from twowheel_ros.ros.device_io.md25_io import MD25_IO_PARAMS
from twowheel_ros.ros.device_io.md25_io import Md25Io
from twowheel_ros.ros.device_io.md25_io import TRANSPORTS
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.polled_input import PolledInputs
from twowheel_ros.ros.infra.publish_rate import publish_rate_spec
from twowheel_ros.ros.infra.publish_rate import PublishSchedule

MD25_NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', CONTROL_RATE_HZ, 'encoder sample and command rate', 'Hz', 1.0, 1000.0,
              read_only=True),
    ParamSpec('transport', 'i2c', 'how to reach the MD25', choices=TRANSPORTS,
              read_only=True),
    ParamSpec('i2c_bus', '/dev/i2c-1', 'I2C bus: a number or a /dev/i2c-N path',
              read_only=True),
    ParamSpec('i2c_address', 0x58, '7-bit I2C address (0x58..0x5F)', '', 0x58, 0x5F,
              read_only=True),
    ParamSpec('serial_port', '/dev/ttyUSB0', 'serial port of the MD25 (serial mode)',
              read_only=True),
    ParamSpec('serial_baud', 38400, 'serial baud rate', 'baud', 1200, 1000000,
              read_only=True),
    ParamSpec('emulator_revision', 4, 'firmware revision of the in-process emulator',
              '', 0, 255, read_only=True),
    ParamSpec('calibration_file', '',
              'calibration.yaml of twowheel_commission (channel map, motor and encoder '
              'sense); empty = none', read_only=True),
    # The controller and the tilt filter take every sample at the default rates.
    publish_rate_spec('joint_states_rate', 200.0, 'joint_states and md25/encoder_ticks'),
) + MD25_IO_PARAMS


class Md25DriverNode(GraphNode):
    """The md25_driver node: parameters, one timer at `rate`, and an Md25Io."""

    def __init__(self, emulator=None, **node_kwargs):
        """
        Declare parameters, build the MD25 connection and start the timer.

        `emulator` (an `Md25Emulator`) is used with `transport: emulator`; tests
        pass their own to inject faults and read motor volts.
        """
        super().__init__('md25_driver', **node_kwargs)
        values = declare_params(self, MD25_NODE_PARAMS)
        self.values = values
        if values['transport'] == 'emulator' and emulator is None:
            emulator = Md25Emulator(revision=values['emulator_revision'],
                                    address=values['i2c_address'])
        self.emulator = emulator
        vehicle = load_vehicle_params(resolve_vehicle_params_file(values['vehicle_params_file']))
        settings = {spec.name: values[spec.name] for spec in MD25_IO_PARAMS}
        settings['counts_per_rev'] = check_counts_per_rev(values['counts_per_rev'], vehicle)
        # wheel_cmd is written at the next cycle anyway: take it at the tick.
        self._inputs = PolledInputs(self)
        self.io = Md25Io(self, make_connect(values, emulator), settings,
                         hardware_id(values), self.now_s, inputs=self._inputs)
        self._validator = ParamValidator(self, MD25_NODE_PARAMS, self._set_param)
        self._period_s = 1.0 / values['rate']
        self._last_tick_s = None
        self._joint_schedule = PublishSchedule()
        self.io.start(self.now_s())
        self._timer = self.create_timer(self._period_s, self._tick)
        self.get_logger().info(
            f'md25_driver on {self.io.hardware_id} at {values["rate"]:.0f} Hz, '
            f'command_timeout {values["command_timeout"]:.3f} s')

    def _set_param(self, name, value):
        self.values[name] = value
        self.io.set_setting(name, value)

    def _tick(self):
        self._inputs.take()
        now_ns = self.now_ns()
        now_s = now_ns * 1e-9
        if self.emulator is not None:
            # The in-process board has no physics: advance its clock (ramp, 2 s
            # timeout) by the time that has passed.
            if self._last_tick_s is not None and now_s > self._last_tick_s:
                self.emulator.advance(now_s - self._last_tick_s)
            self._last_tick_s = now_s
        self.io.cycle(conversions.stamp_from_ns(now_ns), now_s, publish=self._joint_schedule.due(
            now_s, self.values['joint_states_rate']))

    def on_shutdown(self):
        """Set the motors to 0 V (called by run_node on every exit path)."""
        self.io.shutdown()


def main(args=None):
    """Run the md25_driver node."""
    return run_node(Md25DriverNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
