"""
Balancing the robot through its drivers with a calibration applied (no ROS).

`CalibratedIo` is the sensor and actuator path of the headless runner
(`scenarios.runner`: read, command, set_disturbance, advance, true_state) on a
commissioning `Robot`: encoder counts and motor volts through the calibration's
channel map and inversions, the accelerometer through its axis map, offsets,
mounting pitch and trim. `balance_for` holds the robot upright for a while with a
`BalanceLoop` and returns what its estimator saw.
"""


from twowheel_ros.control.control_loop import BalanceLoop
from twowheel_ros.control.control_loop import CONTROL_PERIOD_S
from twowheel_ros.control.control_loop import Measurement
from twowheel_ros.control.estimator import naive_tilt
from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.sca3000.driver import parse_axis_map
from twowheel_ros.devices.stepper.motion_profile import DEFAULT_MAX_ACCEL_STEPS_S2
from twowheel_ros.devices.stepper.motion_profile import MotionLimits


class CalibratedIo:
    """The runner's sensor path on a Robot, corrected by a Calibration."""

    def __init__(self, robot, calibration, vehicle, trim=True):
        """Bring up the drivers if needed; `trim` applies the calibration's tilt trim."""
        self.robot = robot
        self.calibration = calibration
        self.vehicle = vehicle
        self.trim = trim
        if robot.md25.mode is None:
            robot.md25.initialise(accel=ACCEL_MAX)
        if not robot.imu.initialised:
            robot.imu.initialise()
        robot.imu.axis_map = parse_axis_map(calibration.axis_map)
        self.limits = MotionLimits.from_params(vehicle, DEFAULT_MAX_ACCEL_STEPS_S2)
        link = robot.stepper
        if getattr(link, 'protocol_version', None) is None:
            link.handshake()
        link.configure(self.limits.max_steps, self.limits.max_rate_steps_s,
                       self.limits.max_accel_steps_s2)
        self._count_rad = vehicle.encoder_count_rad
        self._sent_steps = None

    def read(self, t_s):
        """Return the Measurement of t_k through the drivers and the calibration."""
        md25 = self.robot.md25
        left, right = self.calibration.wheel_counts(*md25.read_counters())
        accel = self.calibration.correct_accel(self.robot.imu.read_accel_body_mps2(),
                                               trim=self.trim)
        status = self.robot.stepper.status()
        return Measurement(
            wheel_rel_rad=(left * self._count_rad, right * self._count_rad),
            accel_mps2=tuple(accel),
            payload_q_m=status.position_steps * self.vehicle.step_length_m,
            battery_v=md25.battery_v)

    def command(self, volts_l, volts_r, payload_target_m):
        """Write the wheel volts to their channels; move the stepper when its target moves."""
        self.robot.md25.set_voltages(*self.calibration.channel_volts(volts_l, volts_r))
        steps = int(round(payload_target_m / self.vehicle.step_length_m))
        steps = min(max(steps, 0), self.limits.max_steps)
        if steps != self._sent_steps:
            self.robot.stepper.move_to(steps, self.limits.max_rate_steps_s,
                                       self.limits.max_accel_steps_s2)
            self._sent_steps = steps

    def set_disturbance(self, force_n, height_m):
        """Push the simulated body (a real robot is not pushed by software)."""
        if self.robot.rig is not None:
            self.robot.rig.simulator.set_disturbance(force_n, height_m)

    def advance(self, duration_s):
        """Let one control period pass."""
        self.robot.advance(duration_s)

    def true_state(self):
        """Return the simulator's ground truth (simulated robot only)."""
        if self.robot.rig is None:
            raise RuntimeError('a real robot has no ground truth')
        return self.robot.rig.true_state()


def balance_for(robot, calibration, vehicle, duration_s, trim=True):
    """
    Balance in place for duration_s; return (times_s, accelerometer tilts_rad, tripped).

    The tilts are atan2(-f_x, f_z) of the corrected accelerometer, not the estimator's:
    averaged over a run in place (where the mean acceleration is nil) they give the
    true mean tilt, whereas the estimator's model does not know why the body balances
    off upright. The loop starts enabled with no wheel trajectory (hold position); the
    motors are stopped at the end and on any error. `tripped` is None or the reason.
    """
    io = CalibratedIo(robot, calibration, vehicle, trim=trim)
    loop = BalanceLoop(vehicle, {'controller': 'lqr'}, period_s=CONTROL_PERIOD_S)
    loop.enable(True)
    times = []
    tilts = []
    count = int(round(duration_s / CONTROL_PERIOD_S))
    try:
        for k in range(count):
            t = k * CONTROL_PERIOD_S
            meas = io.read(t)
            out = loop.step(t, meas)
            if loop.supervisor.tripped:
                return times, tilts, loop.supervisor.reason
            times.append(t)
            tilts.append(naive_tilt(meas.accel_mps2[0], meas.accel_mps2[2]))
            io.command(out.volts_l, out.volts_r, out.payload_target_m)
            io.advance(CONTROL_PERIOD_S)
    finally:
        robot.stop_motors()
    return times, tilts, None
