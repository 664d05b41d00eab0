"""
The MD25 side of the graph: driver reads to messages, commands to volts.

`Md25Io` is shared by the md25_driver node (on the hardware or the in-process
emulator) and the sim node (on the simulated rig's emulator, in simulated time).
"""

import types

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Int32MultiArray
from std_srvs.srv import Trigger

from twowheel_ros.commission.calibrated_devices import CalibratedMd25
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.devices.md25.driver import check_cycle_budget
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.driver import Md25Serial
from twowheel_ros.devices.md25.driver import SERIAL_DEFAULT_STOPBITS
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.md25.output import speed_to_volts
from twowheel_ros.devices.md25.wheel_checks import LeadOffCheck
from twowheel_ros.devices.md25.wheel_checks import StuckEncoderCheck
from twowheel_ros.devices.md25.wheel_checks import WHEEL_NAMES
from twowheel_ros.model import kinematics
from twowheel_ros.ros.infra import cdr_reader
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.device_link import DeviceLink
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.qos import qos_for

TRANSPORTS = ('i2c', 'serial', 'emulator')


RESET_SERVICE = 'md25_driver/reset_encoders'


# A board reset, brown-out or encoder re-base keeps the diagnostics at WARN this long.
RESET_WARN_S = 10.0
# Without a set deadline a cycle's bus time may use this share of the period.
DEFAULT_DEADLINE_FRACTION = 0.8


# Parameters the MD25 part reads, shared by md25_driver and sim (which uses a subset).
MD25_IO_PARAMS = (
    # At least ten periods: a command's sample is already a period or two old on arrival.
    ParamSpec('command_timeout', 0.25, 'no fresh wheel_cmd within this: 0 V and a WARN; '
              'a wheel_cmd that answers a sample older than this is refused',
              's', 0.05, 10.0),
    ParamSpec('max_voltage', 12.0, 'largest |wheel_cmd| accepted; larger is rejected',
              'V', 0.0, 24.0),
    ParamSpec('counts_per_rev', 0, 'encoder counts per wheel revolution: 0 = '
              'wheel.encoder_counts_per_rev of the vehicle file, which any other value must '
              'equal', 'counts', 0, 100000, read_only=True),
    ParamSpec('velocity_filter_tau', 0.01,
              'time constant of the low-pass on the wheel rate (0 = raw difference)',
              's', 0.0, 1.0),
    ParamSpec('error_limit', 5,
              'failed bus operations in a row (each already retried) before the safe stop',
              '', 1, 1000),
    ParamSpec('reconnect_period', 1.0, 'time between reconnect attempts in a fault', 's',
              0.05, 60.0),
    ParamSpec('diagnostics_period', 0.5,
              'time between diagnostics (and battery/current reads)', 's', 0.01, 60.0),
    ParamSpec('battery_warn_v', 10.5, 'battery below this: WARN', 'V', 0.0, 20.0),
    ParamSpec('accel', ACCEL_MAX, 'MD25 acceleration register (units per 25 ms)', '', 1,
              ACCEL_MAX, read_only=True),
    ParamSpec('bus_retries', 3, 'extra attempts after a failed bus transaction', '', 0, 20,
              read_only=True),
    ParamSpec('cycle_deadline', 0.0,
              'bus time a cycle may take, retries included, past it the cycle fails '
              '(0 = 80 % of the period)', 's', 0.0, 1.0, read_only=True),
    ParamSpec('invert_left', False, 'mirror the left motor (volts and counts)',
              read_only=True),
    ParamSpec('invert_right', False, 'mirror the right motor (volts and counts)',
              read_only=True),
    ParamSpec('stuck_encoder_volts', 2.0,
              'applied |V| at or above which a wheel must turn (the EMG30 breaks away at '
              'about 1.1 V); its count held meanwhile, the other wheel turning: safe stop '
              '(0 = off)', 'V', 0.0, 24.0, read_only=True),
    ParamSpec('stuck_encoder_time', 0.2,
              'how long the count of a driven wheel must hold to be a stuck encoder', 's',
              0.01, 10.0, read_only=True),
    ParamSpec('lead_off_volts', 2.0,
              'applied |V| at or above which a connected motor draws current; 0 A for '
              'lead_off_time meanwhile: safe stop (0 = off)', 'V', 0.0, 24.0, read_only=True),
    ParamSpec('lead_off_time', 0.1,
              'how long a driven motor must read 0 A to have a lead off (I2C reads the '
              'currents every cycle, serial once per diagnostics_period)', 's', 0.01, 10.0,
              read_only=True),
)


def check_counts_per_rev(value, params):
    """
    Return the encoder counts per revolution for parameter value `value` (0 = the file's).

    The estimator, the controller and the simulator take the resolution from the
    vehicle file (`params`, VehicleParams): a node that converted counts with another
    would feed them wrong angles, so a value that differs is refused.
    """
    file_value = params.wheel_encoder_counts_per_rev
    if value not in (0, file_value):
        raise ValueError(f'counts_per_rev {value} disagrees with wheel.encoder_counts_per_rev '
                         f'{file_value} of {params.source}: set the resolution in the '
                         f'vehicle file (counts_per_rev 0 takes it from there)')
    return file_value


def applied_volts(speeds, battery_v, invert_left=False, invert_right=False):
    """
    Return the (left_v, right_v) the MD25 applies for the speed bytes it was sent.

    The board applies whole speed bytes, not the volts asked for; the tilt estimator
    needs what it really got, computed by `speed_to_volts` as `control_loop.BalanceLoop`
    computes it from its own command (so both give the same float). `speeds` are the
    signed register values written (after any inversion), so a mirrored motor is
    mirrored back.
    """
    left_v = speed_to_volts(speeds[0], battery_v)
    right_v = speed_to_volts(speeds[1], battery_v)
    return (-left_v if invert_left else left_v, -right_v if invert_right else right_v)


class Md25Io(DeviceLink):
    """
    The MD25 side of the graph: driver reads to messages, commands to volts.

    `node` creates the publishers, subscription and service; `connect()` returns
    a ready (initialised) `Md25Driver` or raises `Md25Error`/`OSError`; `settings`
    is the dict of MD25_IO_PARAMS values; `now_s()` is the time base of the
    command timeout (the node clock, or the sim's time); `on_command(msg)` is
    called after a valid wheel_cmd was stored (the sim's lockstep hook).
    """

    DEVICE = 'MD25'
    CONNECT_ERRORS = (Md25Error, OSError, ValueError)
    FAULT_ACTION = 'safe stop at 0 V, '

    def __init__(self, node, connect, settings, hardware_id, now_s, on_command=None,
                 inputs=None):
        """
        Create the topics and service on `node`; do not touch the device yet.

        `inputs` (a `polled_input.PolledInputs`) takes wheel_cmd at the node's tick
        instead of on arrival, read from its bytes (`on_wheel_cmd` then gets the
        message's fields, not an rclpy message); None subscribes as usual.
        """
        self._init_link(node, connect, settings, hardware_id)
        self._now_s = now_s
        self._on_command = on_command
        self.driver = None
        self.rejected_commands = 0
        self.stale_commands = 0
        self.command_timeouts = 0
        self._cmd = None
        self._cmd_time_s = None
        self.last_cmd_sample_ns = None
        self._timed_out = False
        # Volts the board applies for the bytes last written (applied_volts()).
        self.applied_volts = (0.0, 0.0)
        self.counts = None
        self.angles_rad = None
        self.rates_rad_s = (0.0, 0.0)
        self._last_sample = None
        self.battery_v = None
        self.currents_a = None
        self._read_ok = False
        self._write_ok = False
        self._cycle_failed = False
        self.latched = False
        self._resets_seen = 0
        self._reset_seen_s = None
        self._rebases_seen = 0
        self._rebase_seen_s = None
        self.stuck_check = StuckEncoderCheck(self.settings['stuck_encoder_volts'],
                                             self.settings['stuck_encoder_time'])
        self.lead_check = LeadOffCheck(self.settings['lead_off_volts'],
                                       self.settings['lead_off_time'])
        self._joint_pub = node.create_publisher(
            JointState, 'joint_states', qos_for('joint_states'))
        # Written as CDR bytes into one template (no message object per sample).
        self._joint_wire = conversions.wheel_joint_state_wire()
        self._ticks_pub = node.create_publisher(
            Int32MultiArray, 'md25/encoder_ticks', qos_for('md25/encoder_ticks'))
        self._diag_pub = node.create_publisher(
            DiagnosticArray, 'diagnostics', qos_for('diagnostics'))
        if inputs is None:
            self._cmd_sub = node.create_subscription(
                Float64MultiArray, 'wheel_cmd', self.on_wheel_cmd, qos_for('wheel_cmd'))
        else:
            self._cmd_sub = inputs.subscribe(
                Float64MultiArray, 'wheel_cmd', self.on_wheel_cmd, qos_for('wheel_cmd'),
                reader=cdr_reader.float64_multi_array)
        self._reset_srv = node.create_service(Trigger, RESET_SERVICE, self.on_reset_encoders)

    # -- connection and faults -------------------------------------------------------

    @property
    def connected(self):
        """Return True while a driver is connected and not in the safe stop."""
        return self.driver is not None and not self.faulted

    def start(self, now_s):
        """Connect for the first time; a failure starts in the fault state, retrying."""
        self._next_diag_s = now_s
        self._try_connect(now_s, first=True)

    def _before_connect(self):
        if self.driver is not None:
            self._close_driver()

    def _attach(self, driver):
        self.driver = driver
        self._read_ok = self._write_ok = False
        self._last_sample = None
        self.battery_v = driver.battery_v
        self.stuck_check.reset()
        self.lead_check.reset()

    def _on_fault(self):
        self._safe_zero()

    def _safe_zero(self):
        self.applied_volts = (0.0, 0.0)
        if self.driver is None:
            return
        try:
            self.driver.stop()
        except Md25Error as exc:
            self.last_error = str(exc)
        except (OSError, ValueError) as exc:
            self.last_error = str(exc)

    def _close_driver(self):
        driver, self.driver = self.driver, None
        try:
            driver.close()
        except (Md25Error, OSError):
            pass

    def _success(self, read):
        if read:
            self._read_ok = True
        else:
            self._write_ok = True
        if self._read_ok and self._write_ok:
            self.consecutive_errors = 0

    def _error(self, exc):
        self._read_ok = self._write_ok = False
        # One failed cycle counts once toward error_limit, its read and write together.
        if self._cycle_failed:
            self.total_errors += 1
            self.last_error = str(exc)
            return
        self._cycle_failed = True
        self._count_error(exc, 'cycles')

    # -- the cycle -------------------------------------------------------------------

    def cycle(self, stamp, now_s, publish=True):
        """
        Run one sample period: read and publish, write the command, diagnostics.

        With `publish` False the sample is read (rates, fault handling) but not
        published: the node's joint_states rate is below its sample rate.
        """
        if publish:
            self.read_and_publish(stamp, now_s)
        else:
            self.read(now_s)
        self.write_command(now_s)
        self.maybe_publish_diagnostics(stamp, now_s)

    def read_and_publish(self, stamp, now_s):
        """
        Read the encoders and publish joint_states and md25/encoder_ticks.

        Return True if a sample was published. In the fault state this instead
        tries to reconnect when a retry is due.
        """
        if not self.read(now_s):
            return False
        self._publish(stamp)
        return True

    def read(self, now_s):
        """
        Read the encoders into `counts`, `angles_rad` and `rates_rad_s`; publish nothing.

        Return True if the read succeeded (then `publish_last(stamp)` publishes it). In
        the fault state this instead tries to reconnect when a retry is due.
        """
        if self.faulted or self.driver is None:
            # A lead off or a stuck encoder is in the wiring, not on the bus: a new
            # connection would drive it again, so that stop holds until a restart.
            if not self.latched and (self._next_reconnect_s is None
                                     or now_s >= self._next_reconnect_s):
                self._try_connect(now_s)
            return False
        self._cycle_failed = False
        self.driver.begin_cycle()
        try:
            left, right = self.driver.read_encoders()
        except Md25Error as exc:
            self._error(exc)
            return False
        finally:
            self._note_resets(now_s)
        self._success(read=True)
        scale = kinematics.encoder_count_rad(self.settings['counts_per_rev'])
        angles = (left * scale, right * scale)
        self._update_rates(angles, now_s)
        self.counts = (left, right)
        self.angles_rad = angles
        currents = self.driver.cycle_currents_a
        if currents is not None:
            self.currents_a = currents
            self._check_leads(now_s)
        if self.faulted:
            return True
        for i in self.stuck_check.update(now_s, self.counts, self.applied_volts):
            self._latch(
                f'{WHEEL_NAMES[i]} encoder stuck (or its wheel blocked): count '
                f'{self.counts[i]} held {self.settings["stuck_encoder_time"]:.3f} s at |V| >= '
                f'{self.settings["stuck_encoder_volts"]:.1f} V while the other wheel turned')
        return True

    def _latch(self, reason):
        self.latched = True
        self._enter_fault(f'{reason}, latched until the driver restarts', retry=False)

    def _check_leads(self, now_s):
        for i in self.lead_check.update(now_s, self.currents_a, self.applied_volts):
            self._latch(
                f'{WHEEL_NAMES[i]} motor lead off: 0 A for '
                f'{self.settings["lead_off_time"]:.3f} s at |V| >= '
                f'{self.settings["lead_off_volts"]:.1f} V')

    def _note_resets(self, now_s):
        rebases = self.driver.stats.encoder_rebases
        if rebases != self._rebases_seen:
            self._rebases_seen = rebases
            self._rebase_seen_s = now_s
            self._diag_now = True
            self._log.warning(f'MD25 {self.driver.last_rebase_reason}')
        resets = self.driver.stats.resets_detected
        if resets != self._resets_seen:
            self._resets_seen = resets
            self._reset_seen_s = now_s
            self._diag_now = True
            self._log.warning(f'MD25 reset detected ({self.driver.last_reset_reason}): the '
                              f'whole initialisation runs again before the next command')

    def publish_last(self, stamp):
        """Publish the last sample read with `stamp` (after `read`, or the lockstep re-offer)."""
        if self.angles_rad is None:
            return
        self._publish(stamp)

    def _publish(self, stamp):
        if heard(self._joint_pub):
            self._joint_pub.publish(
                self._joint_wire.pack(stamp, self.angles_rad, self.rates_rad_s))
        if heard(self._ticks_pub):
            self._ticks_pub.publish(conversions.encoder_ticks_msg(*self.counts))

    def _update_rates(self, angles, now_s):
        last = self._last_sample
        self._last_sample = (angles, now_s)
        if last is None:
            self.rates_rad_s = (0.0, 0.0)
            return
        dt_s = now_s - last[1]
        if dt_s <= 0.0:
            return
        tau = self.settings['velocity_filter_tau']
        alpha = dt_s / (tau + dt_s)
        self.rates_rad_s = tuple(
            old + alpha * ((new - prev) / dt_s - old)
            for old, new, prev in zip(self.rates_rad_s, angles, last[0]))

    def command_volts(self, now_s):
        """Return the (left_v, right_v) to apply now: the command, or 0 V when stale."""
        if self._cmd is None:
            return 0.0, 0.0
        age_s = now_s - self._cmd_time_s
        if age_s > self.settings['command_timeout']:
            if not self._timed_out:
                self._timed_out = True
                self.command_timeouts += 1
                self._diag_now = True
                self._log.warning(
                    f'no wheel_cmd for {age_s:.3f} s (command_timeout '
                    f'{self.settings["command_timeout"]:.3f} s): motors 0 V')
            return 0.0, 0.0
        return self._cmd

    def write_command(self, now_s):
        """Write the volts for the next period (0 V on a stale command) to the MD25."""
        volts = self.command_volts(now_s)
        if not self.connected:
            self.applied_volts = (0.0, 0.0)
            return
        driver = self.driver
        try:
            speeds = driver.set_voltages(volts[0], volts[1])
        except Md25Error as exc:
            # A write that failed did not reach the board (a NACK) or may not have: the
            # board keeps its last speeds until its own timeout, so they stay applied.
            self._error(exc)
            return
        finally:
            driver.end_cycle()
        self.applied_volts = applied_volts(speeds, driver.battery_v, driver.invert_left,
                                           driver.invert_right)
        self._success(read=False)

    def on_wheel_cmd(self, msg):
        """Store a valid wheel_cmd; reject and log a malformed one (keep running)."""
        try:
            volts = conversions.wheel_cmd_volts(msg, self.settings['max_voltage'])
            sample_ns = conversions.wheel_cmd_sample_ns(msg)
        except ValueError as exc:
            self.rejected_commands += 1
            self._log.warning(f'wheel_cmd rejected: {exc}', throttle_duration_sec=1.0)
            return
        now_s = self._now_s()
        if sample_ns is not None and now_s - sample_ns * 1e-9 > self.settings['command_timeout']:
            # Computed before a stall of its sender (a frozen controller woken up): it
            # answers a body that is no longer there, however recently it arrived.
            self.stale_commands += 1
            self._log.warning(
                f'wheel_cmd refused: it answers the sample of t={sample_ns * 1e-9:.3f} s, '
                f'{now_s - sample_ns * 1e-9:.3f} s old (command_timeout '
                f'{self.settings["command_timeout"]:.3f} s)', throttle_duration_sec=1.0)
            return
        self._cmd = volts
        self._cmd_time_s = now_s
        self.last_cmd_sample_ns = sample_ns
        if self._timed_out:
            self._timed_out = False
            self._diag_now = True
            self._log.info('wheel_cmd fresh again')
        if self._on_command is not None:
            self._on_command(msg)

    def on_reset_encoders(self, request, response):
        """Serve md25_driver/reset_encoders: zero both encoder counters."""
        if not self.connected:
            response.success = False
            response.message = f'MD25 not connected: {self.fault_reason or self.last_error}'
            return response
        try:
            self.driver.reset_encoders()
        except Md25Error as exc:
            self._error(exc)
            response.success = False
            response.message = f'reset failed: {exc}'
            return response
        self._last_sample = None
        self.rates_rad_s = (0.0, 0.0)
        response.success = True
        response.message = 'encoders reset to 0'
        self._log.info('encoders reset')
        return response

    # -- diagnostics -----------------------------------------------------------------

    def _on_diagnostics_due(self, now_s):
        self._read_power(now_s)

    def _read_power(self, now_s):
        if not self.connected:
            return
        try:
            self.battery_v, left_a, right_a = self.driver.read_power()
        except Md25Error as exc:
            self._error(exc)
            return
        self.currents_a = (left_a, right_a)
        self._check_leads(now_s)

    def diagnostic(self, now_s):
        """Return the DiagnosticStatus of the MD25 now."""
        if self.faulted or self.driver is None:
            level, message = conversions.DIAG_ERROR, f'safe stop: {self.fault_reason}'
        elif self._timed_out:
            level, message = conversions.DIAG_WARN, 'command timeout: motors 0 V'
        elif self._reset_seen_s is not None and now_s - self._reset_seen_s < RESET_WARN_S:
            level, message = conversions.DIAG_WARN, (
                f'board reset detected and re-initialised: {self.driver.last_reset_reason}')
        elif self._rebase_seen_s is not None and now_s - self._rebase_seen_s < RESET_WARN_S:
            level, message = conversions.DIAG_WARN, (
                f'encoder re-based: {self.driver.last_rebase_reason}')
        elif self.battery_v is not None and self.battery_v < self.settings['battery_warn_v']:
            level, message = conversions.DIAG_WARN, f'battery low: {self.battery_v:.1f} V'
        elif self._cmd is None:
            level, message = conversions.DIAG_OK, 'idle: no wheel_cmd received yet'
        else:
            level, message = conversions.DIAG_OK, 'running'
        stats = self.driver.stats.as_dict() if self.driver is not None else {}
        age = '' if self._cmd_time_s is None else now_s - self._cmd_time_s
        values = {
            'battery_v': '' if self.battery_v is None else self.battery_v,
            'current_left_a': '' if self.currents_a is None else self.currents_a[0],
            'current_right_a': '' if self.currents_a is None else self.currents_a[1],
            'volts_left': self.applied_volts[0],
            'volts_right': self.applied_volts[1],
            'command_age_s': age,
            'command_timeouts': self.command_timeouts,
            'rejected_commands': self.rejected_commands,
            'stale_commands': self.stale_commands,
            'stuck_encoder_events': self.stuck_check.events,
            'lead_off_events': self.lead_check.events,
            **self.link_diagnostics(),
            'hardware_timeout': (
                '' if self.driver is None else self.driver.hardware_timeout_report()),
            'last_reset_reason': '' if self.driver is None else self.driver.last_reset_reason,
            'last_rebase_reason': (
                '' if self.driver is None else self.driver.last_rebase_reason),
            'firmware_revision': '' if self.driver is None else self.driver.revision,
        }
        for key, value in stats.items():
            values[f'bus_{key}'] = value
        return conversions.diagnostic_status(
            'md25_driver: MD25', self.hardware_id, level, message, values)

    def shutdown(self):
        """Set the motors to 0 V (best effort) and close the bus."""
        self._safe_zero()
        if self.driver is not None:
            self._close_driver()


def cycle_deadline_s(values):
    """Return the MD25 cycle deadline of the node's parameters (0 = 80 % of the period)."""
    return values['cycle_deadline'] or DEFAULT_DEADLINE_FRACTION / values['rate']


def make_connect(values, emulator=None):
    """
    Return the connect() callable of the MD25 for the node's parameter values.

    `emulator`, when given, is an `Md25Emulator` to talk to in-process (the
    `emulator` transport creates one if it is None).
    """
    kwargs = {'retries': values['bus_retries'], 'invert_left': values['invert_left'],
              'invert_right': values['invert_right'],
              'cycle_deadline_s': cycle_deadline_s(values)}
    transport = values['transport']
    # Refuse a rate the line cannot carry now, with the figures, not at every reconnect.
    # The in-process emulator has no wire to fill.
    if transport == 'serial':
        line = types.SimpleNamespace(baudrate=values['serial_baud'],
                                     stopbits=SERIAL_DEFAULT_STOPBITS)
        check_cycle_budget(Md25Serial(line, name=values['serial_port']), values['rate'],
                           kwargs['cycle_deadline_s'])
    elif transport == 'i2c':
        check_cycle_budget(Md25I2c(None, name=values['i2c_bus']), values['rate'],
                           kwargs['cycle_deadline_s'])

    # twowheel_commission's record (md25_driver's calibration_file): channel map and senses.
    calibration_file = values.get('calibration_file', '')
    calibration = load_calibration(calibration_file)

    def initialised(driver):
        try:
            driver.initialise(accel=values['accel'])
        except BaseException:
            try:
                driver.close()
            except (Md25Error, OSError):
                pass
            raise
        if calibration_file:
            return CalibratedMd25(driver, calibration)
        return driver

    if transport == 'i2c':
        bus = values['i2c_bus']
        bus = int(bus) if bus.isdigit() else bus

        def connect():
            return initialised(Md25Driver.open_i2c(bus, values['i2c_address'], **kwargs))
    elif transport == 'serial':
        def connect():
            return initialised(Md25Driver.open_serial(
                values['serial_port'], baudrate=values['serial_baud'], **kwargs))
    else:
        def connect():
            return initialised(Md25Driver(
                Md25I2c(emulator.i2c_bus(), emulator.address, name='emulator'), **kwargs))
    return connect


def hardware_id(values):
    """Return a readable id of the MD25 connection for diagnostics."""
    transport = values['transport']
    if transport == 'i2c':
        return f'MD25 i2c {values["i2c_bus"]} 0x{values["i2c_address"]:02X}'
    if transport == 'serial':
        return f'MD25 serial {values["serial_port"]} {values["serial_baud"]} baud'
    return 'MD25 in-process emulator'
