"""
The SCA3000 side of the graph: accelerometer reads and the tilt filter to messages.

`ImuIo` is shared by the sca3000_imu node and the sim node. Its tilt filter is built
for the payload mass the node is told (`payload_mass_kg`, the controller's own spec);
a new mass at run time is designed in a process of its own and taken between two
samples, the estimate carried over.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu

from twowheel_ros.commission.calibrated_devices import CalibratedSca3000
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.control.payload_redesign import PayloadRedesign
from twowheel_ros.control.payload_redesign import tilt_filter_for_payload
from twowheel_ros.devices.sca3000.driver import check_spi_speed
from twowheel_ros.devices.sca3000.driver import DEFAULT_AT_REST_TOLERANCE_G
from twowheel_ros.devices.sca3000.driver import DEFAULT_STARTUP_DELAY_S
from twowheel_ros.devices.sca3000.driver import DEFAULT_STUCK_LIMIT
from twowheel_ros.devices.sca3000.driver import parse_axis_map
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.driver import Sca3000Error
from twowheel_ros.devices.sca3000.driver import Sca3000StuckError
from twowheel_ros.devices.sca3000.plausibility import AccelOutlierCheck
from twowheel_ros.devices.sca3000.variants import VARIANT_NAMES
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.cdr_writer import ImuWire
from twowheel_ros.ros.infra.device_link import DeviceLink
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.publish_rate import publish_rate_spec
from twowheel_ros.ros.infra.publish_rate import PublishSchedule
from twowheel_ros.ros.infra.qos import qos_for

TRANSPORTS = ('spidev', 'emulator')


# Accelerometer outliers keep the diagnostics at WARN this long after the last one.
OUTLIER_WARN_S = 10.0

# '' takes the variant of the vehicle file.
VARIANTS = ('',) + VARIANT_NAMES


def _check_axis_map(value):
    parse_axis_map(list(value))


IMU_IO_PARAMS = (
    ParamSpec('frame_id', conversions.IMU_FRAME, 'frame of the IMU messages', read_only=True),
    ParamSpec('error_limit', 5, 'failed reads in a row before the sensor fault', '', 1, 1000),
    ParamSpec('reconnect_period', 1.0, 'time between re-initialisations in a fault', 's',
              0.05, 60.0),
    ParamSpec('diagnostics_period', 0.5, 'time between diagnostics', 's', 0.01, 60.0),
    ParamSpec('quick_reconnect_time', 0.5,
              'for this long after a fault starts a reconnect is tried every sample, '
              'without the start-up delay (a short dropout back in the estimate at once); '
              'then every reconnect_period (0 = off)', 's', 0.0, 10.0),
    ParamSpec('burst_read', False,
              'X, Y, Z in one 6-byte frame (unverified on the part; off = a frame per axis)',
              read_only=True),
    ParamSpec('revision_check', True,
              'check every transaction with a STATUS and REVID read (catches a lost MISO)',
              read_only=True),
    ParamSpec('unlock_check', True, 'read STATUS after the unlock sequence to confirm it',
              read_only=True),
    ParamSpec('startup_delay', DEFAULT_STARTUP_DELAY_S,
              'wait before the first frame (after power-up or reset)', 's', 0.0, 1.0,
              read_only=True),
    ParamSpec('at_rest_tolerance', DEFAULT_AT_REST_TOLERANCE_G,
              'at start |f| must be 1 g within this (names the variant otherwise; 0 = off)',
              'g', 0.0, 0.5, read_only=True),
    # The raw specific force is for tools and recorders (config/robot.yaml: 50 Hz); the
    # filter uses every sample.
    publish_rate_spec('imu_raw_rate', 200.0, 'imu/data_raw'),
    ParamSpec('stuck_limit', DEFAULT_STUCK_LIMIT,
              'identical X, Y, Z samples in a row that mean stuck data registers, a read '
              'error each (0 = off; the in-process emulator holds one sample: off there)',
              'samples', 0, 100000, read_only=True),
    ParamSpec('outlier_magnitude', 1.0,
              'a sample whose |f| is farther than this from 1 g is counted as an outlier '
              '(0 = off)', 'g', 0.0, 10.0, read_only=True),
    ParamSpec('outlier_jump', 1.0,
              'a sample that differs from the one before by more than this on an axis is '
              'counted as an outlier (0 = off)', 'g', 0.0, 10.0, read_only=True),
)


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
        self.outlier_check = AccelOutlierCheck(
            self.settings['outlier_magnitude'], self.settings['outlier_jump'],
            estimator.params.gravity)
        self._outlier_seen_s = None
        self._fault_since_s = None
        self._stuck = False
        self._redesign = PayloadRedesign(tilt_filter_for_payload)
        self.payload_design_note = ''
        self._raw_pub = node.create_publisher(Imu, 'imu/data_raw', qos_for('imu/data_raw'))
        self._raw_schedule = PublishSchedule()
        # One message per stream, filled again for every sample (no allocation per sample).
        self._raw_msg = None
        # imu/data as CDR bytes packed into one template (no message object per sample).
        self._est_wire = ImuWire(self.settings['frame_id'])
        self._est_pub = node.create_publisher(Imu, 'imu/data', qos_for('imu/data'))
        self._diag_pub = node.create_publisher(
            DiagnosticArray, 'diagnostics', qos_for('diagnostics'))

    def set_setting(self, name, value):
        """Apply a run-time parameter change (already validated); a payload mass is designed."""
        if name == 'payload_mass_kg':
            self.request_payload_mass(value)
        else:
            super().set_setting(name, value)

    @property
    def payload_mass_kg(self):
        """Return the payload mass (kg) the filter in force is built for."""
        return self.estimator.params.payload_mass

    def request_payload_mass(self, payload_mass_kg):
        """
        Build the filter for another payload mass (kg) off the loop; keep this one meanwhile.

        `sample()` takes the new filter when it is ready. Asking for the mass in force
        drops a design in the making.
        """
        mass = float(payload_mass_kg)
        if mass == self.payload_mass_kg:
            self._redesign.close()
            self.payload_design_note = f'designed for {mass:g} kg'
            return
        est = self.estimator
        self._redesign.submit(est.params, mass, est.period_s, est.config)
        self.payload_design_note = f'designing for {mass:g} kg'
        self._log.info(f'payload_mass_kg={mass:g}: designing the tilt filter for it off the '
                       f'loop; the filter for {self.payload_mass_kg:g} kg holds until then')

    def adopt_estimator(self, estimator):
        """Switch to `estimator` (same states, another model); the estimate carries over."""
        if self._initialised:
            estimator.take_state(self.estimator)
        self.estimator = estimator

    def _take_payload_filter(self):
        # Constant time but for the one sample that switches filter.
        if self._redesign.pending_kg is None:
            return
        try:
            estimator = self._redesign.take()
        except RuntimeError as err:
            self.payload_design_note = str(err)
            self._log.error(f'{err}; the filter for {self.payload_mass_kg:g} kg holds')
            return
        if estimator is None:
            return
        self.adopt_estimator(estimator)
        self.payload_design_note = f'designed for {self.payload_mass_kg:g} kg'
        self._diag_now = True
        self._log.info(f'tilt filter now designed for a payload of {self.payload_mass_kg:g} kg')

    def close(self):
        """Stop a filter design in the making (the node is going away)."""
        self._redesign.close()

    def start(self, now_s):
        """Initialise the sensor; a failure starts in the fault state, retrying."""
        self._next_diag_s = now_s
        self._try_connect(now_s, first=True)

    def _attach(self, driver):
        self.driver = driver

    def _retry_plan(self):
        quick = self.settings['quick_reconnect_time']
        then = f'every {self.settings["reconnect_period"]:.2f} s'
        if quick and not self._stuck:
            return f'retrying every sample for {quick:g} s, then {then}'
        return f'retrying {then}'

    def read_accel(self, now_s):
        """Read the specific force (body frame, m/s^2); None on an error or in a fault."""
        if self.faulted or self.driver is None:
            if self._fault_since_s is None:
                self._fault_since_s = now_s
            quick = now_s - self._fault_since_s < self.settings['quick_reconnect_time']
            if quick and not self._stuck:
                # The part did not lose power if MISO only dropped out: its set-up
                # needs no start-up delay, and a failed try costs two frames. Stuck
                # registers would pass a new set-up and be fused again: no quick try.
                self._try_connect(now_s, startup_delay_s=0.0)
            elif self._next_reconnect_s is None or now_s >= self._next_reconnect_s:
                self._try_connect(now_s)
            if self.faulted or self.driver is None:
                return None
            self._fault_since_s = None
        try:
            accel = self.driver.read_accel_body_mps2()
        except Sca3000Error as exc:
            self._stuck = isinstance(exc, Sca3000StuckError)
            self._count_error(exc, 'reads')
            return None
        self._stuck = False
        self.consecutive_errors = 0
        if self.outlier_check.update(accel):
            if self._outlier_seen_s is None:
                self._diag_now = True
            self._outlier_seen_s = now_s
            self._log.warning(f'SCA3000 outlier: {self.outlier_check.last_outlier} '
                              f'({self.outlier_check.outliers} so far)',
                              throttle_duration_sec=1.0)
        return accel

    def sample(self, stamp, now_s, wheel_rel_rad, applied_volts, payload_q_m):
        """
        Read, estimate and publish one sample; return the TiltEstimate.

        `wheel_rel_rad` (left, right) or None when stale, `applied_volts` the
        volts applied during the period that just ended, `payload_q_m` Q or None.
        """
        self._take_payload_filter()
        accel = self.read_accel(now_s)
        frame = self.settings['frame_id']
        if accel is not None:
            self.accel_mps2 = accel
        if (accel is not None and self._raw_schedule.due(now_s, self.settings['imu_raw_rate'])
                and heard(self._raw_pub)):
            self._raw_msg = conversions.imu_raw_msg(stamp, frame, accel, self.accel_variance,
                                                    msg=self._raw_msg)
            self._raw_pub.publish(self._raw_msg)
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
            self._publish_estimate(stamp, est, accel)
        return est

    def _publish_estimate(self, stamp, est, accel):
        values = conversions.imu_estimate_values(
            est.theta_rad, est.rate_rad_s, est.theta_var, est.rate_var, accel,
            self.accel_variance if accel is not None else None)
        self._est_pub.publish(self._est_wire.pack(stamp, values))

    def publish_last(self, stamp):
        """Publish the last raw sample and estimate again with `stamp` (lockstep re-offer)."""
        frame = self.settings['frame_id']
        accel = self.accel_mps2
        if accel is not None and heard(self._raw_pub):
            self._raw_msg = conversions.imu_raw_msg(stamp, frame, accel, self.accel_variance,
                                                    msg=self._raw_msg)
            self._raw_pub.publish(self._raw_msg)
        est = self.estimate
        if est is not None and heard(self._est_pub):
            self._publish_estimate(stamp, est, accel)

    def diagnostic(self, now_s):
        """Return the DiagnosticStatus of the sensor and the estimate."""
        est = self.estimate
        if self.faulted or self.driver is None:
            level, message = conversions.DIAG_ERROR, f'sensor fault: {self.fault_reason}'
        elif est is not None and not est.ok:
            level, message = conversions.DIAG_WARN, 'estimate not ok (no encoder data yet?)'
        elif self._outlier_seen_s is not None and now_s - self._outlier_seen_s < OUTLIER_WARN_S:
            level, message = conversions.DIAG_WARN, (
                f'{self.outlier_check.outliers} accelerometer outliers, last: '
                f'{self.outlier_check.last_outlier}')
        else:
            level, message = conversions.DIAG_OK, 'running'
        values = {
            'theta_rad': '' if est is None else est.theta_rad,
            'rate_rad_s': '' if est is None else est.rate_rad_s,
            'theta_std_rad': '' if est is None else math.sqrt(max(est.theta_var, 0.0)),
            'accel_used': '' if est is None else est.accel_used,
            'innovation_sigma': '' if est is None else est.innovation_sigma,
            'dropped_wheel_samples': self.dropped_wheel_samples,
            'accel_outliers': self.outlier_check.outliers,
            'payload_mass_kg': self.payload_mass_kg,
            'payload design': self.payload_design_note,
            **self.link_diagnostics(),
        }
        if self.driver is not None:
            for key, value in self.driver.stats.items():
                values[f'spi_{key}'] = value
        return conversions.diagnostic_status(
            'sca3000_imu: SCA3000', self.hardware_id, level, message, values)


def make_connect(values, variant, emulator=None):
    """
    Return the connect() callable of the SCA3000 for the node's parameter values.

    An SPI clock the part does not allow is refused here, at configuration. The
    at-rest check runs on the first connection only: a reconnect may happen while
    the robot moves.
    """
    check_spi_speed(values['spi_speed_hz'])
    if values['stuck_limit'] == 1:
        raise ValueError('stuck_limit must be 0 (off) or >= 2: one sample is always '
                         'the same as itself')
    kwargs = {'variant': variant, 'spi_mode': values['spi_mode'],
              'max_speed_hz': values['spi_speed_hz'], 'axis_map': list(values['axis_map']),
              'burst_read': values['burst_read'], 'check_revid': values['revision_check'],
              'unlock_check': values['unlock_check'],
              'startup_delay_s': values['startup_delay'],
              'at_rest_tolerance_g': values['at_rest_tolerance'],
              'stuck_limit': values['stuck_limit'] or None}
    if values['transport'] == 'emulator':
        kwargs['stuck_limit'] = None
    first = [True]
    # twowheel_commission's record (sca3000_imu's calibration_file): the corrected reading.
    calibration_file = values.get('calibration_file', '')
    calibration = load_calibration(calibration_file)

    def initialised(driver, startup_delay_s):
        driver.initialise(startup_delay_s=startup_delay_s, check_at_rest=first[0])
        first[0] = False
        return CalibratedSca3000(driver, calibration) if calibration_file else driver

    if values['transport'] == 'spidev':
        def connect(startup_delay_s=None):
            return initialised(
                Sca3000Driver.open(values['spi_bus'], values['spi_device'], **kwargs),
                startup_delay_s)
    else:
        def connect(startup_delay_s=None):
            return initialised(Sca3000Driver(emulator.spi_device(), **kwargs), startup_delay_s)
    return connect
