"""
The sca3000_imu node: the SCA3000 accelerometer and the tilt estimate.

At `rate` it reads the SCA3000 (spidev bus/device, mode, clock by parameter) and
publishes `imu/data_raw` (specific force in the body frame, m/s^2, REP 145:
orientation and angular velocity not reported) and `imu/data`: the core
`TiltEstimator` fed with the sample, the latest wheel angles from `joint_states`,
the volts the MD25 applies for the latest `wheel_cmd` (whole speed bytes at the
vehicle's battery voltage) and the payload position; orientation = the pitch
as a quaternion about +y, angular_velocity.y = the tilt rate, covariances from
the filter. A wheel sample older than `sensor_timeout` is passed to the filter
as dropped; a command older than `command_timeout` counts as 0 V (what the MD25
driver applies then).

SPI errors are retried by the driver and counted; `error_limit` failed reads in
a row put the sensor in a fault (diagnostics ERROR, re-initialisation every
`reconnect_period` s) while the estimate keeps running on the encoders alone,
its variances growing. `ImuIo` is shared with the `sim` node. It starts and feeds
the filter exactly as `control_loop.BalanceLoop` feeds its own (reset on the first
encoder sample at the accelerometer's tilt, non-finite inputs dropped), so that the
graph's imu/data equals the loop's estimate for the same samples and volts.

The filter predicts the body's accelerations from the payload mass it is built for,
and that mass decides whether the robot balances more than the controller's does:
`payload_mass_kg` (the controller's parameter, same spec; config/robot.yaml shows,
commented, a `/**` section that sets it for both) builds it for the payload carried. At start it is
built before the first sample; a change at run time is designed in a process of its
own while the old filter runs, and taken between two samples, the estimate carried
over. `diagnostics` shows the mass in force (`payload_mass_kg`) and the design's
progress.
"""

import math

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.control.loop_params import payload_mass_spec
from twowheel_ros.control.payload_redesign import tilt_filter_for_payload
from twowheel_ros.control.period import CONTROL_RATE_HZ
from twowheel_ros.devices.md25.output import quantised_volts
from twowheel_ros.devices.sca3000.driver import SPI_MAX_HZ
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.device_io.imu_io import _check_axis_map
from twowheel_ros.ros.device_io.imu_io import IMU_IO_PARAMS
from twowheel_ros.ros.device_io.imu_io import ImuIo
from twowheel_ros.ros.device_io.imu_io import make_connect
from twowheel_ros.ros.device_io.imu_io import TRANSPORTS
from twowheel_ros.ros.device_io.imu_io import VARIANTS
from twowheel_ros.ros.infra import cdr_reader
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.polled_input import PolledInputs
from twowheel_ros.ros.infra.qos import qos_for

IMU_NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', CONTROL_RATE_HZ, 'sample and estimate rate', 'Hz', 1.0, 1000.0,
              read_only=True),
    ParamSpec('transport', 'spidev', 'how to reach the SCA3000', choices=TRANSPORTS,
              read_only=True),
    ParamSpec('spi_bus', 0, 'spidev bus number (/dev/spidev<bus>.<device>)', '', 0, 255,
              read_only=True),
    ParamSpec('spi_device', 0, 'spidev chip select', '', 0, 255, read_only=True),
    ParamSpec('spi_mode', 0, 'SPI mode', '', 0, 3, read_only=True),
    ParamSpec('spi_speed_hz', 1000000, 'SPI clock', 'Hz', 1000, SPI_MAX_HZ, read_only=True),
    ParamSpec('variant', '', 'SCA3000 variant; empty = imu.variant of the vehicle file',
              choices=VARIANTS, read_only=True),
    ParamSpec('axis_map', ['x', 'y', 'z'],
              'sensor axis (with sign) along body x, y, z, e.g. [y, -x, z]',
              read_only=True, check=_check_axis_map),
    ParamSpec('calibration_file', '',
              'calibration.yaml of twowheel_commission (axis map, offsets, mounting pitch, '
              'balance trim; its axis map replaces axis_map); empty = none', read_only=True),
    ParamSpec('sensor_timeout', 0.05, 'wheel angles older than this are dropped', 's',
              0.001, 10.0),
    ParamSpec('command_timeout', 0.25, 'wheel_cmd older than this counts as 0 V', 's',
              0.01, 10.0),
) + IMU_IO_PARAMS


class Sca3000ImuNode(GraphNode):
    """The sca3000_imu node: parameters, joint_states/wheel_cmd inputs, an ImuIo."""

    def __init__(self, emulator=None, **node_kwargs):
        """
        Declare parameters, build the estimator and the sensor, start the timer.

        `emulator` (a `Sca3000Emulator`) is used with `transport: emulator`; one
        at rest (+1 g on z) is created if None.
        """
        super().__init__('sca3000_imu', **node_kwargs)
        values = declare_params(self, IMU_NODE_PARAMS)
        self.values = values
        params = load_vehicle_params(resolve_vehicle_params_file(values['vehicle_params_file']))
        # Its default and range come from the vehicle file: declared once that is read.
        payload_spec = payload_mass_spec(params)
        values.update(declare_params(self, (payload_spec,)))
        variant = values['variant'] or params.imu_variant
        if values['transport'] == 'emulator' and emulator is None:
            emulator = Sca3000Emulator(variant)
            emulator.set_sample(0, 0, round(emulator.counts_per_g))
        self.emulator = emulator
        self._battery_v = params.motor_battery_voltage
        period_s = 1.0 / values['rate']
        if values['transport'] == 'spidev':
            hw_id = f'SCA3000-{variant} /dev/spidev{values["spi_bus"]}.{values["spi_device"]}'
        else:
            hw_id = f'SCA3000-{variant} in-process emulator'
        self.io = ImuIo(self, make_connect(values, variant, emulator),
                        tilt_filter_for_payload(params, values['payload_mass_kg'], period_s),
                        {spec.name: values[spec.name] for spec in IMU_IO_PARAMS}, hw_id)
        self._validator = ParamValidator(self, IMU_NODE_PARAMS + (payload_spec,),
                                         self._set_param)
        self._wheels = None
        self._wheels_s = None
        self._payload_q = None
        self._cmd = None
        self._cmd_s = None
        # The filter uses the newest of each at its tick: take them there, as bytes.
        self._inputs = PolledInputs(self)
        self._inputs.subscribe(JointState, 'joint_states', self._on_joint_states,
                               qos_for('joint_states'), reader=cdr_reader.joint_state)
        self._inputs.subscribe(Float64MultiArray, 'wheel_cmd', self._on_wheel_cmd,
                               qos_for('wheel_cmd'), reader=cdr_reader.float64_multi_array)
        self.io.start(self.now_s())
        self._timer = self.create_timer(period_s, self._tick)
        self.get_logger().info(f'sca3000_imu on {hw_id} at {values["rate"]:.0f} Hz, tilt '
                               f'filter for a payload of {values["payload_mass_kg"]:g} kg')

    def _set_param(self, name, value):
        self.values[name] = value
        self.io.set_setting(name, value)

    def _on_joint_states(self, msg):
        try:
            wheels = conversions.wheel_angles_from_joint_state(msg)
            payload = conversions.payload_from_joint_state(msg)
        except ValueError as exc:
            self.get_logger().warning(f'joint_states ignored: {exc}', throttle_duration_sec=1.0)
            return
        if wheels is not None:
            self._wheels = wheels[0]
            self._wheels_s = self.now_s()
        if payload is not None:
            self._payload_q = payload[0]

    def _on_wheel_cmd(self, msg):
        try:
            volts = conversions.wheel_cmd_volts(msg, math.inf)
        except ValueError:
            # md25_driver logs and rejects it; here it just is not used.
            return
        self._cmd = volts
        self._cmd_s = self.now_s()

    def _tick(self):
        self._inputs.take()
        now_ns = self.now_ns()
        now_s = now_ns * 1e-9
        wheels = self._wheels
        if wheels is not None and now_s - self._wheels_s > self.values['sensor_timeout']:
            wheels = None
        volts = (0.0, 0.0)
        if self._cmd is not None and now_s - self._cmd_s <= self.values['command_timeout']:
            volts = self._cmd
        # What the MD25 applies for it: whole speed bytes at the nominal battery
        # voltage, as BalanceLoop assumes when it knows no battery reading.
        battery_v = self._battery_v
        volts = tuple(quantised_volts(v, battery_v) for v in volts)
        stamp = conversions.stamp_from_ns(now_ns)
        self.io.sample(stamp, now_s, wheels, volts, self._payload_q)
        self.io.maybe_publish_diagnostics(stamp, now_s)

    def on_shutdown(self):
        """Nothing to make safe: the sensor only reads (run_node calls this)."""
        self.get_logger().debug('sca3000_imu stopping')
        self.io.close()

    def destroy_node(self):
        """Stop a filter design in the making, then destroy the node."""
        self.io.close()
        super().destroy_node()


def main(args=None):
    """Run the sca3000_imu node."""
    return run_node(Sca3000ImuNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
