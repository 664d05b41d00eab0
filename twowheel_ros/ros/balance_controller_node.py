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
`controller`) is a ROS parameter of the same name, changeable at run time; a change
is applied through `BalanceLoop.set_params` and refused with its reason when that
raises. The node's own parameters are in `NODE_PARAMS`.
"""

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension
from std_srvs.srv import SetBool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import Measurement
from twowheel_ros.control.estimator import TiltEstimate
from twowheel_ros.model import odometry
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.publish_rate import publish_rate_spec
from twowheel_ros.ros.infra.publish_rate import PublishSchedule
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.wheel_trajectory_node import trajectory_from_msg

NS_PER_S = 1_000_000_000
TILT_SOURCES = ('auto', 'imu', 'loop')

NODE_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('rate', 200.0, 'control rate (timer mode; lockstep follows the sim)', 'Hz',
              low=1.0, high=2000.0, read_only=True),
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


class OdometryTracker:
    """
    The `odom` pose and twist: `odometry.Odometry` plus rates from successive samples.

    The first sample sets the origin (pose 0 at the wheels' angles then).
    """

    def __init__(self, params):
        """Create for VehicleParams `params` (wheel radius and track)."""
        self._odometry = odometry.Odometry(params)
        self._last = None
        self.v_m_s = 0.0
        self.yaw_rate_rad_s = 0.0

    @property
    def pose(self):
        """Return (x_m, y_m, yaw_rad)."""
        return self._odometry.x_m, self._odometry.y_m, self._odometry.phi_rad

    def update(self, t_s, encoder_l_rad, encoder_r_rad, tilt_rad):
        """Advance with encoder angles relative to the body and the tilt at time t_s."""
        d_l, d_r = odometry.wheel_angles_from_encoders(encoder_l_rad, encoder_r_rad, tilt_rad)
        if self._last is None:
            self._odometry.reset(d_l, d_r)
            self._last = (t_s, 0.0, 0.0, 0.0)
            return
        x, y, yaw = self._odometry.update(d_l, d_r)
        t0, x0, y0, yaw0 = self._last
        dt = t_s - t0
        if dt > 0.0:
            self.v_m_s = math.hypot(x - x0, y - y0) / dt * (
                1.0 if (x - x0) * math.cos(yaw) + (y - y0) * math.sin(yaw) >= 0.0 else -1.0)
            self.yaw_rate_rad_s = (yaw - yaw0) / dt
        self._last = (t_s, x, y, yaw)


def _stamp_s(stamp):
    return conversions.stamp_to_ns(stamp) / NS_PER_S


def _ros_value(value):
    """Return a value as a plain Python one (rclpy gives double arrays as array.array)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
        return value
    return [float(v) for v in value]


def _trajectory_fingerprint(msg):
    """Return what identifies a JointTrajectory: stamp, joint names and every point."""
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.joint_names),
            tuple((pt.time_from_start.sec, pt.time_from_start.nanosec, tuple(pt.positions),
                   tuple(pt.velocities)) for pt in msg.points))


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
            # needs no /clock, whose callbacks cost about 15 % of a shared core.
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self._tilt_source = s['tilt_source']
        if self._tilt_source == 'auto':
            compute_only = s['compute_on_sample'] and not s['lockstep']
            self._tilt_source = 'loop' if compute_only else 'imu'
        self.vehicle = load_vehicle_params(resolve_vehicle_params_file(s['vehicle_params_file']))
        self.loop = BalanceLoop(self.vehicle, period_s=1.0 / s['rate'])
        self._declare_loop_params()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._odometry = OdometryTracker(self.vehicle)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        self._wheels = None          # ((l, r) rad, stamp msg)
        self._payload_q = None       # (Q m, stamp msg)
        self._tilt = None            # (TiltEstimate, accel (fx, fy, fz) or None, stamp msg)
        self._last_computed_ns = None
        self._last_step_wall = None
        self._last_payload_target = None
        self._last_payload_pub_ns = None
        self._fresh_wheels = False
        self._fresh_tilt = False
        self._used_ns = (None, None)  # stamps of the last sample handed to the loop
        self._have_trajectory = False
        # (fingerprint, end time s) of the trajectory in force, to spot re-sends.
        self._active_trajectory = None
        self.duplicate_trajectories = 0
        self._last_cmd = None
        self._odom_schedule = PublishSchedule()
        self._state_schedule = PublishSchedule()
        self.steps = 0
        self.resends = 0
        self.sample_mismatches = 0
        self._enable_pending = s['enable_on_start']

        self._cmd_pub = self.create_publisher(Float64MultiArray, 'wheel_cmd',
                                              qos_for('wheel_cmd'))
        self._payload_pub = self.create_publisher(Float64, 'payload/target',
                                                  qos_for('payload/target'))
        self._odom_pub = self.create_publisher(Odometry, 'odom', qos_for('odom'))
        self._state_pub = self.create_publisher(Float64MultiArray, '~/state',
                                                qos_for('balance_controller/state'))
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics',
                                               qos_for('diagnostics'))
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 qos_for('joint_states'))
        self.create_subscription(Imu, 'imu/data', self._on_imu, qos_for('imu/data'))
        self.create_subscription(JointTrajectory, 'wheel_trajectory', self._on_trajectory,
                                 qos_for('wheel_trajectory'))
        cmd_type = TwistStamped if s['enable_stamped_cmd_vel'] else Twist
        self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd_vel, qos_for('cmd_vel'))
        self.create_subscription(Float64, 'payload/setpoint', self._on_payload_setpoint,
                                 qos_for('payload/setpoint'))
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
        defaults = self.loop.params
        given = {}
        for name, value in defaults.items():
            desc = ParameterDescriptor(
                description=f'BalanceLoop tunable {name} (validated by BalanceLoop.set_param)')
            param = self.declare_parameter(name, _ros_value(value), desc)
            if _ros_value(param.value) != _ros_value(value):
                given[name] = param.value
        if given:
            # Raises ValueError naming the parameter: the node refuses to start with it.
            self.loop.set_params({k: _ros_value(v) for k, v in given.items()})

    def _on_set_parameters(self, parameters):
        changes = {}
        for param in parameters:
            if param.name in _NODE_PARAM_NAMES:
                spec = next(sp for sp in NODE_PARAMS if sp.name == param.name)
                if spec.read_only:
                    return SetParametersResult(
                        successful=False,
                        reason=f'parameter {param.name!r} is read-only (set it at start-up)')
                try:
                    self.settings[param.name] = spec.validate(param.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name in self.loop.params:
                changes[param.name] = _ros_value(param.value)
        if changes:
            try:
                self.loop.set_params(changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.get_logger().info(
                'parameters changed: ' + ', '.join(f'{k}={v}' for k, v in changes.items()))
        return SetParametersResult(successful=True)

    # -- inputs ----------------------------------------------------------------------

    def _on_joint_states(self, msg):
        try:
            wheels = conversions.wheel_angles_from_joint_state(msg)
            payload = conversions.payload_from_joint_state(msg)
        except ValueError as exc:
            self.get_logger().warning(f'joint_states ignored: {exc}',
                                      throttle_duration_sec=1.0)
            return
        if payload is not None:
            self._payload_q = (payload[0], msg.header.stamp)
        if wheels is not None:
            self._wheels = (wheels[0], msg.header.stamp)
            self._fresh_wheels = True
            if self._on_sample:
                self._step_if_sample_complete()

    def _on_imu(self, msg):
        try:
            theta, rate, theta_var, rate_var = conversions.tilt_from_imu(msg)
        except ValueError as exc:
            self.get_logger().warning(f'imu/data ignored: {exc}', throttle_duration_sec=1.0)
            return
        accel = None
        if msg.linear_acceleration_covariance[0] >= 0.0:
            a = msg.linear_acceleration
            accel = (a.x, a.y, a.z)
        ok = math.isfinite(theta_var) and math.isfinite(rate_var)
        self._tilt = (TiltEstimate(theta, rate, theta_var, rate_var, ok), accel,
                      msg.header.stamp)
        self._fresh_tilt = True
        if self._on_sample:
            self._step_if_sample_complete()

    def _on_trajectory(self, msg):
        try:
            start_ns, ref = trajectory_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f'{exc}: trajectory refused')
            return
        path = ref.path
        # A zero stamp means "start now" (JointTrajectory convention).
        start_s = None if start_ns == 0 else start_ns / NS_PER_S
        now_s = self._now_s()
        fingerprint = _trajectory_fingerprint(msg)
        active = self._active_trajectory
        if active is not None and active[0] == fingerprint and now_s <= active[1]:
            # The same message again while it runs: a publisher re-sending for a late
            # subscriber (wheel_trajectory does), not a request to restart it.
            self.duplicate_trajectories += 1
            self.get_logger().info('wheel trajectory identical to the one in force: kept '
                                   'running (send a new stamp to restart it)')
            return
        end_s = (now_s if start_s is None else start_s) + float(path.times_s[-1])
        self._active_trajectory = (fingerprint, end_s)
        self.loop.set_trajectory(path.times_s, path.values, path.rates, start_time_s=start_s)
        first = not self._have_trajectory
        self._have_trajectory = True
        self.get_logger().info(
            f'wheel trajectory: {len(path.times_s)} points over {path.times_s[-1]:.2f} s, '
            f'start {"now" if start_s is None else f"{start_s:.3f} s"}')
        if first and self._on_sample and self._wheels and self._tilt:
            # The sample the sim is waiting on may already be here.
            self._fresh_wheels = self._fresh_tilt = True
            self._step_if_sample_complete()

    def _on_cmd_vel(self, msg):
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        lin, ang = float(twist.linear.x), float(twist.angular.z)
        if not (math.isfinite(lin) and math.isfinite(ang)):
            self.get_logger().warning('cmd_vel with a non-finite value ignored',
                                      throttle_duration_sec=1.0)
            return
        # The age of a command is measured from its receipt (diff_drive_controller rule).
        self.loop.set_cmd_vel(lin, ang, self._now_s())

    def _on_payload_setpoint(self, msg):
        try:
            self.loop.set_payload_setpoint(float(msg.data))
        except ValueError as exc:
            self.get_logger().warning(f'payload/setpoint refused: {exc}',
                                      throttle_duration_sec=1.0)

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
            return 0.0 if self._wheels is None else _stamp_s(self._wheels[1])
        return self.get_clock().now().nanoseconds / NS_PER_S

    def _on_timer(self):
        if self._wheels is None or self._tilt is None:
            return
        self._step(self._now_s(), self._wheels[1])

    def _step_if_sample_complete(self):
        # Lockstep rule (doc/architecture.md): one step per sample, once both its
        # wheels joint_states and its imu/data (same stamp) are here; a sample the
        # sim re-sends (same stamps) is answered with the same command, no new step.
        if not (self._fresh_wheels and self._fresh_tilt):
            return
        if (self.settings['wait_for_trajectory'] and self.settings['lockstep']
                and not self._have_trajectory):
            return
        wheel_stamp = self._wheels[1]
        wheel_ns = conversions.stamp_to_ns(wheel_stamp)
        tilt_ns = conversions.stamp_to_ns(self._tilt[2])
        if wheel_ns != tilt_ns:
            self.sample_mismatches += 1
            # Keep the newer one and wait for its partner.
            if wheel_ns > tilt_ns:
                self._fresh_tilt = False
            else:
                self._fresh_wheels = False
            return
        self._fresh_wheels = self._fresh_tilt = False
        if self._last_computed_ns is not None and wheel_ns <= self._last_computed_ns:
            if wheel_ns == self._last_computed_ns and self._last_cmd is not None:
                self.resends += 1
                self._payload_pub.publish(Float64(data=float(self._last_payload_target)))
                self._cmd_pub.publish(self._last_cmd)
            return
        self._step(wheel_ns / NS_PER_S, wheel_stamp)

    def _measurement(self):
        # A sample is used once: a timer step with no new sample since the last step
        # hands the loop "dropped" (None) fields, so its estimator predicts instead of
        # fusing the same sample twice.
        wheels, wheel_stamp = self._wheels
        tilt, accel, tilt_stamp = self._tilt
        wheel_ns = conversions.stamp_to_ns(wheel_stamp)
        tilt_ns = conversions.stamp_to_ns(tilt_stamp)
        new_wheels = wheel_ns != self._used_ns[0]
        new_tilt = tilt_ns != self._used_ns[1]
        self._used_ns = (wheel_ns, tilt_ns)
        q = None
        q_stamp_s = None
        if self._payload_q is not None:
            q, q_stamp = self._payload_q
            q_stamp_s = _stamp_s(q_stamp)
        use_imu_tilt = self._tilt_source == 'imu' or accel is None
        return Measurement(
            wheel_rel_rad=tuple(wheels) if new_wheels else None,
            accel_mps2=accel if new_tilt else None, payload_q_m=q,
            wheel_stamp_s=_stamp_s(wheel_stamp), accel_stamp_s=_stamp_s(tilt_stamp),
            payload_stamp_s=q_stamp_s,
            tilt=tilt if use_imu_tilt else None,
            tilt_stamp_s=_stamp_s(tilt_stamp))

    def _step(self, t_s, sample_stamp):
        wall0 = time.perf_counter()
        if self._enable_pending:
            self.loop.enable(True)
            self._enable_pending = False
        measurement = self._measurement()
        output = self.loop.step(t_s, measurement)
        # payload/target first: the sim applies the latest one when the command arrives.
        self._publish_payload_target(output.payload_target_m, t_s)
        # One message, filled again every step (re-sent as is in lockstep).
        self._last_cmd = conversions.wheel_cmd_msg(output.volts_l, output.volts_r,
                                                   sample_stamp, msg=self._last_cmd)
        self._cmd_pub.publish(self._last_cmd)
        self._last_computed_ns = conversions.stamp_to_ns(sample_stamp)
        compute_s = time.perf_counter() - wall0
        period_s = math.nan if self._last_step_wall is None else wall0 - self._last_step_wall
        self._last_step_wall = wall0
        self.steps += 1
        stamp = conversions.stamp_from_ns(round(t_s * NS_PER_S))
        # The tilt the loop used (imu/data's, or its own estimator's).
        tilt = output.status.get('tilt_rad', self._tilt[0].theta_rad)
        wheels = self._wheels[0]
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
        loop = self.loop
        status = getattr(self, 'last_output', None)
        status = status.status if status is not None else {}
        if status.get('tripped'):
            level = conversions.DIAG_ERROR
            message = f'tripped: {status.get("trip_reason")}'
        elif status.get('estopped'):
            level, message = conversions.DIAG_WARN, 'estop latched'
        elif not loop.enabled:
            level, message = conversions.DIAG_WARN, 'disabled (motors 0 V)'
        elif self._wheels is None or self._tilt is None:
            level, message = conversions.DIAG_STALE, 'waiting for joint_states and imu/data'
        else:
            level, message = conversions.DIAG_OK, 'balancing'
        values = {'controller': loop.params['controller'], 'steps': self.steps,
                  'source': status.get('source', ''),
                  'lockstep': self.settings['lockstep'], 'resends': self.resends,
                  'sample_mismatches': self.sample_mismatches}
        diag = conversions.diagnostic_status(
            f'{self.get_name()}: control loop', self.get_fully_qualified_name(), level,
            message, values)
        self._diag_pub.publish(conversions.diagnostic_array(
            conversions.stamp_from_ns(round(self._now_s() * NS_PER_S)), [diag]))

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
