"""
The vehicle plant: doc/model.md's rigid-body dynamics with motors, friction and contacts.

One `Plant.step(volts_l, volts_r)` advances the fixed physics step (1 ms by default).
The payload stroke Q is driven kinematically by the stepper (it follows the
commanded step position at up to the maximum step rate), so the integrated degrees
of freedom are dL, dR and theta; the thrust F_a the Q equation needs is computed every
step and, above the actuator's thrust limit, the steps issued are lost.

Integrator: linearly implicit Euler on the velocities, q_new = q + dt qd_new. The
stiff linear parts (back-EMF and viscous damping of the motors, the yaw scrub's slope,
the roller's stiffness and damping) are taken at the end of the step, so the fast
electrical/wheel mode and the stiff roller contact stay stable at 1 kHz. The motors'
Coulomb friction is solved exactly as a two-contact complementarity problem at the
end-of-step velocities: a shaft whose breakaway torque is not reached sticks (its
relative rate is exactly zero), it does not creep as a tanh law would. The yaw
scrub's Coulomb part is regularised below `yaw_creep_rad_s` (a steep implicit
viscous slope), which holds the yaw to a creep of that size.

The hot path is scalar Python on floats: small numpy calls cost microseconds each.
"""

import dataclasses
import math
from math import cos
from math import sin

from twowheel_ros.model import dynamics
from twowheel_ros.model import kinematics
from twowheel_ros.model.dynamics_generated import mass_and_bias
from twowheel_ros.model.forces import stand_up_angle_rad

# Physics step of the whole package (doc/architecture.md).
PHYSICS_DT_S = 1e-3


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    """
    Switches and numerical settings of the plant.

    Every realism can be switched off for an ideal plant. The roller contact
    stiffness (N m/rad on theta past the stand-up angle) gives about 1 mrad of
    penetration under the body's weight; the damping is about half critical.
    """

    dt_s: float = PHYSICS_DT_S
    motor_coulomb: bool = True
    yaw_scrub: bool = True
    yaw_creep_rad_s: float = 1e-3
    roller_contact: bool = True
    roller_stiffness_nm_per_rad: float = 1000.0
    roller_damping_nm_s_per_rad: float = 8.0
    stepper_stall: bool = True
    initial_theta_rad: float = 0.0
    initial_payload_steps: int = 0

    def __post_init__(self):
        """Check the numerical settings."""
        if not (math.isfinite(self.dt_s) and 0.0 < self.dt_s <= 0.01):
            raise ValueError(f'PlantConfig.dt_s must be in (0, 0.01] s, got {self.dt_s}')
        for name in ('yaw_creep_rad_s', 'roller_stiffness_nm_per_rad'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'PlantConfig.{name} must be positive, got {value}')
        if not (math.isfinite(self.roller_damping_nm_s_per_rad)
                and self.roller_damping_nm_s_per_rad >= 0.0):
            raise ValueError('PlantConfig.roller_damping_nm_s_per_rad must not be negative, '
                             f'got {self.roller_damping_nm_s_per_rad}')
        if not math.isfinite(self.initial_theta_rad):
            raise ValueError('PlantConfig.initial_theta_rad must be finite')
        if int(self.initial_payload_steps) != self.initial_payload_steps:
            raise ValueError('PlantConfig.initial_payload_steps must be an integer, '
                             f'got {self.initial_payload_steps}')


def _solve_coulomb_pair(vl, vr, wll, wlr, wrr, mu):
    """
    Return the friction torques (lam_l, lam_r) of two coupled Coulomb contacts.

    End-of-step relative rates are v = v_free + W lam with W symmetric positive
    definite; each contact either sticks (v = 0, |lam| <= mu) or slips
    (lam = -mu sign(v)). The problem has one solution; the patterns are tried in the
    order in which they usually hold (both slipping first).
    """
    # Both slip, in the direction they would move without friction.
    sl = 1.0 if vl > 0.0 else -1.0
    sr = 1.0 if vr > 0.0 else -1.0
    ll = -mu * sl
    lr = -mu * sr
    if (vl + wll * ll + wlr * lr) * sl > 0.0 and (vr + wlr * ll + wrr * lr) * sr > 0.0:
        return ll, lr
    # Both stick.
    det = wll * wrr - wlr * wlr
    ll = (-vl * wrr + vr * wlr) / det
    lr = (-vr * wll + vl * wlr) / det
    if abs(ll) <= mu and abs(lr) <= mu:
        return ll, lr
    # One sticks, the other slips one way or the other.
    for s in (sr, -sr):
        lr = -mu * s
        ll = -(vl + wlr * lr) / wll
        if abs(ll) <= mu and (vr + wlr * ll + wrr * lr) * s >= 0.0:
            return ll, lr
    for s in (sl, -sl):
        ll = -mu * s
        lr = -(vr + wlr * ll) / wrr
        if abs(lr) <= mu and (vl + wll * ll + wlr * lr) * s >= 0.0:
            return ll, lr
    for s_l in (sl, -sl):
        for s_r in (sr, -sr):
            ll = -mu * s_l
            lr = -mu * s_r
            if ((vl + wll * ll + wlr * lr) * s_l >= 0.0
                    and (vr + wlr * ll + wrr * lr) * s_r >= 0.0):
                return ll, lr
    # Only reachable through round-off at a pattern boundary: clamp the stick solution.
    ll = (-vl * wrr + vr * wlr) / det
    lr = (-vr * wll + vl * wlr) / det
    return max(-mu, min(mu, ll)), max(-mu, min(mu, lr))


class Plant:
    """
    The vehicle on flat ground, stepped at a fixed rate.

    State: q = (dL, dR, theta, Q) and qd, absolute wheel angles (rad), tilt (rad,
    positive leaning forward), payload stroke (m). Inputs: the two motor voltages per
    step, the stepper's commanded step position, and a horizontal push.
    """

    def __init__(self, params, config=None):
        """Create the plant at rest with the configured initial tilt and payload step."""
        self.params = params
        self.config = config if config is not None else PlantConfig()
        cfg = self.config
        p = params
        self._k = dynamics.folded_constants(p)
        self._dt = cfg.dt_s
        self._kt_ra = p.motor_torque_constant / p.motor_resistance
        self._c1 = (p.motor_torque_constant * p.motor_back_emf_constant / p.motor_resistance
                    + p.motor_viscous_friction)
        self._ke = p.motor_back_emf_constant
        self._ra = p.motor_resistance
        self._tc = p.motor_coulomb_friction if cfg.motor_coulomb else 0.0
        self._rw = p.wheel_radius
        self._lever = kinematics.yaw_per_wheel(p)
        self._cv = p.yaw_viscous if cfg.yaw_scrub else 0.0
        self._cc = p.yaw_coulomb if cfg.yaw_scrub else 0.0
        self._creep = cfg.yaw_creep_rad_s
        self._theta_o = stand_up_angle_rad(p)
        self._roller = cfg.roller_contact
        self._kr = cfg.roller_stiffness_nm_per_rad
        self._cr = cfg.roller_damping_nm_s_per_rad
        self._g = p.gravity
        self._step_len = p.step_length_m
        self._max_rate = p.actuator_max_step_rate
        self._stroke_steps = p.stroke_steps
        self._thrust_limit = p.actuator_thrust_limit
        self._stall = cfg.stepper_stall
        # Gravity torque of a chassis centre of mass ahead of the body axis, per cos(theta).
        self._com_torque_nm = p.gravity * p.chassis_mass * p.chassis_com_forward_offset
        # Spin inertia of one wheel and its motor, for a body held with the wheels lifted.
        self._lifted_inertia = p.wheel_spin_inertia + p.motor_rotor_inertia
        self._held = False
        self._blocked = False
        self._consts = (self._dt, self._kt_ra, self._c1, self._tc, self._rw, self._lever,
                        self._cv, self._cc, self._creep, self._theta_o, self._roller,
                        self._kr, self._cr, self._g)
        # Height (m) of the accelerometer whose specific force each step leaves in
        # `sensor_force` (the simulator sets it from its own configuration).
        self.sensor_height_m = p.imu_height
        self.set_disturbance(0.0, 0.0)
        self.t_s = 0.0
        self.lost_steps = 0
        self.electrical_energy_j = 0.0
        self.motor_currents_a = (0.0, 0.0)
        self.motor_volts = (0.0, 0.0)
        self.roller_contact_s = 0.0
        steps = int(cfg.initial_payload_steps)
        if not 0 <= steps <= self._stroke_steps:
            raise ValueError(f'initial payload step {steps} is outside 0..{self._stroke_steps}')
        self.set_state([0.0, 0.0, cfg.initial_theta_rad, steps * self._step_len], [0.0] * 4)

    # ----------------------------------------------------------------- state access
    def set_state(self, q, qd):
        """
        Set q = (dL, dR, theta, Q) and qd; Q snaps to the nearest whole step.

        The stepper's command becomes the new position and the pose restarts at
        (0, 0, 0); the clock, the energy drawn and the lost-step count carry on.
        """
        if len(q) != 4 or len(qd) != 4:
            raise ValueError('set_state needs 4 coordinates and 4 rates')
        values = [float(v) for v in tuple(q) + tuple(qd)]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f'set_state: state must be finite, got {values}')
        steps = int(round(values[3] / self._step_len))
        if not 0 <= steps <= self._stroke_steps:
            raise ValueError(f'set_state: Q = {values[3]} m is outside the stroke')
        self._dl, self._dr, self._th = values[0], values[1], values[2]
        self._sin_th = sin(values[2])
        self._cos_th = cos(values[2])
        self._dld, self._drd, self._thd = values[4], values[5], values[6]
        self._pos_steps = steps
        self._cmd_steps = steps
        self._pending = 0
        self._held = False
        self._budget = 0.0
        self._q = steps * self._step_len
        self._qdot = 0.0
        self._qdd = (0.0, 0.0, 0.0, 0.0)
        self.on_roller = False
        self.actuator_thrust_n = self._thrust_at_rest()
        self._pose_x = 0.0
        self._pose_y = 0.0
        self._phi0 = self._lever * (self._dr - self._dl)
        self._phi = 0.0
        self.sensor_force = self.specific_force_body(self.sensor_height_m)

    def _thrust_at_rest(self):
        out = mass_and_bias(math.sin(self._th), math.cos(self._th), self._q, self._dld,
                            self._drd, self._thd, 0.0, self._k)
        return out[13]

    @property
    def q(self):
        """Return (dL, dR, theta, Q): rad, rad, rad, m."""
        return (self._dl, self._dr, self._th, self._q)

    @property
    def qd(self):
        """Return the rates (dL', dR', theta', Q'): rad/s and m/s."""
        return (self._dld, self._drd, self._thd, self._qdot)

    @property
    def qdd(self):
        """Return the accelerations of the last step (Q'' is taken as zero)."""
        return self._qdd

    @property
    def payload_steps(self):
        """Return the payload's actual step position (whole steps from the bottom)."""
        return self._pos_steps

    @property
    def payload_step_command(self):
        """Return the commanded step position the stepper is following."""
        return self._cmd_steps

    @property
    def theta_o_rad(self):
        """Return the stand-up angle where the rollers touch, rad."""
        return self._theta_o

    @property
    def pose(self):
        """
        Return the odometry pose since the last `set_state`: X (m), Y (m), phi (rad).

        The paper's kinematics from the absolute wheel angles: phi = Rw (dR - dL) / H,
        X' = s' cos(phi), Y' = s' sin(phi), integrated each step at the midpoint heading.
        """
        return (self._pose_x, self._pose_y, self._phi)

    def hold_body(self, theta_rad, wheels_blocked=False):
        """
        Hold the body still at tilt theta_rad with both wheels off the ground.

        A stand or a hand holds the body: until `set_state`, each wheel spins freely on
        its shaft (its spin inertia plus the motor's, the motor law and the Coulomb
        friction with sticking), the body and the axle do not move, and the sensor
        reads gravity at the held tilt. With `wheels_blocked` the wheels are wedged
        too: the motors stall and draw V / Ra.
        """
        q = self.q
        self.set_state((q[0], q[1], float(theta_rad), q[3]), (0.0, 0.0, 0.0, 0.0))
        self._held = True
        self._blocked = bool(wheels_blocked)

    @property
    def held(self):
        """Return True while the body is held with the wheels lifted (`hold_body`)."""
        return self._held

    def _step_held(self, volts_l, volts_r):
        dt = self._dt
        inertia = self._lifted_inertia
        denom = inertia + dt * self._c1
        slip = dt * self._tc / denom
        rates = []
        for rate, volts in ((self._dld, volts_l), (self._drd, volts_r)):
            if self._blocked:
                rates.append(0.0)
                continue
            free = (inertia * rate + dt * self._kt_ra * volts) / denom
            if abs(free) <= slip:
                rates.append(0.0)
            else:
                rates.append(free - slip if free > 0.0 else free + slip)
        self._qdd = ((rates[0] - self._dld) / dt, (rates[1] - self._drd) / dt, 0.0, 0.0)
        self._dld, self._drd = rates
        self._dl += dt * rates[0]
        self._dr += dt * rates[1]
        self.sensor_force = (-self._g * self._sin_th, 0.0, self._g * self._cos_th)
        il = (volts_l - self._ke * rates[0]) / self._ra
        ir = (volts_r - self._ke * rates[1]) / self._ra
        self.motor_currents_a = (il, ir)
        self.motor_volts = (volts_l, volts_r)
        self.electrical_energy_j += dt * (volts_l * il + volts_r * ir)
        self.t_s += dt

    def relative_wheel_angles(self):
        """Return the encoder angles alpha = d - theta (left, right), rad."""
        return (self._dl - self._th, self._dr - self._th)

    def set_payload_step_command(self, steps):
        """
        Command the stepper's step position (whole steps).

        The payload follows at up to the maximum step rate. Steps issued while the
        needed thrust exceeds the limit, or pushed against an end of the stroke, are
        lost: the payload stays put and `lost_steps` counts them (the screw does not
        back-drive, so a stalled payload holds its position).
        """
        if isinstance(steps, bool) or int(steps) != steps:
            raise ValueError(f'payload step command must be a whole number, got {steps!r}')
        steps = int(steps)
        self._pending += steps - self._cmd_steps
        self._cmd_steps = steps

    def set_disturbance(self, force_n, height_m):
        """Apply a horizontal push force_n (N, +x) at height_m (m) on the body until changed."""
        force_n = float(force_n)
        height_m = float(height_m)
        if not (math.isfinite(force_n) and math.isfinite(height_m)):
            raise ValueError(f'disturbance must be finite, got {force_n} N at {height_m} m')
        self._fd = force_n
        self._hd = height_m

    def specific_force_body(self, height_m):
        """
        Return the specific force (fx, fy, fz) at height_m on the body axis, m/s^2.

        Pitch plane per doc/model.md from the last step's accelerations; fy is the
        centripetal term s' phi' of the turning axle (smaller lateral terms left out).
        """
        th = self._th
        s = math.sin(th)
        c = math.cos(th)
        qdd = self._qdd
        thd = self._thd
        sdd = 0.5 * self._rw * (qdd[0] + qdd[1])
        ax = sdd + height_m * (qdd[2] * c - thd * thd * s)
        az = -height_m * (qdd[2] * s + thd * thd * c) + self._g
        sd = 0.5 * self._rw * (self._dld + self._drd)
        phid = self._lever * (self._drd - self._dld)
        return (ax * c - az * s, sd * phid, ax * s + az * c)

    # ----------------------------------------------------------------- integration
    def _advance_stepper(self, dt):
        pending = self._pending
        if pending == 0:
            self._budget = 0.0
            return 0.0
        self._budget += self._max_rate * dt
        n = int(self._budget)
        if n == 0:
            return 0.0
        n = min(n, abs(pending))
        self._budget -= n
        direction = 1 if pending > 0 else -1
        stalled = self._stall and abs(self.actuator_thrust_n) > self._thrust_limit
        moved = 0
        pos = self._pos_steps
        for _ in range(n):
            target = pos + direction
            if stalled or target < 0 or target > self._stroke_steps:
                self.lost_steps += 1
            else:
                pos = target
                moved += direction
        self._pending = pending - n * direction
        self._pos_steps = pos
        return moved * self._step_len

    def step(self, volts_l, volts_r):
        """Advance one physics step with the motor voltages (V) held over it."""
        if self._held:
            self._step_held(volts_l, volts_r)
            return
        (dt, kt_ra, c1, tc, rw, lever, cv, cc, creep, theta_o, roller, kr, cr,
         gravity) = self._consts
        if self._pending:
            dq_payload = self._advance_stepper(dt)
            payload = self._q + dq_payload
            qdot = dq_payload / dt
            self._q = payload
        else:
            self._budget = 0.0
            payload = self._q
            qdot = 0.0
        self._qdot = qdot

        th = self._th
        # sin and cos of the tilt as left by the previous step (or set_state).
        s = self._sin_th
        c = self._cos_th
        dld = self._dld
        drd = self._drd
        thd = self._thd
        # M is the same for both wheels: m11 = m00, m12 = m02, m13 = m03.
        (m00, m01, m02, m03, _, _, _, m22, _, _,
         h0, h1, h2, h3) = mass_and_bias(s, c, payload, dld, drd, thd, qdot, self._k)

        # Motors: torque kt/ra V - c1 w, the c1 part implicit. G_L = (1, 0, -1).
        dc1 = dt * c1
        tl = kt_ra * volts_l - c1 * (dld - thd)
        tr = kt_ra * volts_r - c1 * (drd - thd)
        f0 = tl
        f1 = tr
        f2 = -tl - tr
        a00 = m00 + dc1
        a22 = m22 + 2.0 * dc1
        a01 = m01
        a02 = m02 - dc1

        # Yaw scrub M_fg on g_y = lever (-1, 1, 0): force -g_y M_fg, slope implicit.
        if cc > 0.0 or cv > 0.0:
            phid = lever * (drd - dld)
            if phid > creep:
                moment = cv * phid + cc
                slope = cv
            elif phid < -creep:
                moment = cv * phid - cc
                slope = cv
            else:
                slope = cv + cc / creep
                moment = slope * phid
            f0 += lever * moment
            f1 -= lever * moment
            dy = dt * slope * lever * lever
            a00 += dy
            a01 -= dy

        if self._com_torque_nm != 0.0:
            f2 += self._com_torque_nm * c

        # Push at a height.
        fd = self._fd
        if fd != 0.0:
            half = 0.5 * fd * rw
            f0 += half
            f1 += half
            f2 += fd * self._hd * c

        # Roller: one-sided spring-damper on theta past theta_o, both parts implicit.
        extra2 = 0.0
        in_contact = False
        if roller:
            pen = abs(th) - theta_o
            if pen > 0.0:
                side = 1.0 if th > 0.0 else -1.0
                push = kr * pen + cr * side * thd
                if push > 0.0:
                    in_contact = True
                    f2 -= side * push
                    a22 += dt * cr + dt * dt * kr
                    extra2 = -dt * dt * kr * thd

        b0 = dt * (f0 - h0)
        b1 = dt * (f1 - h1)
        b2 = dt * (f2 - h2) + extra2

        # A is symmetric in the two wheels (a00 = a11, a02 = a12): it splits into the
        # common mode (wheels together, with theta) and the differential mode, so its
        # inverse is a 2x2 and a scalar one.
        aa = a00 + a01
        det = aa * a22 - 2.0 * a02 * a02
        inv_diff = 0.5 / (a00 - a01)
        half_e = 0.5 * a22 / det
        i00 = inv_diff + half_e
        i01 = half_e - inv_diff
        i02 = -a02 / det
        i22 = aa / det
        d0 = i00 * b0 + i01 * b1 + i02 * b2
        d1 = i01 * b0 + i00 * b1 + i02 * b2
        d2 = i02 * (b0 + b1) + i22 * b2

        stick_l = stick_r = False
        if tc > 0.0:
            # Coulomb friction on the two motor shafts, exact stick/slip. u_L and u_R
            # are A^-1 applied to each shaft's direction G = (1, 0, -1), (0, 1, -1).
            ul0 = i00 - i02
            ul1 = i01 - i02
            u2 = i02 - i22
            wll = dt * (ul0 - u2)
            wlr = dt * (ul1 - u2)
            vl = dld + d0 - thd - d2
            vr = drd + d1 - thd - d2
            # Both slipping the way they move is the usual case: check it inline.
            lam_l = -tc if vl > 0.0 else tc
            lam_r = -tc if vr > 0.0 else tc
            if not ((vl + wll * lam_l + wlr * lam_r) * vl > 0.0
                    and (vr + wlr * lam_l + wll * lam_r) * vr > 0.0):
                lam_l, lam_r = _solve_coulomb_pair(vl, vr, wll, wlr, wll, tc)
                stick_l = abs(lam_l) < tc
                stick_r = abs(lam_r) < tc
            d0 += dt * (lam_l * ul0 + lam_r * ul1)
            d1 += dt * (lam_l * ul1 + lam_r * ul0)
            d2 += dt * (lam_l + lam_r) * u2

        thd_new = thd + d2
        # A sticking shaft turns exactly with the body, not round-off close to it.
        dld_new = thd_new if stick_l else dld + d0
        drd_new = thd_new if stick_r else drd + d1
        qdd0 = (dld_new - dld) / dt
        qdd1 = (drd_new - drd) / dt
        qdd2 = d2 / dt
        dld = dld_new
        drd = drd_new
        thd = thd_new
        self._dld = dld
        self._drd = drd
        self._thd = thd
        dl = self._dl + dt * dld
        dr = self._dr + dt * drd
        self._dl = dl
        self._dr = dr
        th = th + dt * thd
        self._th = th
        # Odometry: travel along the midpoint heading.
        phi = lever * (dr - dl) - self._phi0
        mid = 0.5 * (phi + self._phi)
        sd = 0.5 * rw * (dld + drd)
        self._pose_x += dt * sd * cos(mid)
        self._pose_y += dt * sd * sin(mid)
        self._phi = phi
        self._qdd = (qdd0, qdd1, qdd2, 0.0)
        # Thrust the Q equation needs (M[th, Q] = 0 and Q'' = 0 by construction).
        self.actuator_thrust_n = m03 * (qdd0 + qdd1) + h3

        # Accelerometer input at the end of the step (doc/model.md's pitch-plane formulas).
        s = sin(th)
        c = cos(th)
        self._sin_th = s
        self._cos_th = c
        r_s = self.sensor_height_m
        ax = 0.5 * rw * (qdd0 + qdd1) + r_s * (qdd2 * c - thd * thd * s)
        az = gravity - r_s * (qdd2 * s + thd * thd * c)
        self.sensor_force = (ax * c - az * s, sd * lever * (drd - dld), ax * s + az * c)

        ke = self._ke
        ra = self._ra
        il = (volts_l - ke * (dld - thd)) / ra
        ir = (volts_r - ke * (drd - thd)) / ra
        self.motor_currents_a = (il, ir)
        self.motor_volts = (volts_l, volts_r)
        self.electrical_energy_j += dt * (volts_l * il + volts_r * ir)
        self.on_roller = in_contact
        if in_contact:
            self.roller_contact_s += dt
        self.t_s += dt
