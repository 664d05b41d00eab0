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
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.control.estimator import TiltEstimator
from twowheel_ros.devices.md25.output import FULL_SCALE
from twowheel_ros.devices.md25.output import volts_to_speed
from twowheel_ros.devices.sca3000.driver import parse_axis_map
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.driver import Sca3000Error
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.device_link import DeviceLink
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.qos import qos_for

TRANSPORTS = ('spidev', 'emulator')
VARIANTS = ('', 'd01', 'e02', 'e04', 'e05')


def _check_axis_map(value):
    parse_axis_map(list(value))


IMU_IO_PARAMS = (
    ParamSpec('frame_id', conversions.IMU_FRAME, 'frame of the IMU messages', read_only=True),
    ParamSpec('error_limit', 5, 'failed reads in a row before the sensor fault', '', 1, 1000),
    ParamSpec('reconnect_period', 1.0, 'time between re-initialisations in a fault', 's',
              0.05, 60.0),
    ParamSpec('diagnostics_period', 0.5, 'time between diagnostics', 's', 0.01, 60.0),
)

IMU_NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', 200.0, 'sample and estimate rate', 'Hz', 1.0, 1000.0, read_only=True),
    ParamSpec('transport', 'spidev', 'how to reach the SCA3000', choices=TRANSPORTS,
              read_only=True),
    ParamSpec('spi_bus', 0, 'spidev bus number (/dev/spidev<bus>.<device>)', '', 0, 255,
              read_only=True),
    ParamSpec('spi_device', 0, 'spidev chip select', '', 0, 255, read_only=True),
    ParamSpec('spi_mode', 0, 'SPI mode', '', 0, 3, read_only=True),
    ParamSpec('spi_speed_hz', 1000000, 'SPI clock', 'Hz', 1000, 8000000, read_only=True),
    ParamSpec('variant', '', 'SCA3000 variant; empty = imu.variant of the vehicle file',
              choices=VARIANTS, read_only=True),
    ParamSpec('axis_map', ['x', 'y', 'z'],
              'sensor axis (with sign) along body x, y, z, e.g. [y, -x, z]',
              read_only=True, check=_check_axis_map),
    ParamSpec('sensor_timeout', 0.05, 'wheel angles older than this are dropped', 's',
              0.001, 10.0),
    ParamSpec('command_timeout', 0.25, 'wheel_cmd older than this counts as 0 V', 's',
              0.01, 10.0),
) + IMU_IO_PARAMS


class ImuIo(DeviceLink):
    """
    The SCA3000 side of the graph: sample, estimate, publish, diagnose.

    `connect()` returns an initialised `Sca3000Driver` or raises
    `Sca3000Error`/`OSError`; `estimator` is a `TiltEstimator` updated once per
    `sample()` call; `settings` holds the IMU_IO_PARAMS values.
    """

    DEVICE = 'SCA3000'
    CONNECT_ERRORS = (Sca3000Error, OSError, ValueError)
    CONNECT_VERB = 'initialise'
    FAULT_ACTION = 'estimating on the encoders alone, '

    def __init__(self, node, connect, estimator, settings, hardware_id):
        """Create the publishers on `node`; do not touch the device yet."""
        self._init_link(node, connect, settings, hardware_id)
        self.estimator = estimator
        self.driver = None
        self.dropped_wheel_samples = 0
        self.accel_mps2 = None
        self.estimate = None
        self._initialised = False
        accel_var = estimator.config.accel_noise_mps2 ** 2
        self.accel_variance = accel_var
        self._raw_pub = node.create_publisher(Imu, 'imu/data_raw', qos_for('imu/data_raw'))
        self._est_pub = node.create_publisher(Imu, 'imu/data', qos_for('imu/data'))
        self._diag_pub = node.create_publisher(
            DiagnosticArray, 'diagnostics', qos_for('diagnostics'))

    def start(self, now_s):
        """Initialise the sensor; a failure starts in the fault state, retrying."""
        self._next_diag_s = now_s
        self._try_connect(now_s, first=True)

    def _attach(self, driver):
        self.driver = driver

    def read_accel(self, now_s):
        """Read the specific force (body frame, m/s^2); None on an error or in a fault."""
        if self.faulted or self.driver is None:
            if self._next_reconnect_s is None or now_s >= self._next_reconnect_s:
                self._try_connect(now_s)
            if self.faulted or self.driver is None:
                return None
        try:
            accel = self.driver.read_accel_body_mps2()
        except Sca3000Error as exc:
            self._count_error(exc, 'reads')
            return None
        self.consecutive_errors = 0
        return accel

    def sample(self, stamp, now_s, wheel_rel_rad, applied_volts, payload_q_m):
        """
        Read, estimate and publish one sample; return the TiltEstimate.

        `wheel_rel_rad` (left, right) or None when stale, `applied_volts` the
        volts applied during the period that just ended, `payload_q_m` Q or None.
        """
        accel = self.read_accel(now_s)
        frame = self.settings['frame_id']
        if accel is not None:
            self.accel_mps2 = accel
        if accel is not None and heard(self._raw_pub):
            self._raw_pub.publish(
                conversions.imu_raw_msg(stamp, frame, accel, self.accel_variance))
        if wheel_rel_rad is None:
            self.dropped_wheel_samples += 1
        accel_xz = None if accel is None else (accel[0], accel[2])
        if not self._initialised and wheel_rel_rad is not None:
            # Start where BalanceLoop.step starts its own filter (the same code path,
            # so that both estimates agree sample for sample): at the tilt the
            # specific force implies and on the first encoder angles.
            theta0 = 0.0
            if accel_xz is not None and all(math.isfinite(v) for v in accel_xz):
                theta0 = naive_tilt(*accel_xz)
            self.estimator.reset(theta0, wheel_rel_rad)
            self._initialised = True
        if accel_xz is not None and not all(math.isfinite(v) for v in accel_xz):
            accel_xz = None
        if wheel_rel_rad is not None and not all(math.isfinite(v) for v in wheel_rel_rad):
            wheel_rel_rad = None
        est = self.estimator.update(accel_xz, wheel_rel_rad, applied_volts, payload_q_m)
        self.estimate = est
        if (math.isfinite(est.theta_rad) and math.isfinite(est.rate_rad_s)
                and heard(self._est_pub)):
            self._est_pub.publish(conversions.imu_estimate_msg(
                stamp, frame, est.theta_rad, est.rate_rad_s, est.theta_var, est.rate_var,
                accel, self.accel_variance if accel is not None else None))
        return est

    def publish_last(self, stamp):
        """Publish the last raw sample and estimate again with `stamp` (lockstep re-offer)."""
        frame = self.settings['frame_id']
        accel = self.accel_mps2
        if accel is not None and heard(self._raw_pub):
            self._raw_pub.publish(
                conversions.imu_raw_msg(stamp, frame, accel, self.accel_variance))
        est = self.estimate
        if est is not None and heard(self._est_pub):
            self._est_pub.publish(conversions.imu_estimate_msg(
                stamp, frame, est.theta_rad, est.rate_rad_s, est.theta_var, est.rate_var,
                accel, self.accel_variance if accel is not None else None))

    def diagnostic(self, now_s):
        """Return the DiagnosticStatus of the sensor and the estimate."""
        est = self.estimate
        if self.faulted or self.driver is None:
            level, message = conversions.DIAG_ERROR, f'sensor fault: {self.fault_reason}'
        elif est is not None and not est.ok:
            level, message = conversions.DIAG_WARN, 'estimate not ok (no encoder data yet?)'
        else:
            level, message = conversions.DIAG_OK, 'running'
        values = {
            'theta_rad': '' if est is None else est.theta_rad,
            'rate_rad_s': '' if est is None else est.rate_rad_s,
            'theta_std_rad': '' if est is None else math.sqrt(max(est.theta_var, 0.0)),
            'accel_used': '' if est is None else est.accel_used,
            'innovation_sigma': '' if est is None else est.innovation_sigma,
            'dropped_wheel_samples': self.dropped_wheel_samples,
            **self.link_diagnostics(),
        }
        if self.driver is not None:
            for key, value in self.driver.stats.items():
                values[f'spi_{key}'] = value
        return conversions.diagnostic_status(
            'sca3000_imu: SCA3000', self.hardware_id, level, message, values)


def make_connect(values, variant, emulator=None):
    """Return the connect() callable of the SCA3000 for the node's parameter values."""
    kwargs = {'variant': variant, 'spi_mode': values['spi_mode'],
              'max_speed_hz': values['spi_speed_hz'], 'axis_map': list(values['axis_map'])}

    if values['transport'] == 'spidev':
        def connect():
            driver = Sca3000Driver.open(values['spi_bus'], values['spi_device'], **kwargs)
            driver.initialise()
            return driver
    else:
        def connect():
            driver = Sca3000Driver(emulator.spi_device(), **kwargs)
            driver.initialise()
            return driver
    return connect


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
                        TiltEstimator(params, period_s),
                        {spec.name: values[spec.name] for spec in IMU_IO_PARAMS}, hw_id)
        self._validator = ParamValidator(self, IMU_NODE_PARAMS, self._set_param)
        self._wheels = None
        self._wheels_s = None
        self._payload_q = None
        self._cmd = None
        self._cmd_s = None
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 qos_for('joint_states'))
        self.create_subscription(Float64MultiArray, 'wheel_cmd', self._on_wheel_cmd,
                                 qos_for('wheel_cmd'))
        self.io.start(self._now_s())
        self._timer = self.create_timer(period_s, self._tick)
        self.get_logger().info(f'sca3000_imu on {hw_id} at {values["rate"]:.0f} Hz')

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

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
            self._wheels_s = self._now_s()
        if payload is not None:
            self._payload_q = payload[0]

    def _on_wheel_cmd(self, msg):
        try:
            volts = conversions.wheel_cmd_volts(msg, math.inf)
        except ValueError:
            # md25_driver logs and rejects it; here it just is not used.
            return
        self._cmd = volts
        self._cmd_s = self._now_s()

    def _tick(self):
        now = self.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        wheels = self._wheels
        if wheels is not None and now_s - self._wheels_s > self.values['sensor_timeout']:
            wheels = None
        volts = (0.0, 0.0)
        if self._cmd is not None and now_s - self._cmd_s <= self.values['command_timeout']:
            volts = self._cmd
        # What the MD25 applies for it: whole speed bytes at the nominal battery
        # voltage, as BalanceLoop assumes when it knows no battery reading.
        battery_v = self._battery_v
        scale = battery_v / FULL_SCALE
        volts = tuple(volts_to_speed(v, battery_v) * scale for v in volts)
        stamp = now.to_msg()
        self.io.sample(stamp, now_s, wheels, volts, self._payload_q)
        self.io.maybe_publish_diagnostics(stamp, now_s)

    def on_shutdown(self):
        """Nothing to make safe: the sensor only reads (run_node calls this)."""
        self.get_logger().debug('sca3000_imu stopping')


def main(args=None):
    """Run the sca3000_imu node."""
    return run_node(Sca3000ImuNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
