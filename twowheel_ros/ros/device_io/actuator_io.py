"""
The stepper side of the graph: payload setpoints to moves, device state to messages.

`ActuatorIo` is shared by the linear_actuator node and the sim node.
"""

import dataclasses
import math

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from twowheel_ros.devices.stepper.driver import StepperError
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.driver import StepperNakError
from twowheel_ros.devices.stepper.motion_profile import DEFAULT_MAX_ACCEL_STEPS_S2
from twowheel_ros.devices.stepper.protocol import DEFAULT_WATCHDOG_MS
from twowheel_ros.devices.stepper.protocol import FAULT_HOST_LOST
from twowheel_ros.devices.stepper.protocol import STATE_IDLE
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.device_link import DeviceLink
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.qos import qos_for

TRANSPORTS = ('serial', 'emulator')


HOME_SERVICE = 'linear_actuator/home'

# A target this far outside the stroke is a broken publisher, not an overshoot: refused.
TARGET_REJECT_M = 10.0


ACTUATOR_IO_PARAMS = (
    ParamSpec('move_rate', 0.0,
              'step rate of moves; 0 = actuator.max_step_rate of the vehicle file',
              'steps/s', 0.0, 65535.0),
    ParamSpec('move_accel', DEFAULT_MAX_ACCEL_STEPS_S2, 'step acceleration of moves',
              'steps/s^2', 1.0, 65535.0),
    ParamSpec('homing_rate', 200.0, 'step rate while homing', 'steps/s', 1.0, 65535.0),
    ParamSpec('home_on_start', True, 'start homing once connected (the board starts unhomed)',
              read_only=True),
    ParamSpec('watchdog_timeout', DEFAULT_WATCHDOG_MS / 1000.0,
              'the board brakes a move when no frame came for this long (0 = off)', 's',
              0.0, 60.0, read_only=True),
    ParamSpec('error_limit', 5, 'failed link operations in a row before the fault', '',
              1, 1000),
    ParamSpec('reconnect_period', 1.0, 'time between reconnect attempts in a fault', 's',
              0.05, 60.0),
    ParamSpec('diagnostics_period', 0.5, 'time between diagnostics', 's', 0.01, 60.0),
)


class ActuatorIo(DeviceLink):
    """
    The stepper side of the graph: targets in, payload_joint state out.

    `connect()` returns a `StepperLink` that has done its handshake; `limits` is a
    `MotionLimits`, `scale` a `StepScale`, `settings` the ACTUATOR_IO_PARAMS.
    """

    DEVICE = 'stepper link'
    CONNECT_ERRORS = (StepperError, OSError, ValueError)

    def __init__(self, node, connect, limits, scale, settings, hardware_id, inputs=None):
        """
        Create the publishers, subscription and service on `node`.

        `inputs` (a `polled_input.PolledInputs`) takes payload/target at the node's
        tick instead of on arrival (it is sent at the next cycle either way).
        """
        self._init_link(node, connect, settings, hardware_id)
        self.limits = limits
        self.scale = scale
        self.link = None
        self.clamped_targets = 0
        self.rejected_targets = 0
        self.refused_moves = 0
        self.host_lost_recoveries = 0
        self.status = None
        self.target_m = None
        self._target_steps = None
        self._sent_steps = None
        self._last_faults = 0
        self._joint_pub = node.create_publisher(
            JointState, 'joint_states', qos_for('joint_states'))
        self._diag_pub = node.create_publisher(
            DiagnosticArray, 'diagnostics', qos_for('diagnostics'))
        subscribe = node.create_subscription if inputs is None else inputs.subscribe
        self._target_sub = subscribe(Float64, 'payload/target', self.on_target,
                                     qos_for('payload/target'))
        node.create_service(Trigger, HOME_SERVICE, self.on_home)

    @property
    def connected(self):
        """Return True while the link is up and not in the fault state."""
        return self.link is not None and not self.faulted

    def _move_rate(self):
        rate = self.settings['move_rate']
        return rate if rate > 0.0 else self.limits.max_rate_steps_s

    def start(self, now_s):
        """Connect (and home, if configured); a failure starts in the fault state."""
        self._next_diag_s = now_s
        if self._try_connect(now_s, first=True) and self.settings['home_on_start']:
            self._start_homing()

    def _attach(self, link):
        self.link = link
        self._sent_steps = None

    def _error(self, exc):
        self._count_error(exc)

    def _on_fault(self):
        # Whatever put the node in its fault, the board must not go on moving unwatched.
        if self.link is None:
            return
        try:
            self.link.stop(retries=0)
        except StepperError as exc:
            self.last_error = str(exc)

    def _start_homing(self):
        try:
            if self.status is None:
                self.status = self.link.status()
            if self.status.faults:
                self.link.clear_faults()
            self.link.home(self.settings['homing_rate'])
        except StepperError as exc:
            self._error(exc)
            return False, f'homing refused: {exc}'
        self._sent_steps = None
        self._diag_now = True
        return True, 'homing started'

    def on_target(self, msg):
        """Take a payload/target (m): clamp into the stroke, reject non-finite values."""
        q_m = float(msg.data)
        if not math.isfinite(q_m):
            self._reject_target(f'payload/target {q_m} rejected: not finite')
            return
        if not -TARGET_REJECT_M <= q_m <= self.scale.stroke_m + TARGET_REJECT_M:
            self._reject_target(
                f'payload/target {q_m:.6g} m rejected: more than {TARGET_REJECT_M:g} m '
                f'outside the stroke 0..{self.scale.stroke_m:.4f} m')
            return
        steps = self.scale.to_steps(q_m, clamp=True)
        unclamped = q_m / self.scale.step_length_m
        if unclamped < -0.5 or unclamped > self.limits.max_steps + 0.5:
            self.clamped_targets += 1
            self._diag_now = True
            self._log.warning(
                f'payload/target {q_m:.4f} m is outside the stroke 0..'
                f'{self.scale.stroke_m:.4f} m: clamped', throttle_duration_sec=1.0)
        self.target_m = q_m
        self._target_steps = self.limits.clamp_target(steps)

    def _reject_target(self, reason):
        self.rejected_targets += 1
        self._diag_now = True
        self._log.warning(reason, throttle_duration_sec=1.0)

    def take_pending_targets(self):
        """
        Handle every payload/target already received but not yet dispatched.

        The sim's lockstep calls this before it steps on a wheel_cmd: the
        controller publishes payload/target first, and the executor would
        otherwise dispatch whichever of the two ready subscriptions it lists
        first. Uses rclpy's subscription handle the way its executors do.
        """
        sub = self._target_sub
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            self.on_target(taken[0])

    def on_home(self, request, response):
        """Serve linear_actuator/home: clear latched faults and start homing."""
        if not self.connected:
            response.success = False
            response.message = f'stepper not connected: {self.fault_reason or self.last_error}'
            return response
        response.success, response.message = self._start_homing()
        return response

    def cycle(self, stamp, now_s):
        """Poll the status, publish payload_joint, send a new target, diagnostics."""
        if not self.connected:
            if self._next_reconnect_s is None or now_s >= self._next_reconnect_s:
                self._try_connect(now_s)
        else:
            self._poll_and_publish(stamp)
            self._send_target()
        self.maybe_publish_diagnostics(stamp, now_s)

    def _poll_and_publish(self, stamp):
        try:
            status = self.link.status()
        except StepperError as exc:
            self._error(exc)
            return
        self.consecutive_errors = 0
        self.status = status
        if status.faults == FAULT_HOST_LOST and status.state_name == 'FAULT':
            self._recover_host_lost()
        if status.faults != self._last_faults:
            self._last_faults = status.faults
            self._diag_now = True
            if status.faults:
                self._log.error(f'stepper fault: {", ".join(status.fault_names)} '
                                f'(lost steps {status.lost_steps})')
        if not heard(self._joint_pub):
            return
        q_m = self.scale.to_m(status.position_steps)
        rate_m_s = self.scale.to_m(status.velocity_steps_s)
        self._joint_pub.publish(conversions.payload_joint_state(stamp, q_m, rate_m_s))

    def _recover_host_lost(self):
        # The board braked because this node went quiet; it kept its home: resume.
        try:
            self.link.clear_faults()
        except StepperError as exc:
            self._error(exc)
            return
        self.host_lost_recoveries += 1
        self._sent_steps = None
        self._diag_now = True
        self._log.warning('stepper braked on its host-loss watchdog (no frame for '
                          f'{self.settings["watchdog_timeout"]:.3f} s): faults cleared, '
                          'the target is sent again')
        self.status = dataclasses.replace(self.status, faults=0, state=STATE_IDLE)

    def _send_target(self):
        status = self.status
        if self._target_steps is None or self._target_steps == self._sent_steps:
            return
        if status is None or not status.homed or status.faults or status.state_name == 'HOMING':
            # The board refuses moves until homed and while a fault is latched.
            return
        try:
            self.link.move_to(self._target_steps, self._move_rate(), self.settings['move_accel'])
        except StepperNakError as exc:
            self.refused_moves += 1
            self._sent_steps = self._target_steps
            self._log.warning(f'move refused: {exc}', throttle_duration_sec=1.0)
            return
        except StepperError as exc:
            self._error(exc)
            return
        self._sent_steps = self._target_steps

    def diagnostic(self, now_s):
        """Return the DiagnosticStatus of the actuator now."""
        st = self.status
        if not self.connected:
            level, message = conversions.DIAG_ERROR, f'link fault: {self.fault_reason}'
        elif st is not None and st.faults:
            level, message = conversions.DIAG_ERROR, (
                f'device fault: {", ".join(st.fault_names)} (call {HOME_SERVICE})')
        elif st is not None and not st.homed:
            level, message = conversions.DIAG_WARN, f'not homed (call {HOME_SERVICE})'
        elif self.rejected_targets or self.clamped_targets:
            level, message = conversions.DIAG_WARN, (
                f'{self.rejected_targets} targets rejected, '
                f'{self.clamped_targets} clamped to the stroke')
        else:
            level, message = conversions.DIAG_OK, 'running'
        values = {
            'position_m': '' if st is None else self.scale.to_m(st.position_steps),
            'target_m': '' if self.target_m is None else self.target_m,
            'position_steps': '' if st is None else st.position_steps,
            'state': '' if st is None else st.state_name,
            'homed': '' if st is None else st.homed,
            'faults': '' if st is None else ','.join(st.fault_names),
            'lost_steps': '' if st is None else st.lost_steps,
            'stroke_m': self.scale.stroke_m,
            'max_rate_steps_s': self._move_rate(),
            'clamped_targets': self.clamped_targets,
            'rejected_targets': self.rejected_targets,
            'refused_moves': self.refused_moves,
            'host_lost_recoveries': self.host_lost_recoveries,
            **self.link_diagnostics(),
        }
        if self.link is not None:
            for key, value in self.link.stats.items():
                values[f'link_{key}'] = value
        return conversions.diagnostic_status(
            'linear_actuator: stepper', self.hardware_id, level, message, values)

    def shutdown(self):
        """Brake the actuator to a stop (best effort)."""
        if self.link is None:
            return
        try:
            self.link.stop()
        except StepperError as exc:
            self.last_error = str(exc)


def make_connect(values, limits, port=None):
    """Return the connect() callable: open (or use `port`), handshake, configure limits."""
    def ready(link):
        link.handshake()
        link.configure(limits.max_steps, limits.max_rate_steps_s, limits.max_accel_steps_s2,
                       values['watchdog_timeout'])
        return link

    if port is not None:
        def connect():
            return ready(StepperLink(port, timeout_s=values['link_timeout'],
                                     retries=values['link_retries']))
    else:
        def connect():
            return ready(StepperLink.open_serial(
                values['serial_port'], baudrate=values['serial_baud'],
                timeout_s=values['link_timeout'], retries=values['link_retries']))
    return connect
