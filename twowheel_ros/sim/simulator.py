"""
The simulator: the plant plus its sensors and the MD25 output stage, seeded.

One `Simulator.step()` is one physics step (1 ms by default): the MD25 stages ramp
toward their speed bytes (when driven by speeds), the plant advances with the
resulting volts (and integrates the odometry pose from the true wheel angles), and
the accelerometer's low-pass sees the specific force at its height. Sensor outputs
are read on demand (`encoder_counts()`, `accel_counts()`); every random draw comes from one numpy
Generator seeded from `SimConfig.seed`, so the same seed and the same sequence of
calls give the same run bit for bit.
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.devices.md25.output import ACCEL_MAX
from twowheel_ros.devices.md25.output import Md25OutputStage
from twowheel_ros.devices.md25.output import RAMP_TICK_S
from twowheel_ros.model.plant import Plant
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.sim.sensor_models import AccelerometerModel
from twowheel_ros.sim.sensor_models import EncoderModel
from twowheel_ros.sim.sensor_models import mounted_specific_force


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """
    Settings of one simulated robot; None means "from the vehicle parameters".

    `ideal` switches off every sensor and output-stage realism at once (MD25 ramp and
    byte quantisation, encoder quantisation, accelerometer low-pass, noise,
    quantisation and saturation); the plant's own physics switches are in `plant`.
    """

    seed: int = 0
    ideal: bool = False
    plant: PlantConfig = dataclasses.field(default_factory=PlantConfig)
    md25_ramp: bool = True
    md25_quantise: bool = True
    md25_accel: int = ACCEL_MAX
    battery_v: float = None
    encoder_counts_per_rev: int = None
    encoder_quantise: bool = True
    imu_variant: str = None
    imu_height_m: float = None
    accel_noise_counts: float = None
    accel_lowpass: bool = True
    accel_noise: bool = True
    accel_quantise: bool = True
    accel_saturate: bool = True

    def __post_init__(self):
        """Check the settings that are not checked where they are used."""
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f'SimConfig.seed must be a non-negative integer, got {self.seed!r}')
        if self.battery_v is not None and not (math.isfinite(self.battery_v)
                                               and self.battery_v > 0.0):
            raise ValueError(f'SimConfig.battery_v must be positive, got {self.battery_v}')
        if self.imu_height_m is not None and not math.isfinite(self.imu_height_m):
            raise ValueError(f'SimConfig.imu_height_m must be finite, got {self.imu_height_m}')


@dataclasses.dataclass(frozen=True)
class TrueState:
    """The simulator's ground truth at one instant (SI units, q as in dynamics)."""

    t_s: float
    q: tuple
    qd: tuple
    qdd: tuple
    relative_wheel_rad: tuple
    volts: tuple
    motor_currents_a: tuple
    electrical_energy_j: float
    payload_steps: int
    payload_step_command: int
    lost_steps: int
    actuator_thrust_n: float
    on_roller: bool
    roller_contact_s: float
    pose: tuple


class Simulator:
    """The plant with encoders, accelerometer, MD25 output stages and odometry."""

    def __init__(self, params, config=None):
        """Build the simulated robot for vehicle `params`."""
        cfg = config if config is not None else SimConfig()
        self.params = params
        self.config = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.plant = Plant(params, cfg.plant)
        self.dt_s = cfg.plant.dt_s
        ideal = cfg.ideal
        self.battery_v = (params.motor_battery_voltage if cfg.battery_v is None
                          else float(cfg.battery_v))
        self._stages = (
            Md25OutputStage(cfg.md25_accel, ramp=cfg.md25_ramp and not ideal,
                            quantise=cfg.md25_quantise and not ideal),
            Md25OutputStage(cfg.md25_accel, ramp=cfg.md25_ramp and not ideal,
                            quantise=cfg.md25_quantise and not ideal),
        )
        counts_per_rev = (params.wheel_encoder_counts_per_rev
                          if cfg.encoder_counts_per_rev is None else cfg.encoder_counts_per_rev)
        self.encoder = EncoderModel(counts_per_rev,
                                    quantise=cfg.encoder_quantise and not ideal)
        variant = params.imu_variant if cfg.imu_variant is None else cfg.imu_variant
        noise = params.imu_noise_counts if cfg.accel_noise_counts is None \
            else cfg.accel_noise_counts
        self.imu_height_m = params.imu_height if cfg.imu_height_m is None \
            else float(cfg.imu_height_m)
        self.accelerometer = AccelerometerModel(
            variant, noise, self.rng, ideal=ideal, lowpass=cfg.accel_lowpass,
            noise=cfg.accel_noise, quantise=cfg.accel_quantise, saturate=cfg.accel_saturate,
            gravity=params.gravity)
        self.plant.sensor_height_m = self.imu_height_m
        # The accelerometer's mounting on the body (vehicle file), None when ideal.
        mount = (params.imu_mounting_pitch,
                 (params.imu_offset_x, params.imu_offset_y, params.imu_offset_z),
                 (params.imu_scale_x, params.imu_scale_y, params.imu_scale_z))
        self._mount = None if mount == (0.0, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)) else mount
        self.accelerometer.reset(self._sensor_force(self.plant.specific_force_body(
            self.imu_height_m)))
        self._speed_mode = False
        self._volts = (0.0, 0.0)
        # Time since the MD25 stages last advanced: they only change on their 25 ms
        # ticks, so they are advanced (by the whole interval) when a tick is due.
        self._md25_phase_s = 0.0

    # ------------------------------------------------------------------ inputs
    def set_motor_volts(self, volts_l, volts_r):
        """Drive the motors with voltages directly (the ideal path), clamped to the battery."""
        vb = self.battery_v
        vl = float(volts_l)
        vr = float(volts_r)
        if not (math.isfinite(vl) and math.isfinite(vr)):
            raise ValueError(f'motor volts must be finite, got {volts_l}, {volts_r}')
        self._speed_mode = False
        self._volts = (min(max(vl, -vb), vb), min(max(vr, -vb), vb))

    def set_motor_speeds(self, speed_l, speed_r):
        """Command the MD25 speed bytes (mode 1, -128..127); the output ramps toward them."""
        left, right = self._stages
        left.set_target(speed_l)
        right.set_target(speed_r)
        if not self._speed_mode:
            self._md25_phase_s = 0.0
            self._speed_mode = True
            self._volts = (left.volts(self.battery_v), right.volts(self.battery_v))
        if not (left.ramp and right.ramp):
            # Without the ramp the output follows at once; with it, nothing changes
            # before the next tick.
            self._volts = (left.volts(self.battery_v), right.volts(self.battery_v))

    def set_battery_v(self, volts):
        """Set the battery voltage (V) the output stage scales its bytes by."""
        volts = float(volts)
        if not (math.isfinite(volts) and volts > 0.0):
            raise ValueError(f'battery voltage must be positive, got {volts}')
        self.battery_v = volts
        if self._speed_mode:
            left, right = self._stages
            self._volts = (left.volts(volts), right.volts(volts))

    def set_md25_accel(self, accel):
        """Set the MD25 acceleration register (1..10) of both channels."""
        for stage in self._stages:
            stage.set_accel(accel)

    def set_state(self, q, qd):
        """Put the plant in state q, qd (see Plant.set_state); the accelerometer settles."""
        self.plant.set_state(q, qd)
        self.accelerometer.reset(self._sensor_force(
            self.plant.specific_force_body(self.imu_height_m)))

    def hold_body(self, theta_rad, wheels_blocked=False):
        """Hold the body at tilt theta_rad, wheels lifted (Plant.hold_body); it settles."""
        self.plant.hold_body(theta_rad, wheels_blocked)
        self.accelerometer.reset(self._sensor_force(self.plant.sensor_force))

    def _sensor_force(self, f_xyz):
        if self._mount is None:
            return f_xyz
        return mounted_specific_force(f_xyz, *self._mount)

    def set_payload_step_command(self, steps):
        """Command the stepper's step position (see Plant.set_payload_step_command)."""
        self.plant.set_payload_step_command(steps)

    def set_disturbance(self, force_n, height_m):
        """Push the body horizontally with force_n (N) at height_m (m) until changed."""
        self.plant.set_disturbance(force_n, height_m)

    # --------------------------------------------------------------- stepping
    def step(self):
        """Advance one physics step."""
        dt = self.dt_s
        if self._speed_mode:
            phase = self._md25_phase_s + dt
            if phase >= RAMP_TICK_S - 1e-9:
                left, right = self._stages
                left.advance(phase)
                right.advance(phase)
                phase = 0.0
                vb = self.battery_v
                self._volts = (left.volts(vb), right.volts(vb))
            self._md25_phase_s = phase
        plant = self.plant
        volts = self._volts
        plant.step(volts[0], volts[1])
        force = plant.sensor_force
        if self._mount is not None:
            force = mounted_specific_force(force, *self._mount)
        self.accelerometer.lowpass_step(force, dt)

    def advance(self, duration_s):
        """Advance by duration_s, a whole number of physics steps."""
        n = round(duration_s / self.dt_s)
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
            raise ValueError(f'advance({duration_s}) is not a whole number of '
                             f'{self.dt_s} s steps')
        step = self.step
        for _ in range(n):
            step()

    # ---------------------------------------------------------------- outputs
    @property
    def t_s(self):
        """Return the simulated time, s."""
        return self.plant.t_s

    @property
    def applied_volts(self):
        """Return the motor voltages (V) applied over the last step."""
        return self._volts

    @property
    def md25_outputs(self):
        """Return the two MD25 stages' present outputs in speed units."""
        return (self._stages[0].output, self._stages[1].output)

    def encoder_counts(self):
        """Return the encoder counts (left, right) of the relative wheel angles."""
        al, ar = self.plant.relative_wheel_angles()
        return (self.encoder.counts(al), self.encoder.counts(ar))

    def accel_counts(self):
        """Sample the accelerometer: (cx, cy, cz) codes of the variant."""
        return self.accelerometer.sample()

    def odometry(self):
        """Return the pose (X_m, Y_m, phi_rad) from the true absolute wheel angles."""
        return self.plant.pose

    def true_state(self):
        """Return the ground truth as a `TrueState`."""
        p = self.plant
        return TrueState(
            t_s=p.t_s, q=p.q, qd=p.qd, qdd=p.qdd,
            relative_wheel_rad=p.relative_wheel_angles(), volts=self._volts,
            motor_currents_a=p.motor_currents_a, electrical_energy_j=p.electrical_energy_j,
            payload_steps=p.payload_steps, payload_step_command=p.payload_step_command,
            lost_steps=p.lost_steps, actuator_thrust_n=p.actuator_thrust_n,
            on_roller=p.on_roller, roller_contact_s=p.roller_contact_s,
            pose=self.plant.pose)
