"""
The linear_actuator node: the stepper screw that lifts the payload.

Talks to the step-generating microcontroller over its serial link
(`StepperLink`, port and baud by parameter). Takes `payload/target` (std_msgs/
Float64, Q in m), publishes the `payload_joint` state (Q in m, Q' in m/s) on
`joint_states` at `rate`, serves `linear_actuator/home` (std_srvs/Trigger: clear
faults, start homing), and reports position, target, limits, homing and the
device's latched faults (stall, lost steps, homing failed) on `diagnostics`.

A target outside the stroke is clamped to the soft limit (0..stroke) and counted
(WARN); a non-finite one is rejected. A new target is sent only when it differs
from the last sent one by at least one step, so a 200 Hz controller does not
flood the link. Link errors are retried by `StepperLink` and counted;
`error_limit` failures in a row put the node in a fault (ERROR) that reconnects
every `reconnect_period` s. On shutdown the actuator is braked to a stop.
`ActuatorIo` is shared with the `sim` node.
"""

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.stepper.emulator import StepperEmulator
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.devices.stepper.motion_profile import StepScale
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.device_io.actuator_io import ACTUATOR_IO_PARAMS
from twowheel_ros.ros.device_io.actuator_io import ActuatorIo
from twowheel_ros.ros.device_io.actuator_io import make_connect
from twowheel_ros.ros.device_io.actuator_io import TRANSPORTS
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.polled_input import PolledInputs

ACTUATOR_NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', 50.0, 'status poll and payload_joint publish rate', 'Hz', 1.0, 500.0,
              read_only=True),
    ParamSpec('transport', 'serial', 'how to reach the stepper board', choices=TRANSPORTS,
              read_only=True),
    ParamSpec('serial_port', '/dev/ttyACM0', 'serial port of the stepper board',
              read_only=True),
    ParamSpec('serial_baud', 38400, 'serial baud rate', 'baud', 1200, 1000000,
              read_only=True),
    ParamSpec('link_timeout', 0.05, 'wait for each reply before a retry', 's', 0.001, 5.0,
              read_only=True),
    ParamSpec('link_retries', 3, 'retries of a frame without a valid reply', '', 0, 20,
              read_only=True),
) + ACTUATOR_IO_PARAMS


class LinearActuatorNode(GraphNode):
    """The linear_actuator node: parameters, one timer at `rate`, an ActuatorIo."""

    def __init__(self, emulator=None, **node_kwargs):
        """
        Declare parameters, connect to the board, start the timer.

        With `transport: emulator` a `StepperEmulator` runs in-process behind an
        in-memory serial pipe (`emulator` may be given by tests).
        """
        super().__init__('linear_actuator', **node_kwargs)
        values = declare_params(self, ACTUATOR_NODE_PARAMS)
        self.values = values
        params = load_vehicle_params(resolve_vehicle_params_file(values['vehicle_params_file']))
        limits = MotionLimits.from_params(params, values['move_accel'])
        scale = StepScale.from_params(params)
        port = None
        if values['transport'] == 'emulator':
            if emulator is None:
                emulator = StepperEmulator(limits)
            host_end, device_end = serial_pipe_pair('stepper')
            emulator.attach(device_end)
            port = host_end
            hw_id = 'stepper in-process emulator'
        else:
            hw_id = f'stepper {values["serial_port"]} {values["serial_baud"]} baud'
        self.emulator = emulator
        # payload/target is sent at the next cycle anyway: take it at the tick.
        self._inputs = PolledInputs(self)
        self.io = ActuatorIo(self, make_connect(values, limits, port), limits, scale,
                             {spec.name: values[spec.name] for spec in ACTUATOR_IO_PARAMS},
                             hw_id, inputs=self._inputs)
        self._validator = ParamValidator(self, ACTUATOR_NODE_PARAMS, self.io.set_setting)
        self._last_tick_s = None
        self.io.start(self.now_s())
        self._timer = self.create_timer(1.0 / values['rate'], self._tick)
        self.get_logger().info(f'linear_actuator on {hw_id} at {values["rate"]:.0f} Hz, '
                               f'stroke {scale.stroke_m * 1e3:.1f} mm')

    def _tick(self):
        self._inputs.take()
        now_ns = self.now_ns()
        now_s = now_ns * 1e-9
        if self.emulator is not None:
            # No physics here: the in-process board's step generator runs on node time.
            if self._last_tick_s is not None and now_s > self._last_tick_s:
                self.emulator.advance(now_s - self._last_tick_s)
            self._last_tick_s = now_s
        self.io.cycle(conversions.stamp_from_ns(now_ns), now_s)

    def on_shutdown(self):
        """Brake the actuator to a stop (called by run_node on every exit path)."""
        self.io.shutdown()


def main(args=None):
    """Run the linear_actuator node."""
    return run_node(LinearActuatorNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
