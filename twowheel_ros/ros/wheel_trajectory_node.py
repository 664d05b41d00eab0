"""
The `wheel_trajectory` node: publish a scenario of doc/scenarios.md or a reference file.

What it publishes, for the scenario (`scenario`) or file (`reference_file`):

- `wheel_trajectory` (trajectory_msgs/JointTrajectory): the whole wheel reference
  in one message, joints `left_wheel_joint`, `right_wheel_joint`, absolute angles
  (rad, relative to the pose when the controller was enabled) over
  time_from_start, velocities (rad/s) when the reference has them.
  `header.stamp` is the time (node clock) of the scenario's t = 0. Piecewise
  references (steps, ramps, files) are sent as their knots, where a repeated
  time_from_start is a step (the later point holds from that instant on); smooth
  ones (sine) are sampled every `sample_period` seconds with their rates. The
  message is sent again whenever a new subscriber matches (the topic is volatile,
  so a controller that starts late still gets it).
- `payload/setpoint` (std_msgs/Float64, m): every `1/rate` s while the profile
  changes, and once a second otherwise; not at all for a scenario whose payload stays
  at 0 and that has nothing else to stream (step, staged, sine: no timer runs).
- `cmd_vel` (Twist or TwistStamped by `enable_stamped_cmd_vel`): the `drive`
  scenario's script, every `1/rate` s until `cmd_vel_tail` s after its end (its
  wheel_trajectory is a single hold-still point).
- `sim/disturbance` (geometry_msgs/WrenchStamped): the `push` scenario's force
  while it is held, when `publish_disturbances` is true (simulation only).

Timing: `start_time` >= 0 puts t = 0 at that node-clock time (seconds; with
`use_sim_time` the sim's time, so a lockstep run lines up with the headless
runner); a negative `start_time` puts it `start_delay` s after the node's first
tick. A zero stamp means "start now" to the controller (JointTrajectory rule), so
`start_time: 0.0` starts the reference at the controller's next step.
"""

import sys

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from twowheel_ros.control.trajectory_intake import convert_all
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.infra.conversions import stamp_from_ns
from twowheel_ros.ros.infra.conversions import WHEEL_JOINTS
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.ros.infra.trajectory_wire import MessageTrajectorySource
from twowheel_ros.scenarios.catalogue import build_scenario
from twowheel_ros.scenarios.catalogue import PiecewiseWheelReference
from twowheel_ros.scenarios.catalogue import scenario_from_reference
from twowheel_ros.scenarios.catalogue import SCENARIO_NAMES
from twowheel_ros.scenarios.reference_file import load_reference_file

NS_PER_S = 1_000_000_000
# Wall seconds between checks for a newly matched wheel_trajectory subscriber.
MATCH_CHECK_PERIOD_S = 0.05
# Seconds between repeats of an unchanging payload setpoint.
PAYLOAD_REPEAT_S = 1.0


def _duration_msg(t_s):
    t_ns = int(round(float(t_s) * NS_PER_S))
    return Duration(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def reference_points(reference, sample_period_s):
    """
    Return (times_s, positions (n, 2) rad, rates (n, 2) rad/s or None) to send.

    Piecewise references give their knots (with their given rates, if any);
    anything else is sampled every `sample_period_s` with its rates.
    """
    if isinstance(reference, PiecewiseWheelReference):
        path = reference.path
        return path.times_s.copy(), path.values.copy(), (
            None if path.rates is None else path.rates.copy())
    times, pos, rate = reference.points(sample_period_s)
    return times, pos, rate


def trajectory_msg(start_stamp, times_s, positions_rad, rates_rad_s=None):
    """Return the JointTrajectory of wheel references that start at `start_stamp`."""
    times = np.asarray(times_s, dtype=float)
    pos = np.asarray(positions_rad, dtype=float).reshape(-1, 2)
    if times.size != pos.shape[0]:
        raise ValueError(f'wheel trajectory: {times.size} times but {pos.shape[0]} points')
    rates = None if rates_rad_s is None else np.asarray(rates_rad_s, dtype=float).reshape(-1, 2)
    msg = JointTrajectory()
    msg.header.stamp = start_stamp
    msg.joint_names = list(WHEEL_JOINTS)
    points = []
    for k in range(times.size):
        point = JointTrajectoryPoint()
        point.positions = [float(pos[k, 0]), float(pos[k, 1])]
        if rates is not None:
            point.velocities = [float(rates[k, 0]), float(rates[k, 1])]
        point.time_from_start = _duration_msg(times[k])
        points.append(point)
    msg.points = points
    return msg


def trajectory_from_msg(msg):
    """
    Return (start_ns, PiecewiseWheelReference) of a wheel_trajectory message.

    The rules are control/trajectory_intake.TrajectoryConversion's (both wheel
    joints exactly once, in any order; times not decreasing; every value finite;
    velocities on every point or on none). Raises ValueError naming the reason.
    """
    converted = convert_all(MessageTrajectorySource(msg))
    pos, rates = converted.positions_rad, converted.rates_rad_s
    if rates is None:
        ref = PiecewiseWheelReference(converted.times_s, pos[:, 0], pos[:, 1])
    else:
        ref = PiecewiseWheelReference(converted.times_s, pos[:, 0], pos[:, 1],
                                      rates[:, 0], rates[:, 1])
    return converted.stamp_ns, ref


PARAM_SPECS = (
    vehicle_params_file_spec(),
    ParamSpec('scenario', 'step', 'scenario of scenarios.md to publish ("" = none)',
              choices=('',) + SCENARIO_NAMES, read_only=True),
    ParamSpec('reference_file', '', 'CSV or YAML reference file; overrides scenario',
              read_only=True),
    ParamSpec('duration', 0.0, 'run length override; 0 = the scenario default', 's',
              low=0.0, high=1e6, read_only=True),
    ParamSpec('start_time', -1.0, 'node-clock time of t = 0; < 0 = start_delay after start',
              's', low=-1.0, high=1e9, read_only=True),
    ParamSpec('start_delay', 0.5, 'delay from the first tick to t = 0 when start_time < 0',
              's', low=0.0, high=3600.0, read_only=True),
    ParamSpec('rate', 50.0, 'publish rate of payload setpoints and cmd_vel', 'Hz',
              low=1.0, high=1000.0, read_only=True),
    ParamSpec('sample_period', 0.02, 'sampling of smooth references into points', 's',
              low=1e-3, high=1.0, read_only=True),
    ParamSpec('enable_stamped_cmd_vel', False, 'publish cmd_vel as TwistStamped',
              read_only=True),
    ParamSpec('cmd_vel_tail', 0.5, 'zero cmd_vel sent for this long after the script', 's',
              low=0.0, high=60.0, read_only=True),
    ParamSpec('publish_disturbances', False, 'publish the push scenario on sim/disturbance',
              read_only=True),
)


class WheelTrajectoryNode(GraphNode):
    """Publish one scenario (or reference file) on the reference topics."""

    def __init__(self, **node_kwargs):
        """Load the scenario from the parameters and set up publishers and the tick."""
        super().__init__('wheel_trajectory', **node_kwargs)
        self.values = declare_params(self, PARAM_SPECS)
        v = self.values
        params = load_vehicle_params(resolve_vehicle_params_file(v['vehicle_params_file']))
        duration = v['duration'] or None
        self.scenario = None
        if v['reference_file']:
            data = load_reference_file(v['reference_file'])
            self.scenario = scenario_from_reference(
                v['reference_file'], data.wheel_reference(), duration_s=duration,
                payload_setpoint=data.payload_setpoint())
        elif v['scenario']:
            self.scenario = build_scenario(v['scenario'], params, duration_s=duration)
        self._stamped = v['enable_stamped_cmd_vel']
        self._traj_pub = self.create_publisher(
            JointTrajectory, 'wheel_trajectory', qos_for('wheel_trajectory'))
        self._payload_pub = self.create_publisher(
            Float64, 'payload/setpoint', qos_for('payload/setpoint'))
        self._cmd_pub = self.create_publisher(
            TwistStamped if self._stamped else Twist, 'cmd_vel', qos_for('cmd_vel'))
        self._dist_pub = None
        if v['publish_disturbances']:
            self._dist_pub = self.create_publisher(
                WrenchStamped, 'sim/disturbance', qos_for('sim/disturbance'))
        self.start_ns = None
        self._trajectory = None
        self._matched = 0
        self._last_payload = None
        self._last_payload_ns = None
        self.trajectory_sends = 0
        self._pushing = False
        if self.scenario is not None:
            self._trajectory = self._trajectory_points()
            if self._streams():
                self.create_timer(1.0 / v['rate'], self._tick)
            # Matching runs on wall time: in a lockstep sim whose controller waits
            # for the trajectory, simulated time (and a sim-clock timer) stands still.
            self.create_timer(MATCH_CHECK_PERIOD_S, self._send_trajectory_if_new_subscriber,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            name = self.scenario.name
            self.get_logger().info(
                f'scenario {name!r}, {self.scenario.duration_s:.1f} s, '
                f'{len(self._trajectory[0]) if self._trajectory else 0} trajectory points')
        else:
            self.get_logger().info('no scenario and no reference file: publishing nothing')

    def _streams(self):
        """Return True if the scenario has anything to stream beyond its trajectory."""
        profile = self.scenario.payload_setpoint
        moving_payload = profile.times_s.size > 1 or float(profile.values[0, 0]) != 0.0
        pushes = self._dist_pub is not None and bool(self.scenario.disturbances)
        return moving_payload or bool(self.scenario.cmd_vel_script) or pushes

    def _trajectory_points(self):
        # The drive scenario moves by cmd_vel (its wheel reference is only the intent):
        # it sends a hold-still trajectory, which also starts a controller that waits
        # for one (lockstep wait_for_trajectory); cmd_vel then takes over.
        if self.scenario.cmd_vel_script:
            return np.zeros(1), np.zeros((1, 2)), None
        return reference_points(self.scenario.wheel_reference, self.values['sample_period'])

    def _start(self, now_ns):
        if self.start_ns is None:
            if self.values['start_time'] >= 0.0:
                self.start_ns = int(round(self.values['start_time'] * NS_PER_S))
            else:
                self.start_ns = now_ns + int(round(self.values['start_delay'] * NS_PER_S))
        return self.start_ns

    def _tick(self):
        now_ns = self.get_clock().now().nanoseconds
        t_s = (now_ns - self._start(now_ns)) / NS_PER_S
        self._send_payload(now_ns, max(t_s, 0.0))
        if self.scenario.cmd_vel_script and t_s >= 0.0:
            self._send_cmd_vel(t_s)
        if self._dist_pub is not None and self.scenario.disturbances:
            self._send_disturbance(t_s)

    def _send_trajectory_if_new_subscriber(self):
        if self._trajectory is None:
            return
        count = self._traj_pub.get_subscription_count()
        if count > self._matched:
            start_ns = self._start(self.get_clock().now().nanoseconds)
            times, pos, rate = self._trajectory
            self._traj_pub.publish(trajectory_msg(stamp_from_ns(max(start_ns, 0)),
                                                  times, pos, rate))
            self.trajectory_sends += 1
            if not self._streams() and self.get_parameter('use_sim_time').value:
                # Nothing left that needs the clock (re-sends reuse start_ns): stop
                # following /clock, whose 200 Hz callbacks would only cost CPU.
                self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self._matched = count

    def _send_payload(self, now_ns, t_s):
        value = self.scenario.payload_setpoint_m(t_s)
        changed = self._last_payload is None or value != self._last_payload
        stale = (self._last_payload_ns is None
                 or now_ns - self._last_payload_ns >= PAYLOAD_REPEAT_S * NS_PER_S)
        if changed or stale:
            self._payload_pub.publish(Float64(data=float(value)))
            self._last_payload = value
            self._last_payload_ns = now_ns

    def _send_cmd_vel(self, t_s):
        last_end = self.scenario.cmd_vel_script[-1].end_s
        if t_s > last_end + self.values['cmd_vel_tail']:
            return
        linear, angular = self.scenario.cmd_vel(t_s)
        twist = Twist()
        twist.linear.x = float(linear)
        twist.angular.z = float(angular)
        if self._stamped:
            msg = TwistStamped()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = 'base_footprint'
            msg.twist = twist
            self._cmd_pub.publish(msg)
        else:
            self._cmd_pub.publish(twist)

    def _send_disturbance(self, t_s):
        dist = self.scenario.disturbance_at(t_s) if t_s >= 0.0 else None
        if dist is None and not self._pushing:
            return
        # One zero-force message releases the push explicitly after its window.
        self._pushing = dist is not None
        msg = WrenchStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        force = float(dist.force_n) if dist is not None else 0.0
        msg.wrench.force.x = force
        if dist is not None and dist.height_m is not None and force != 0.0:
            # sim/disturbance: in base_link the push acts torque.y / force.x above the
            # axle; with no frame it acts at the payload (the scenario's default).
            msg.header.frame_id = 'base_link'
            msg.wrench.torque.y = force * float(dist.height_m)
        self._dist_pub.publish(msg)


def main(args=None):
    """Run the wheel_trajectory node."""
    return run_node(WheelTrajectoryNode, args=args)


if __name__ == '__main__':
    sys.exit(main())
