"""
The `balance_controller` node: the core `BalanceLoop` on the ROS graph.

Inputs: `joint_states` (wheel encoder angles relative to the body, rad, and the
payload stroke Q, m), `imu/data` (the tilt estimate; its specific force too when
present), `wheel_trajectory` (JointTrajectory, see wheel_trajectory_node), `cmd_vel`
(Twist, or TwistStamped with `enable_stamped_cmd_vel`), `payload/setpoint` (m).

Outputs: `wheel_cmd` (volts [left, right]; the layout label carries the stamp of the
joint_states sample the command was computed from, conversions.wheel_cmd_msg),
`payload/target` (m, rate-limited), `odom` (odom -> base_footprint from the absolute
wheel angles = encoder + tilt), `diagnostics`, and `balance_controller/state`
(Float64MultiArray for plotting; layout.dim[0].label is the comma-separated list of
field names, `STATE_FIELDS`, in the order of `data`).

Services: `balance_controller/enable` (std_srvs/SetBool: off = 0 V and references
reset; on = references re-anchored at the present pose, latches cleared) and
`balance_controller/estop` (std_srvs/Trigger: 0 V, latched until re-enabled).

Timing (no timer chains across nodes): by default the loop runs on a timer at
`rate` (node clock) on the newest samples (the real robot, whose drivers sample on
their own clocks); with `compute_on_sample` (the sim graph) or `lockstep` it runs
once per sensor sample, when the wheel joint_states and the imu/data of the same
stamp have both arrived (doc/architecture.md, ROS graph rules), with t = that stamp,
so the command for a sample leaves as soon as the sample is in. Every time the node
then uses (cmd_vel receipt, stamps of odom, state and diagnostics) is the newest
sample's stamp, so it drops `use_sim_time` (no /clock subscription needed).

Tilt (`tilt_source`): `imu` controls on imu/data's estimate, made on the motor
side (sca3000_imu, or the sim's ImuIo) from the volts the MD25 applied (whole speed
bytes); `loop` runs the loop's own TiltEstimator on the specific force imu/data
carries, with the volts the loop commanded, as the headless runner does. The two
are the same filter fed the same way (ImuIo starts it like BalanceLoop does and
gets the byte-quantised volts), so in lockstep both reproduce `twowheel_scenario`
sample for sample (test_hw_nodes checks the estimates for equality; imu/data's
quaternion costs at most an ulp of the tilt). `auto` (default) is `imu` in
lockstep and on the timer (the contract), and `loop` for `compute_on_sample`
without lockstep (the real-time sim graph): there a late command makes the applied
volts differ from the commanded ones, the loop's own wheel and offset states then
disagree with imu/data's tilt, and the mix fell in test_hil_graph's cmd_vel drive
where the loop's own estimate kept the robot up. (imu/data without a specific
force: `imu` whatever the setting.)

Parameters: every tunable of `BalanceLoop.params` (gains, limits, timeouts,
`controller`) is a ROS parameter of the same name, changeable at run time. Their
schema (control/loop_params.py) and the node's own (`NODE_PARAMS`) give the
descriptors (range, unit) and the validation; a change is applied through
`BalanceLoop.set_params` and refused with its reason when that raises. The payload
mass, `payload_mass_kg`, redesigns the lqr gains and the loop's tilt filter: seconds
of CPU, far beyond a control period. At start it is done before the loop runs; a
change at run time is designed in a process of its own (control/payload_redesign.py)
while the old design balances, and taken between two steps, the filter's estimate
carried over. The lqr_* parameters then show the new gains, and `diagnostics` the
mass in force. With `tilt_source` imu the tilt comes from imu/data, whose filter
(sca3000_imu's, or the sim's) is built for its own `payload_mass_kg`, the same
parameter: that filter's mass decides more than the gains do, so a `/**` section of
the parameter file tells both (config/robot.yaml); each node's diagnostics show the
mass it is built for.

Inputs keep off the loop's deadline: the command topics (`cmd_vel`,
`payload/setpoint`, `wheel_trajectory`) are taken serialized and each passes a rate
limit (`*_max_rate_hz`, `input_burst`) before anything is parsed; a dropped message
is counted. Their callbacks only store: the newest cmd_vel and setpoint are applied
at the next step, and a trajectory is read from its bytes
`trajectory_points_per_step` points at a time after each step's command has left
(all at once in lockstep, where the sim waits). A trajectory over
`trajectory_max_points` is refused from its header, unread; the loop refuses one
beyond the other `trajectory_max_*` bounds. `diagnostics` carries two statuses: the
control loop (measured period, jitter, compute time and deadline misses,
control/loop_timing.py) and the inputs (accepted, dropped and refused messages, the
last refusal's reason).
"""

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension
from std_srvs.srv import SetBool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory


from twowheel_ros.control import loop_params
from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.estimator import TiltEstimate
from twowheel_ros.control.input_rate import InputRateLimit
from twowheel_ros.control.loop_timing import LoopTiming
from twowheel_ros.control.param_schema import ParamSpec
from twowheel_ros.control.payload_redesign import PayloadRedesign
from twowheel_ros.control.period import CONTROL_RATE_HZ
from twowheel_ros.control.sample_pairing import SamplePairing
from twowheel_ros.control.trajectory_intake import TrajectoryIntake
from twowheel_ros.model.odometry_tracker import OdometryTracker
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.infra import cdr_reader
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.cdr_writer import Float64ArrayWire
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.polled_input import PolledInputs
from twowheel_ros.ros.infra.publish_rate import publish_rate_spec
from twowheel_ros.ros.infra.publish_rate import PublishSchedule
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.infra.trajectory_wire import CdrTrajectorySource

NS_PER_S = 1_000_000_000
# Lost samples the estimator is predicted over before a step; after a longer gap it
# starts again from the sample.
MAX_MISSED_PERIODS = 20
TILT_SOURCES = ('auto', 'imu', 'loop')

NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', CONTROL_RATE_HZ, 'control rate (timer mode; lockstep follows the sim)',
              'Hz', low=1.0, high=2000.0, read_only=True),
    ParamSpec('lockstep', False, 'compute once per sensor sample (the sim lockstep mode)',
              read_only=True),
    ParamSpec('enable_on_start', True, 'enable the loop as soon as sensor data arrive',
              read_only=True),
    ParamSpec('compute_on_sample', False,
              'step once per complete sample (wheels joint_states and imu/data of one '
              'stamp, as the sim publishes them) instead of on the timer; lockstep implies it',
              read_only=True),
    ParamSpec('wait_for_trajectory', False,
              'lockstep: answer no sample before a wheel_trajectory arrived (the sim '
              'time stands still until then, so the run starts at t = 0 with it)',
              read_only=True),
    ParamSpec('tilt_source', 'auto',
              "tilt to control on: imu (imu/data's estimate), loop (the loop's own "
              "estimator on imu/data's specific force) or auto (loop for compute_on_sample "
              'without lockstep, else imu)',
              choices=TILT_SOURCES, read_only=True),
    ParamSpec('enable_stamped_cmd_vel', False, 'cmd_vel is TwistStamped (else Twist)',
              read_only=True),
    publish_rate_spec('odom_rate', 50.0, 'odom'),
    publish_rate_spec('state_rate', 200.0, 'balance_controller/state'),
    ParamSpec('diagnostics_period', 1.0, 'time between diagnostics', 's', low=0.01,
              high=60.0),
    ParamSpec('cmd_vel_max_rate_hz', 200.0, 'cmd_vel messages accepted per second (the '
              'rest are dropped unread, counted on diagnostics)', 'Hz', 0.1, 10000.0),
    ParamSpec('payload_setpoint_max_rate_hz', 200.0, 'payload/setpoint messages accepted '
              'per second', 'Hz', 0.1, 10000.0),
    ParamSpec('wheel_trajectory_max_rate_hz', 5.0, 'wheel_trajectory messages accepted '
              'per second', 'Hz', 0.01, 1000.0),
    ParamSpec('input_burst', 10, 'messages of one input accepted at once before its rate '
              'limit applies', 'messages', 1, 1000),
    ParamSpec('trajectory_points_per_step', 100, 'wheel_trajectory points converted per '
              'control step after the command left (lockstep: all at once, the sim waits)',
              'points', 1, 1000000),
    ParamSpec('sample_timeout', 1.0, 'stepping on samples without lockstep: wall seconds '
              'without a complete sample before the control loop status turns WARN (the '
              'sensor side is silent); 0 = off', 's', low=0.0, high=60.0),
    ParamSpec('deadline_tolerance', 0.5, 'timer mode: a step that starts later than this '
              'share of a period after its due time counts as a deadline miss (a step '
              'whose command takes longer than a period always does)', 'periods', 0.0, 100.0),
)
_NODE_PARAM_NAMES = frozenset(spec.name for spec in NODE_PARAMS)

# The gains reported in the state, in this order (controllers.ControllerGains names).
STATE_GAINS = ('wheel_common_kp', 'wheel_common_kd', 'wheel_diff_kp', 'wheel_diff_kd',
               'tilt_kp', 'tilt_kd')
# The layout of balance_controller/state (units: s, rad, rad/s, V, m; flags 0/1).
STATE_FIELDS = (
    't_s', 'enabled', 'estopped', 'tripped',
    'ref_l_rad', 'ref_r_rad', 'ref_l_rate', 'ref_r_rate',
    'wheel_l_rad', 'wheel_r_rad', 'error_l_rad', 'error_r_rad',
    'tilt_rad', 'tilt_rate_rad_s', 'volts_l', 'volts_r',
    'payload_setpoint_m', 'payload_target_m',
) + tuple('gain_' + name for name in STATE_GAINS) + (
    'step_period_wall_s', 'compute_wall_s',
)


def state_msg(t_s, output, gains, step_period_wall_s, compute_wall_s):
    """
    Return the balance_controller/state message of one step (layout STATE_FIELDS).

    `gains` is the dict of the gains in force (controllers.ControllerGains.as_dict).
    """
    status = output.status
    values = {
        't_s': t_s,
        'enabled': 1.0 if status.get('enabled') else 0.0,
        'estopped': 1.0 if status.get('estopped') else 0.0,
        'tripped': 1.0 if status.get('tripped') else 0.0,
        'volts_l': output.volts_l, 'volts_r': output.volts_r,
        'payload_target_m': output.payload_target_m,
        'step_period_wall_s': step_period_wall_s, 'compute_wall_s': compute_wall_s,
    }
    for key in ('ref_l_rad', 'ref_r_rad', 'ref_l_rate', 'ref_r_rate', 'wheel_l_rad',
                'wheel_r_rad', 'error_l_rad', 'error_r_rad', 'tilt_rad', 'tilt_rate_rad_s',
                'payload_setpoint_m'):
        values[key] = status.get(key, math.nan)
    for name in STATE_GAINS:
        values['gain_' + name] = gains.get(name, math.nan)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(STATE_FIELDS),
                                          size=len(STATE_FIELDS), stride=len(STATE_FIELDS))]
    msg.data = [float(values[name]) for name in STATE_FIELDS]
    return msg


def state_fields(msg):
    """Return {field: value} of a balance_controller/state message."""
    names = msg.layout.dim[0].label.split(',') if msg.layout.dim else list(STATE_FIELDS)
    if len(names) != len(msg.data):
        raise ValueError(f'balance_controller/state: {len(names)} names for '
                         f'{len(msg.data)} values')
    return dict(zip(names, msg.data))


class BalanceControllerNode(GraphNode):
    """Run BalanceLoop on the newest sensor data; publish commands, odom and state."""

    def __init__(self, **node_kwargs):
        """Declare parameters, build the loop, and wire topics, services and timers."""
        super().__init__('balance_controller', **node_kwargs)
        self.settings = declare_params(self, NODE_PARAMS)
        s = self.settings
        self._on_sample = s['lockstep'] or s['compute_on_sample']
        if self._on_sample and self.get_parameter('use_sim_time').value:
            # Every time this node uses is a sample stamp (the sim's time) then: it
            # needs no /clock, whose callbacks at the sample rate only cost CPU.
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self._tilt_source = s['tilt_source']
        if self._tilt_source == 'auto':
            compute_only = s['compute_on_sample'] and not s['lockstep']
            self._tilt_source = 'loop' if compute_only else 'imu'
        self.vehicle = load_vehicle_params(resolve_vehicle_params_file(s['vehicle_params_file']))
        self.loop = BalanceLoop(self.vehicle, period_s=1.0 / s['rate'])
        self._redesign = PayloadRedesign()
        self._payload_design_note = ''
        self._declare_loop_params()
        self._odometry = OdometryTracker(self.vehicle)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall_clock = time.perf_counter

        self.pairing = SamplePairing(keep_lone=self._on_sample)
        self.intake = TrajectoryIntake(open_source=CdrTrajectorySource)
        self.timing = LoopTiming(1.0 / s['rate'], s['deadline_tolerance'],
                                 paced_by_samples=self._on_sample)
        self.limits = {}
        self._drop_logged_s = {}
        self._configure_rate_limits()
        self._pending_cmd_vel = None      # (serialized Twist, receipt time s)
        self._pending_setpoint = None     # serialized Float64
        self.rejected = {'cmd_vel': 0, 'payload/setpoint': 0, 'joint_states': 0, 'imu/data': 0}
        self._last_rejection = ''
        self._last_step_wall = None
        self._last_payload_target = None
        self._last_payload_pub_ns = None
        self._have_trajectory = False
        self._last_cmd = None
        self._cmd_wire = Float64ArrayWire(2)
        self._odom_schedule = PublishSchedule()
        self._state_schedule = PublishSchedule()
        self.steps = 0
        self.gaps = 0
        self._enable_pending = s['enable_on_start']
        self._reported_input_counts = (0, 0)
        self._cmd_vel_type = TwistStamped if s['enable_stamped_cmd_vel'] else Twist

        self._cmd_pub = self.create_publisher(Float64MultiArray, 'wheel_cmd',
                                              qos_for('wheel_cmd'))
        self._payload_pub = self.create_publisher(Float64, 'payload/target',
                                                  qos_for('payload/target'))
        self._odom_pub = self.create_publisher(Odometry, 'odom', qos_for('odom'))
        self._state_pub = self.create_publisher(Float64MultiArray, '~/state',
                                                qos_for('balance_controller/state'))
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics',
                                               qos_for('diagnostics'))
        # On the timer the step uses the newest samples: take them at the tick, as bytes.
        # Stepping per sample, their arrival is what starts a step.
        self._inputs = PolledInputs(self)
        if self._on_sample:
            self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                     qos_for('joint_states'))
            self.create_subscription(Imu, 'imu/data', self._on_imu, qos_for('imu/data'))
        else:
            self._inputs.subscribe(JointState, 'joint_states', self._on_joint_states,
                                   qos_for('joint_states'), reader=cdr_reader.joint_state)
            self._inputs.subscribe(Imu, 'imu/data', self._on_imu, qos_for('imu/data'),
                                   reader=cdr_reader.imu)
        # The command inputs are taken serialized: a dropped message costs no parsing,
        # and a trajectory is read point by point away from the callback.
        self.create_subscription(JointTrajectory, 'wheel_trajectory', self._on_trajectory,
                                 qos_for('wheel_trajectory'), raw=True)
        self.create_subscription(self._cmd_vel_type, 'cmd_vel', self._on_cmd_vel,
                                 qos_for('cmd_vel'), raw=True)
        self.create_subscription(Float64, 'payload/setpoint', self._on_payload_setpoint,
                                 qos_for('payload/setpoint'), raw=True)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(Trigger, '~/estop', self._on_estop)
        if not self._on_sample:
            self.create_timer(1.0 / s['rate'], self._on_timer)
        self.create_timer(s['diagnostics_period'], self._publish_diagnostics,
                          clock=self._steady)
        timing = f'timer {s["rate"]:.0f} Hz'
        if self._on_sample:
            timing = 'lockstep, one step per sample' if s['lockstep'] else 'one step per sample'
        self.get_logger().info(
            f'controller {self.loop.params["controller"]}, {timing}, tilt from '
            f'{self._tilt_source}, enable_on_start {s["enable_on_start"]}')

    # -- parameters ------------------------------------------------------------------

    def _declare_loop_params(self):
        specs = self.loop.param_specs
        values = declare_params(self, specs)
        given = {name: value for name, value in values.items()
                 if value != self.loop.params[name]}
        if given:
            # Raises ValueError naming the parameter: the node refuses to start with it.
            self.loop.set_params(given)
        # A payload_mass_kg given at start redesigned the gains: the parameters show them.
        self._show_loop_params(values)
        self._validator = ParamValidator(self, NODE_PARAMS + specs,
                                         apply=self._apply_parameters)

    def _show_loop_params(self, shown):
        """Set the node's parameters that differ from the loop's (`shown`: name -> value)."""
        loop = self.loop.params
        changed = [Parameter(name, value=loop[name]) for name, value in shown.items()
                   if value != loop[name]]
        if changed:
            self.set_parameters(changed)

    def _apply_parameters(self, changes):
        loop_changes = {k: v for k, v in changes.items() if k not in _NODE_PARAM_NAMES}
        payload_mass_kg = loop_changes.pop('payload_mass_kg', None)
        if loop_changes:
            self.loop.set_params(loop_changes)
            self.get_logger().info(
                'parameters changed: ' + ', '.join(f'{k}={v}' for k, v in loop_changes.items()))
        if payload_mass_kg is not None:
            # Seconds of design: made in a process of its own, taken between two steps.
            self._redesign.submit(self.vehicle, payload_mass_kg, self.loop.params,
                                  self.loop.period_s)
            self._payload_design_note = f'designing for {payload_mass_kg:g} kg'
            self.get_logger().info(
                f'payload_mass_kg={payload_mass_kg}: designing the gains and the tilt filter '
                f'for it off the loop; the design for {self.loop.params["payload_mass_kg"]:g} '
                'kg holds until then')
        node_changes = {k: v for k, v in changes.items() if k in _NODE_PARAM_NAMES}
        if node_changes:
            self.settings.update(node_changes)
            self.timing.tolerance = self.settings['deadline_tolerance']
            self._configure_rate_limits()

    def _take_payload_design(self):
        """Switch the loop to a payload design made off the loop, once it is ready."""
        if self._redesign.pending_kg is None:
            return
        try:
            design = self._redesign.take()
        except RuntimeError as err:
            self._payload_design_note = str(err)
            self.get_logger().error(f'{err}; the design for '
                                    f'{self.loop.params["payload_mass_kg"]:g} kg holds')
            return
        if design is None:
            return
        try:
            self.loop.adopt_payload_design(design)
        except ValueError:
            # The filter settings changed while it was made: make it again.
            self._redesign.submit(self.vehicle, design.payload_mass_kg, self.loop.params,
                                  self.loop.period_s)
            return
        self._payload_design_note = f'designed for {design.payload_mass_kg:g} kg'
        self.get_logger().info(f'gains and tilt filter now designed for a payload of '
                               f'{design.payload_mass_kg:g} kg')
        names = loop_params.schedule_param_names()
        self._show_loop_params({name: self.get_parameter(name).value for name in names})

    def _configure_rate_limits(self):
        s = self.settings
        for topic, rate_hz in (('cmd_vel', s['cmd_vel_max_rate_hz']),
                               ('payload/setpoint', s['payload_setpoint_max_rate_hz']),
                               ('wheel_trajectory', s['wheel_trajectory_max_rate_hz'])):
            if topic in self.limits:
                self.limits[topic].configure(rate_hz, s['input_burst'])
            else:
                self.limits[topic] = InputRateLimit(rate_hz, s['input_burst'])

    # -- inputs: sensor samples are stored, commands queued (constant time) ----------

    def _on_joint_states(self, msg):
        try:
            wheels = conversions.wheel_angles_from_joint_state(msg)
            payload = conversions.payload_from_joint_state(msg)
        except ValueError as exc:
            self.rejected['joint_states'] += 1
            self.get_logger().warning(f'joint_states ignored: {exc}',
                                      throttle_duration_sec=1.0)
            return
        stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
        if payload is not None:
            self.pairing.put_payload(payload[0], stamp_ns)
        if wheels is not None:
            self.pairing.put_wheels(wheels[0], stamp_ns)
            if self._on_sample:
                self._step_if_sample_complete()

    def _on_imu(self, msg):
        try:
            theta, rate, theta_var, rate_var = conversions.tilt_from_imu(msg)
        except ValueError as exc:
            self.rejected['imu/data'] += 1
            self.get_logger().warning(f'imu/data ignored: {exc}', throttle_duration_sec=1.0)
            return
        accel = None
        if msg.linear_acceleration_covariance[0] >= 0.0:
            a = msg.linear_acceleration
            accel = (a.x, a.y, a.z)
        ok = math.isfinite(theta_var) and math.isfinite(rate_var)
        self.pairing.put_tilt(TiltEstimate(theta, rate, theta_var, rate_var, ok), accel,
                              conversions.stamp_to_ns(msg.header.stamp))
        if self._on_sample:
            self._step_if_sample_complete()

    def _admit(self, topic):
        limit = self.limits[topic]
        now_s = self._now_s()
        if limit.allow(now_s):
            return True
        # A flood must cost as little as possible per message: one log line a second,
        # decided here rather than by building a throttled one for every drop.
        last_s = self._drop_logged_s.get(topic)
        if last_s is None or not 0.0 <= now_s - last_s < 1.0:
            self._drop_logged_s[topic] = now_s
            self.get_logger().warning(
                f'{topic}: more than {limit.rate_hz:g} messages/s, dropped unread '
                f'(total {limit.dropped})')
        return False

    def _on_trajectory(self, data):
        if not self._admit('wheel_trajectory'):
            return
        self.intake.offer(data, data, self._now_s())
        if self.settings['lockstep']:
            # The sim waits for the command in lockstep: no deadline to keep, and the
            # trajectory is in force for the next sample, as the headless run has it.
            self._advance_intake(budget=None)

    def _on_cmd_vel(self, data):
        # The age of a command is measured from its receipt (diff_drive_controller rule).
        if self._admit('cmd_vel'):
            self._pending_cmd_vel = (data, self._now_s())

    def _on_payload_setpoint(self, data):
        if self._admit('payload/setpoint'):
            self._pending_setpoint = data

    def _reject(self, topic, reason):
        self.rejected[topic] += 1
        self._last_rejection = f'{topic}: {reason}'
        self.get_logger().warning(f'{topic} refused: {reason}', throttle_duration_sec=1.0)

    def _apply_pending_inputs(self):
        # At most one cmd_vel and one setpoint per step: the newest of each.
        if self._pending_cmd_vel is not None:
            data, received_s = self._pending_cmd_vel
            self._pending_cmd_vel = None
            msg = deserialize_message(data, self._cmd_vel_type)
            twist = msg.twist if isinstance(msg, TwistStamped) else msg
            lin, ang = float(twist.linear.x), float(twist.angular.z)
            if math.isfinite(lin) and math.isfinite(ang):
                self.loop.set_cmd_vel(lin, ang, received_s)
            else:
                self._reject('cmd_vel', f'non-finite value ({lin}, {ang})')
        if self._pending_setpoint is not None:
            data = self._pending_setpoint
            self._pending_setpoint = None
            try:
                self.loop.set_payload_setpoint(float(deserialize_message(data, Float64).data))
            except ValueError as exc:
                self._reject('payload/setpoint', str(exc))

    def _advance_intake(self, budget):
        if not self.intake.busy:
            return
        duplicates = self.intake.duplicates
        try:
            converted = self.intake.advance(self.loop.params['trajectory_max_points'], budget)
        except ValueError as exc:
            self.get_logger().error(f'{exc}: trajectory refused')
            return
        if self.intake.duplicates != duplicates:
            # The same message again while it runs: a publisher re-sending for a late
            # subscriber (wheel_trajectory does), not a request to restart it.
            self.get_logger().info('wheel trajectory identical to the one in force: kept '
                                   'running (send a new stamp to restart it)')
        if converted is None:
            return
        # A zero stamp means "start now" (JointTrajectory convention).
        start_s = None if converted.stamp_ns == 0 else converted.stamp_ns / NS_PER_S
        try:
            self.loop.set_trajectory(converted.times_s, converted.positions_rad,
                                     converted.rates_rad_s, start_time_s=start_s)
        except ValueError as exc:
            self.intake.refuse(exc)
            self.get_logger().error(f'wheel_trajectory: {exc}: trajectory refused')
            return
        end_s = (self._now_s() if start_s is None else start_s) + converted.duration_s
        self.intake.in_force(converted.fingerprint, end_s)
        first = not self._have_trajectory
        self._have_trajectory = True
        self.get_logger().info(
            f'wheel trajectory: {len(converted.times_s)} points over '
            f'{converted.duration_s:.2f} s, start '
            f'{"now" if start_s is None else f"{start_s:.3f} s"}')
        if first and self._on_sample:
            # The sample the sim is waiting on may already be here.
            self.pairing.offer_again()
            self._step_if_sample_complete()

    def _on_enable(self, request, response):
        self.loop.enable(request.data)
        self._enable_pending = False
        response.success = True
        response.message = 'enabled' if request.data else 'disabled: motors 0 V'
        if not request.data:
            self._publish_zero()
        self.get_logger().info(response.message)
        return response

    def _on_estop(self, request, response):
        self.loop.estop()
        self._enable_pending = False
        self._publish_zero()
        response.success = True
        response.message = 'estop latched: motors 0 V until re-enabled'
        self.get_logger().warning(response.message)
        return response

    # -- the control step -------------------------------------------------------------

    def _now_s(self):
        if self._on_sample:
            # Stepping on sample stamps: "now" is the newest sample's time.
            wheels = self.pairing.wheels
            return 0.0 if wheels is None else wheels[1] / NS_PER_S
        return self.now_ns() / NS_PER_S

    def _on_timer(self):
        self._inputs.take()
        if self.pairing.ready:
            self._step(self._now_s(), self.pairing.wheels[1])
        else:
            self._advance_intake(self.settings['trajectory_points_per_step'])

    def _step_if_sample_complete(self):
        if (self.settings['wait_for_trajectory'] and self.settings['lockstep']
                and not self._have_trajectory):
            return
        decision = self.pairing.decide()
        if decision.action == 'resend' and self._last_cmd is not None:
            self._payload_pub.publish(Float64(data=float(self._last_payload_target)))
            self._cmd_pub.publish(self._last_cmd)
        elif decision.action == 'restart':
            # A restarted sensor side must find the motors at 0 V, never the old command.
            t_s = decision.stamp_ns / NS_PER_S
            last_s = self.pairing.last_computed_ns / NS_PER_S
            self.loop.supervisor.trip(t_s, f'sample time went back from {last_s:.3f} s to '
                                           f'{t_s:.3f} s: the sensor side restarted')
            self._step(t_s, decision.stamp_ns)
        elif decision.action == 'step':
            self._bridge_gap(decision.stamp_ns)
            self._step(decision.stamp_ns / NS_PER_S, decision.stamp_ns)

    def _bridge_gap(self, stamp_ns):
        """Predict the estimator over the samples lost before `stamp_ns`, or restart it."""
        last_ns = self.pairing.last_computed_ns
        if last_ns is None:
            return
        missed = round((stamp_ns - last_ns) / (self.loop.period_s * NS_PER_S))
        if 1 < missed <= MAX_MISSED_PERIODS:
            period_ns = (stamp_ns - last_ns) / missed
            lone = {round((k - last_ns) / period_ns): v
                    for k, v in self.pairing.lone_halves(last_ns, stamp_ns).items()}
            self.loop.predict_missed([(lone.get(i, {}).get('wheels'), lone.get(i, {}).get('accel'))
                                      for i in range(1, missed)])
        elif missed > MAX_MISSED_PERIODS:
            # A frozen controller or a long loss: a prediction that long knows nothing of a
            # fall, so the estimate starts again from this sample (the tilt limit judges it).
            self.loop.restart_estimate()
            self.gaps += 1
            self.get_logger().warning(
                f'{(stamp_ns - last_ns) / NS_PER_S:.3f} s without a complete sample (more '
                f'than {MAX_MISSED_PERIODS} periods): tilt estimate started again')

    def _step(self, t_s, sample_ns):
        wall0 = self._wall_clock()
        if self._enable_pending:
            self.loop.enable(True)
            self._enable_pending = False
        self._apply_pending_inputs()
        measurement = self.pairing.measurement(self._tilt_source == 'imu')
        output = self.loop.step(t_s, measurement)
        reason = self.loop.supervisor.new_trip()
        if reason is not None:
            # Once per trip: the latch holds 0 V until re-enabled, so later samples add nothing.
            self.get_logger().error(f'supervisor tripped at t={t_s:.3f} s, motors 0 V until '
                                    f're-enabled: {reason}')
        # payload/target first: the sim applies the latest one when the command arrives.
        self._publish_payload_target(output.payload_target_m, t_s)
        # CDR bytes packed into one template (re-sent as they are in lockstep).
        self._last_cmd = self._cmd_wire.pack(
            conversions.wheel_cmd_label(conversions.stamp_from_ns(sample_ns)),
            (output.volts_l, output.volts_r))
        self._cmd_pub.publish(self._last_cmd)
        self.pairing.computed(sample_ns)
        wall1 = self._wall_clock()
        self.timing.step(wall0, wall1)
        compute_s = wall1 - wall0
        period_s = math.nan if self._last_step_wall is None else wall0 - self._last_step_wall
        self._last_step_wall = wall0
        self.steps += 1
        stamp = conversions.stamp_from_ns(round(t_s * NS_PER_S))
        # The tilt the loop used (imu/data's, or its own estimator's).
        tilt = output.status.get('tilt_rad', self.pairing.tilt[0].theta_rad)
        wheels = self.pairing.wheels[0]
        self._odometry.update(t_s, wheels[0], wheels[1], tilt)
        if self._odom_schedule.due(t_s, self.settings['odom_rate']) and heard(self._odom_pub):
            odo = self._odometry
            x_m, y_m, yaw_rad = odo.pose
            self._odom_pub.publish(conversions.odometry_msg(
                stamp, x_m, y_m, yaw_rad, pitch_rad=tilt, v_m_s=odo.v_m_s,
                yaw_rate_rad_s=odo.yaw_rate_rad_s,
                pitch_rate_rad_s=output.status.get('tilt_rate_rad_s', 0.0)))
        if (self._state_schedule.due(t_s, self.settings['state_rate'])
                and heard(self._state_pub)):
            # The gains in force (lqr blends toward its recovery gains at large tilt).
            gains = output.status.get('gains')
            if gains is None:
                q_m = measurement.payload_q_m if measurement.payload_q_m is not None else 0.0
                gains = self.loop.controller.gains_at(q_m).as_dict()
            self._state_pub.publish(state_msg(t_s, output, gains, period_s, compute_s))
        self.last_output = output
        # After the command, constant time but for the one step that switches design.
        self._take_payload_design()
        # After the command: a trajectory being read costs a bounded share of the period.
        if not self.settings['lockstep']:
            self._advance_intake(self.settings['trajectory_points_per_step'])

    def _publish_payload_target(self, target_m, t_s):
        now_ns = round(t_s * NS_PER_S)
        changed = self._last_payload_target is None or target_m != self._last_payload_target
        stale = (self._last_payload_pub_ns is None
                 or now_ns - self._last_payload_pub_ns >= NS_PER_S // 10)
        if changed or stale:
            self._payload_pub.publish(Float64(data=float(target_m)))
            self._last_payload_target = target_m
            self._last_payload_pub_ns = now_ns

    def _publish_zero(self):
        # Immediate 0 V, not waiting for the next step; in lockstep the sim's next
        # sample brings the regular (also 0 V) command with the sample's stamp.
        if not self.settings['lockstep']:
            self._cmd_pub.publish(conversions.wheel_cmd_msg(0.0, 0.0))

    def _publish_diagnostics(self):
        self._take_payload_design()
        loop = self.loop
        status = getattr(self, 'last_output', None)
        status = status.status if status is not None else {}
        timing = self.timing.report()
        if status.get('tripped'):
            level = conversions.DIAG_ERROR
            message = f'tripped: {status.get("trip_reason")}'
        elif status.get('estopped'):
            level, message = conversions.DIAG_WARN, 'estop latched'
        elif not loop.enabled:
            level, message = conversions.DIAG_WARN, 'disabled (motors 0 V)'
        elif not self.pairing.ready:
            level, message = conversions.DIAG_STALE, 'waiting for joint_states and imu/data'
        elif self._silent_s() is not None:
            level = conversions.DIAG_WARN
            message = (f'no complete sensor sample for {self._silent_s():.1f} s (wall clock): '
                       'the sensor side is silent')
        elif timing['window_deadline_misses']:
            level = conversions.DIAG_WARN
            message = (f'balancing; {timing["window_deadline_misses"]} of '
                       f'{timing["window_steps"]} steps missed their deadline')
        else:
            level, message = conversions.DIAG_OK, 'balancing'
        values = {'controller': loop.params['controller'], 'source': status.get('source', ''),
                  'lockstep': self.settings['lockstep'], 'resends': self.pairing.resends,
                  'sample_mismatches': self.pairing.mismatches,
                  'sensor_restarts': self.pairing.restarts, 'sample_gaps': self.gaps,
                  'nominal_period_ms': 1e3 * self.timing.period_s,
                  'payload_mass_kg': loop.params['payload_mass_kg'],
                  'payload design': self._payload_design_note, **timing}
        stamp = conversions.stamp_from_ns(round(self._now_s() * NS_PER_S))
        diags = [conversions.diagnostic_status(
            f'{self.get_name()}: control loop', self.get_fully_qualified_name(), level,
            message, values), self._inputs_status()]
        self._diag_pub.publish(conversions.diagnostic_array(stamp, diags))

    def _silent_s(self):
        """Return the wall seconds since the last step when beyond sample_timeout, else None."""
        timeout_s = self.settings['sample_timeout']
        if (not self._on_sample or self.settings['lockstep'] or timeout_s <= 0.0
                or self._last_step_wall is None):
            return None
        silent_s = self._wall_clock() - self._last_step_wall
        return silent_s if silent_s > timeout_s else None

    def _inputs_status(self):
        intake = self.intake
        values = {}
        for topic, limit in self.limits.items():
            values[f'{topic} accepted'] = limit.accepted
            values[f'{topic} dropped (rate limit)'] = limit.dropped
        values.update({f'{topic} refused': n for topic, n in self.rejected.items()})
        values.update({
            'wheel_trajectory refused': intake.refused,
            'wheel_trajectory superseded': intake.superseded,
            'wheel_trajectory duplicates': intake.duplicates,
            'wheel_trajectory in force': intake.accepted,
            'wheel_trajectory points read': intake.points_read,
            'last refusal': intake.last_refusal or self._last_rejection})
        counts = (sum(limit.dropped for limit in self.limits.values()),
                  sum(self.rejected.values()) + intake.refused)
        if counts != self._reported_input_counts:
            level = conversions.DIAG_WARN
            message = (f'{counts[0]} messages dropped by rate limits, {counts[1]} refused '
                       f'in total (some since the last report)')
        else:
            level, message = conversions.DIAG_OK, 'inputs within their limits'
        self._reported_input_counts = counts
        return conversions.diagnostic_status(
            f'{self.get_name()}: inputs', self.get_fully_qualified_name(), level, message,
            values)

    def destroy_node(self):
        """Stop a payload design in the making, then destroy the node."""
        self._redesign.close()
        return super().destroy_node()

    def on_shutdown(self):
        """Send 0 V once more so that the motor side does not wait for its timeout."""
        try:
            self._cmd_pub.publish(conversions.wheel_cmd_msg(0.0, 0.0))
        except Exception:  # noqa: B902 - the context may already be shut down
            pass


def main(args=None):
    """Run the balance_controller node."""
    return run_node(BalanceControllerNode, args=args)


if __name__ == '__main__':
    sys.exit(main())
