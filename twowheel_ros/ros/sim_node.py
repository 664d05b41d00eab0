"""
The sim node: the simulated robot on exactly the three hardware nodes' topics.

The core simulator runs inside `twowheel_ros.sim.rig.SimRig` behind the three
device emulators; this node drives them with the REAL driver classes
(`Md25Driver`, `Sca3000Driver`, `StepperLink`) through the same `Md25Io`,
`ImuIo` (with the same `TiltEstimator`) and `ActuatorIo` that md25_driver,
sca3000_imu and linear_actuator use. So it publishes `joint_states`,
`md25/encoder_ticks`, `imu/data_raw`, `imu/data`, `diagnostics`, takes
`wheel_cmd` and `payload/target`, and serves `md25_driver/reset_encoders` and
`linear_actuator/home`, plus:

- `clock` (when `publish_clock`): the simulated time; every message of sample k
  is stamped with the same t_k;
- `sim/ground_truth` (nav_msgs/Odometry): true pose (x, y, yaw) with the true
  pitch in the orientation, forward speed, yaw rate and pitch rate;
- `sim/state` (JointState): true absolute wheel angles, `body_pitch_joint`,
  `payload_joint`, with rates;
- `sim/totals` (Float64MultiArray, names in layout.dim[0].label, same stamp time
  `t_s` as sim/state): the plant's running totals `energy_j` (electrical energy of
  both motors), `lost_steps`, `roller_contact_s`, `on_roller` (0/1) and the applied
  `disturbance_force_n`, for scoring a run from the graph;
- `sim/disturbance` (WrenchStamped) in: force.x (N) pushes the body; with
  frame_id `base_link` at height torque.y / force.x above the axle, otherwise at
  the payload. Each message holds for `disturbance_hold` s of simulated time; a
  zero force ends it.

Modes (doc/architecture.md, "ROS graph rules"): real time (`real_time_factor`
1), faster (`real_time_factor` > 1), both paced by a steady wall timer with the
latest command; and `lockstep`, where the sim advances one control period only
when a wheel_cmd carrying the stamp of the last published sample arrives.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import rclpy.clock
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.commission.calibrated_devices import CalibratedSca3000
from twowheel_ros.commission.calibration import load_calibration
from twowheel_ros.control.loop_params import payload_mass_spec
from twowheel_ros.control.payload_redesign import tilt_filter_for_payload
from twowheel_ros.control.period import CONTROL_PERIOD_S
from twowheel_ros.control.period import CONTROL_RATE_HZ
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.motion_profile import MotionLimits
from twowheel_ros.devices.stepper.motion_profile import StepScale
from twowheel_ros.model import kinematics
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import load_vehicle_params
from twowheel_ros.ros.device_io.actuator_io import ACTUATOR_IO_PARAMS
from twowheel_ros.ros.device_io.actuator_io import ActuatorIo
from twowheel_ros.ros.device_io.imu_io import IMU_IO_PARAMS
from twowheel_ros.ros.device_io.imu_io import ImuIo
from twowheel_ros.ros.device_io.md25_io import check_counts_per_rev
from twowheel_ros.ros.device_io.md25_io import MD25_IO_PARAMS
from twowheel_ros.ros.device_io.md25_io import Md25Io
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.graph_node import GraphNode
from twowheel_ros.ros.infra.graph_node import heard
from twowheel_ros.ros.infra.node_main import run_node
from twowheel_ros.ros.infra.params_decl import declare_params
from twowheel_ros.ros.infra.params_decl import ParamSpec
from twowheel_ros.ros.infra.params_decl import ParamValidator
from twowheel_ros.ros.infra.params_decl import resolve_vehicle_params_file
from twowheel_ros.ros.infra.params_decl import vehicle_params_file_spec
from twowheel_ros.ros.infra.qos import qos_for
from twowheel_ros.sim.rig import SimRig
from twowheel_ros.sim.simulator import SimConfig

# The parameter tables of the three I/O classes, minus what the sim fixes itself.
_IO_PARAMS = tuple(spec for spec in MD25_IO_PARAMS + IMU_IO_PARAMS + ACTUATOR_IO_PARAMS
                   if spec.name not in ('error_limit', 'reconnect_period',
                                        'diagnostics_period', 'invert_left', 'invert_right',
                                        'cycle_deadline'))
_IO_NAMES = {spec.name for spec in _IO_PARAMS}
# error_limit, reconnect_period and diagnostics_period are shared by the three parts.
_SHARED_IO_PARAMS = (
    ParamSpec('error_limit', 5, 'failed device operations in a row before a fault', '',
              1, 1000),
    ParamSpec('reconnect_period', 1.0, 'time between reconnect attempts in a fault',
              's (sim)', 0.05, 60.0),
    ParamSpec('diagnostics_period', 0.5, 'time between diagnostics', 's (sim)', 0.01, 60.0),
)

SIM_PARAMS = (
    vehicle_params_file_spec(),
    ParamSpec('calibration_file', '',
              'calibration.yaml of twowheel_commission: its accelerometer offsets, mounting '
              'pitch and trim correct the simulated reading (the simulated robot is wired '
              'as built, so its wheel and axis maps do not apply); empty = none',
              read_only=True),
    ParamSpec('control_period', CONTROL_PERIOD_S, 'simulated time per sample (the control period)',
              's', 0.001, 0.1, read_only=True),
    ParamSpec('rate', CONTROL_RATE_HZ, 'publish rate of sim/state and sim/ground_truth (sim time)',
              'Hz', 1.0, 1000.0, read_only=True),
    ParamSpec('actuator_rate', 50.0, 'stepper status poll and payload_joint rate (sim time)',
              'Hz', 1.0, 1000.0, read_only=True),
    ParamSpec('lockstep', False, 'advance only on the wheel_cmd answering the last sample',
              read_only=True),
    ParamSpec('lockstep_timeout', 0.5,
              'wall time without the matching wheel_cmd before the sample is re-published',
              's', 0.01, 60.0),
    ParamSpec('real_time_factor', 1.0, 'simulated seconds per wall second (lockstep off)',
              '', 0.01, 1000.0),
    ParamSpec('publish_clock', True, 'publish clock (the sim owns time)', read_only=True),
    ParamSpec('seed', 0, 'random seed of the sensor noise', '', 0, 2 ** 31 - 1,
              read_only=True),
    ParamSpec('initial_pitch', 0.0, 'body pitch at start', 'rad', -1.5, 1.5, read_only=True),
    ParamSpec('initial_payload', 0.0, 'payload stroke Q at start', 'm', 0.0, 0.048,
              read_only=True),
    ParamSpec('ideal_sensors', False, 'no sensor or MD25 output-stage realism at all',
              read_only=True),
    ParamSpec('accel_noise', True, 'accelerometer noise on', read_only=True),
    ParamSpec('encoder_quantise', True, 'encoder counts quantised', read_only=True),
    ParamSpec('md25_ramp', True, 'MD25 acceleration ramp on', read_only=True),
    ParamSpec('motor_coulomb', True, 'motor Coulomb friction on', read_only=True),
    ParamSpec('roller_contact', True, 'auxiliary roller contact on', read_only=True),
    ParamSpec('disturbance_hold', 0.1, 'how long one sim/disturbance message acts',
              's (sim)', 0.0, 60.0),
    ParamSpec('fault_md25_stuck', False, 'hold the emulated I2C bus stuck'),
    ParamSpec('fault_imu_miso_stuck', False, 'hold the emulated SCA3000 MISO line high'),
    ParamSpec('fault_stepper_stall', False, 'stall the emulated stepper (rising edge)'),
    ParamSpec('actuator_home_on_start', False,
              'home the actuator at start (the simulated board starts homed)',
              read_only=True),
) + _SHARED_IO_PARAMS + tuple(spec for spec in _IO_PARAMS if spec.name != 'home_on_start')


# The joints of sim/state, in the order of the simulator's q[:4].
_SIM_STATE_JOINTS = (conversions.LEFT_WHEEL_JOINT, conversions.RIGHT_WHEEL_JOINT,
                     conversions.BODY_PITCH_JOINT, conversions.PAYLOAD_JOINT)


class _Unclosable:
    """A bus or port that a driver may close without closing the rig's end."""

    def __init__(self, inner):
        self._inner = inner

    def close(self):
        """Leave the rig's end open: the next connect() uses it again."""

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def __setattr__(self, name, value):
        if name == '_inner':
            object.__setattr__(self, name, value)
        else:
            setattr(self._inner, name, value)


class SimNode(GraphNode):
    """The sim node (module docstring)."""

    def __init__(self, **node_kwargs):
        """Declare parameters, build the rig and the three I/O parts, start pacing."""
        super().__init__('sim', **node_kwargs)
        values = declare_params(self, SIM_PARAMS)
        self.values = values
        params = load_vehicle_params(resolve_vehicle_params_file(values['vehicle_params_file']))
        self.params = params
        self.period_s = values['control_period']
        scale = StepScale.from_params(params)
        self.rig = SimRig(params, SimConfig(
            seed=values['seed'], ideal=values['ideal_sensors'],
            md25_ramp=values['md25_ramp'], encoder_quantise=values['encoder_quantise'],
            accel_noise=values['accel_noise'],
            plant=PlantConfig(
                motor_coulomb=values['motor_coulomb'], roller_contact=values['roller_contact'],
                initial_theta_rad=values['initial_pitch'],
                initial_payload_steps=scale.to_steps(values['initial_payload'], clamp=True))))
        shared = {spec.name: values[spec.name] for spec in _SHARED_IO_PARAMS}

        def settings(specs, **extra):
            out = {spec.name: values.get(spec.name) for spec in specs}
            out.update(shared)
            out.update(extra)
            return out

        counts_per_rev = check_counts_per_rev(values['counts_per_rev'], params)
        self.md25 = Md25Io(self, self._connect_md25,
                           settings(MD25_IO_PARAMS, counts_per_rev=counts_per_rev),
                           'MD25 (sim rig emulator)', self.sim_time_s,
                           on_command=self._on_command)
        # The filter of the robot's sca3000_imu, built for the payload it is told
        # (payload_mass_kg; the simulated payload is the vehicle file's).
        payload_spec = payload_mass_spec(params)
        values.update(declare_params(self, (payload_spec,)))
        self.imu = ImuIo(self, self._connect_imu,
                         tilt_filter_for_payload(params, values['payload_mass_kg'],
                                                 self.period_s),
                         settings(IMU_IO_PARAMS), f'SCA3000-{params.imu_variant} (sim rig)')
        limits = MotionLimits.from_params(params, values['move_accel'])
        self._limits = limits
        self.actuator = ActuatorIo(
            self, self._connect_stepper, limits, scale,
            settings(ACTUATOR_IO_PARAMS, home_on_start=values['actuator_home_on_start']),
            'stepper (sim rig emulator)')
        self._validator = ParamValidator(self, SIM_PARAMS + (payload_spec,), self._set_param)
        self._clock_pub = self.create_publisher(Clock, 'clock', qos_for('clock'))
        self._truth_pub = self.create_publisher(Odometry, 'sim/ground_truth',
                                                qos_for('sim/ground_truth'))
        self._state_pub = self.create_publisher(JointState, 'sim/state', qos_for('sim/state'))
        self._totals_pub = self.create_publisher(Float64MultiArray, 'sim/totals',
                                                 qos_for('sim/totals'))
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics',
                                               qos_for('diagnostics'))
        self._next_diag_s = 0.0
        self.create_subscription(WrenchStamped, 'sim/disturbance', self._on_disturbance,
                                 qos_for('sim/disturbance'))
        self._disturbance = None
        self.refused_disturbances = 0
        self._disturbance_until_s = 0.0
        self.steps = 0
        self.unmatched_commands = 0
        self.republished_samples = 0
        self._truth_every = max(1, round(1.0 / (values['rate'] * self.period_s)))
        self._actuator_every = max(1, round(1.0 / (values['actuator_rate'] * self.period_s)))
        self._sample_ns = None
        self._sample_had_wheels = False
        self._stall_was = False
        t0 = self.sim_time_s()
        self.md25.start(t0)
        self.imu.start(t0)
        self.actuator.start(t0)
        self._apply_faults()
        self._wall_start_s = time.monotonic()
        self._sim_start_s = t0
        self._publish_sample()
        steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
        self._last_progress_wall_s = time.monotonic()
        if values['lockstep']:
            self._timer = self.create_timer(values['lockstep_timeout'], self._lockstep_watchdog,
                                            clock=steady)
        else:
            self._timer = self.create_timer(self.period_s / values['real_time_factor'],
                                            self._realtime_tick, clock=steady)
        mode = 'lockstep' if values['lockstep'] else f'x{values["real_time_factor"]:g}'
        self.get_logger().info(
            f'sim: {mode}, control period {self.period_s * 1e3:.1f} ms, seed {values["seed"]}, '
            f'clock {"on" if values["publish_clock"] else "off"}')

    # -- device connections over the rig's emulated buses -------------------------------

    def _connect_md25(self):
        driver = Md25Driver(Md25I2c(_Unclosable(self.rig.md25_bus), name='sim rig'),
                            retries=self.values['bus_retries'], clock=self.sim_time_s)
        driver.initialise(accel=self.values['accel'])
        return driver

    def _connect_imu(self, startup_delay_s=None):
        values = self.values
        driver = Sca3000Driver(_Unclosable(self.rig.sca3000_spi), variant=self.params.imu_variant,
                               burst_read=values['burst_read'],
                               check_revid=values['revision_check'],
                               unlock_check=values['unlock_check'],
                               startup_delay_s=values['startup_delay'],
                               at_rest_tolerance_g=values['at_rest_tolerance'],
                               stuck_limit=values['stuck_limit'] or None)
        driver.initialise(startup_delay_s=startup_delay_s,
                          check_at_rest=self.imu.reconnects == 0 and not self.imu.faulted)
        if values['calibration_file']:
            calibration = load_calibration(values['calibration_file'])
            return CalibratedSca3000(driver, calibration.replace(axis_map=('x', 'y', 'z')))
        return driver

    def _connect_stepper(self):
        link = StepperLink(_Unclosable(self.rig.stepper_port))
        link.handshake()
        limits = self._limits
        link.configure(limits.max_steps, limits.max_rate_steps_s, limits.max_accel_steps_s2,
                       self.values['watchdog_timeout'])
        return link

    # -- time --------------------------------------------------------------------------

    def sim_time_s(self):
        """Return the simulated time, s."""
        return self.rig.t_s

    def _sim_time_ns(self):
        return round(self.rig.t_s * 1e9)

    # -- one sample, one step ----------------------------------------------------------

    def _publish_sample(self):
        """Read every device at t_k, publish all of sample k with the stamp t_k."""
        t_ns = self._sim_time_ns()
        t_s = t_ns * 1e-9
        stamp = conversions.stamp_from_ns(t_ns)
        if self.values['publish_clock'] and heard(self._clock_pub):
            self._clock_pub.publish(conversions.clock_msg(t_ns))
        if self.steps % self._actuator_every == 0:
            self.actuator.cycle(stamp, t_s)
        self._sample_had_wheels = self.md25.read(t_s)
        status = self.actuator.status
        payload_q = None if status is None else self.actuator.scale.to_m(status.position_steps)
        # A failed read this sample is a dropped sample, as it is for the controller
        # (which gets no wheels joint_states then), not the previous angles again.
        wheels = self.md25.angles_rad if self._sample_had_wheels else None
        self.imu.sample(stamp, t_s, wheels, self.md25.applied_volts, payload_q)
        # joint_states right after imu/data, not before the estimate: the controller
        # needs both, and two messages that arrive together cost it one wake-up.
        if self._sample_had_wheels:
            self.md25.publish_last(stamp)
        self.md25.maybe_publish_diagnostics(stamp, t_s)
        self.imu.maybe_publish_diagnostics(stamp, t_s)
        if t_s >= self._next_diag_s:
            self._next_diag_s = t_s + self.values['diagnostics_period']
            if heard(self._diag_pub):
                self._diag_pub.publish(conversions.diagnostic_array(stamp, [self.status(t_s)]))
        if self.steps % self._truth_every == 0:
            self._publish_truth(stamp)
        self._sample_ns = t_ns

    def _step(self):
        """Apply the command for [t_k, t_k+1] and advance the rig one control period."""
        t_s = self.sim_time_s()
        self.md25.write_command(t_s)
        self._apply_disturbance(t_s)
        self.rig.advance(self.period_s)
        self.steps += 1

    def _step_and_publish(self):
        self._step()
        self._publish_sample()
        self._last_progress_wall_s = time.monotonic()

    def step_sample(self):
        """
        Advance one control period and publish its sample (for a harness owning the clock).

        Return (stamp of the sample in ns, whether it held the wheels joint_states).
        """
        self._step_and_publish()
        return self._sample_ns, self._sample_had_wheels

    def _on_command(self, msg):
        if not self.values['lockstep']:
            return
        if self.md25.last_cmd_sample_ns != self._sample_ns:
            self.unmatched_commands += 1
            return
        # The payload/target of the same sample was published first: use it in this step.
        self.actuator.take_pending_targets()
        self._step_and_publish()

    def _lockstep_watchdog(self):
        if time.monotonic() - self._last_progress_wall_s < self.values['lockstep_timeout']:
            return
        # No answer to sample k (lost, or the controller is not up yet): offer it again.
        self.republished_samples += 1
        self._republish()
        self._last_progress_wall_s = time.monotonic()

    def _republish(self):
        t_ns = self._sample_ns
        stamp = conversions.stamp_from_ns(t_ns)
        if self.values['publish_clock'] and heard(self._clock_pub):
            self._clock_pub.publish(conversions.clock_msg(t_ns))
        if self._sample_had_wheels:
            # Only what sample k really held: a failed MD25 read stays missing.
            self.md25.publish_last(stamp)
        self.imu.publish_last(stamp)
        # The truth of sample k too: a recorder that joined late still gets all of it.
        self._publish_truth(stamp)
        self.get_logger().warning(
            f'lockstep: no wheel_cmd for sample t={t_ns * 1e-9:.3f} s within '
            f'{self.values["lockstep_timeout"]:.2f} s; re-published it',
            throttle_duration_sec=5.0)

    def _realtime_tick(self):
        target_s = self._sim_start_s + (
            time.monotonic() - self._wall_start_s) * self.values['real_time_factor']
        # Catch up after a late tick, but never more than a few periods at once.
        for _ in range(10):
            if self.sim_time_s() + 0.5 * self.period_s > target_s:
                break
            self._step_and_publish()

    def status(self, t_s):
        """Return the sim's own DiagnosticStatus (mode, progress, lockstep counters)."""
        wall_s = time.monotonic() - self._wall_start_s
        lockstep = self.values['lockstep']
        mode = 'lockstep' if lockstep else f'real time x{self.values["real_time_factor"]:g}'
        level = conversions.DIAG_OK
        message = f'{mode}, t = {t_s:.3f} s'
        if lockstep and self.steps == 0 and self.republished_samples:
            level = conversions.DIAG_WARN
            message = f'{message}, waiting for the first wheel_cmd'
        faults = [name for name in ('fault_md25_stuck', 'fault_imu_miso_stuck',
                                    'fault_stepper_stall') if self.values[name]]
        if faults:
            level = conversions.DIAG_WARN
            message = f'{message}, injected faults: {", ".join(faults)}'
        values = {
            'mode': mode,
            'sim_time_s': t_s,
            'steps': self.steps,
            'achieved_real_time_factor': (t_s - self._sim_start_s) / wall_s if wall_s else '',
            'unmatched_commands': self.unmatched_commands,
            'republished_samples': self.republished_samples,
            'disturbance_n': '' if self._disturbance is None else self._disturbance[0],
            'refused_disturbances': self.refused_disturbances,
            'seed': self.values['seed'],
        }
        return conversions.diagnostic_status('sim: simulator', 'twowheel_ros sim rig', level,
                                             message, values)

    # -- truth, disturbance, faults ----------------------------------------------------

    def _publish_truth(self, stamp):
        truth_heard = heard(self._truth_pub)
        state_heard = heard(self._state_pub)
        totals_heard = heard(self._totals_pub)
        if not (truth_heard or state_heard or totals_heard):
            return
        truth = self.rig.simulator.true_state()
        q, qd = truth.q, truth.qd
        if truth_heard:
            p = self.params
            x_m, y_m, yaw = truth.pose
            v = kinematics.forward(qd[0], qd[1], p)
            yaw_rate = kinematics.yaw(qd[0], qd[1], p)
            self._truth_pub.publish(conversions.odometry_msg(
                stamp, x_m, y_m, yaw, pitch_rad=q[2], v_m_s=v, yaw_rate_rad_s=yaw_rate,
                pitch_rate_rad_s=qd[2]))
        if state_heard:
            self._state_pub.publish(conversions.joint_state_msg(
                stamp, _SIM_STATE_JOINTS, q[:4], qd[:4]))
        if not totals_heard:
            return
        force = 0.0 if self._disturbance is None else self._disturbance[0]
        self._totals_pub.publish(conversions.labelled_array_msg((
            ('t_s', truth.t_s), ('energy_j', truth.electrical_energy_j),
            ('lost_steps', truth.lost_steps), ('roller_contact_s', truth.roller_contact_s),
            ('on_roller', 1.0 if truth.on_roller else 0.0), ('disturbance_force_n', force))))

    def _on_disturbance(self, msg):
        force = float(msg.wrench.force.x)
        if not math.isfinite(force):
            self.refused_disturbances += 1
            self.get_logger().warning('sim/disturbance ignored: force.x is not finite')
            return
        if msg.header.frame_id == conversions.BASE_FRAME and force != 0.0:
            height = float(msg.wrench.torque.y) / force
        else:
            height = None
        if not (height is None or math.isfinite(height)):
            self.refused_disturbances += 1
            self.get_logger().warning('sim/disturbance ignored: height is not finite')
            return
        if force == 0.0:
            self._disturbance = None
        else:
            self._disturbance = (force, height)
            self._disturbance_until_s = self.sim_time_s() + self.values['disturbance_hold']

    def _apply_disturbance(self, t_s):
        sim = self.rig.simulator
        if self._disturbance is None or t_s >= self._disturbance_until_s:
            self._disturbance = None
            sim.set_disturbance(0.0, 0.0)
            return
        force, height = self._disturbance
        if height is None:
            q_m = sim.true_state().q[3]
            height = self.params.body_parts(q_m)[4][1]
        sim.set_disturbance(force, height)

    def _apply_faults(self):
        rig = self.rig
        rig.md25.set_stuck(self.values['fault_md25_stuck'])
        rig.sca3000.set_miso(0xFF if self.values['fault_imu_miso_stuck'] else None)
        stall = self.values['fault_stepper_stall']
        if stall and not self._stall_was:
            rig.stepper.inject_stall()
        self._stall_was = stall

    def _set_param(self, name, value):
        self.values[name] = value
        if name == 'payload_mass_kg':
            self.imu.set_setting(name, value)
        if name in _IO_NAMES or name in {spec.name for spec in _SHARED_IO_PARAMS}:
            for io in (self.md25, self.imu, self.actuator):
                io.set_setting(name, value)
        if name.startswith('fault_'):
            self._apply_faults()
        if name == 'lockstep_timeout' and self.values['lockstep']:
            self._timer.timer_period_ns = round(value * 1e9)
        if name == 'real_time_factor' and not self.values['lockstep']:
            # Re-anchor the pacing so that the new factor counts from now, no jump.
            self._wall_start_s = time.monotonic()
            self._sim_start_s = self.sim_time_s()
            self._timer.timer_period_ns = round(self.period_s / value * 1e9)

    def on_shutdown(self):
        """Set the simulated motors to 0 V, like the real driver (run_node calls this)."""
        self.md25.shutdown()
        self.actuator.shutdown()
        self.imu.close()
        self.rig.close()


def main(args=None):
    """Run the sim node."""
    return run_node(SimNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
