"""The real drivers against SimRig read physically sensible values."""

import math

import pytest
import serial

from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.stepper import protocol as proto
from twowheel_ros.devices.stepper.driver import StepperLink
from twowheel_ros.devices.stepper.motion_profile import StepScale
from twowheel_ros.model.forces import stand_up_angle_rad
from twowheel_ros.model.plant import PlantConfig
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.rig import SimRig
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

PARAMS = default_vehicle_params()
# Counts per g of the D01 and the g the simulator scales them with.
G = PARAMS.gravity


def _rig(theta_rad=0.0, payload_steps=0, params=PARAMS, seed=1, **config):
    plant = PlantConfig(initial_theta_rad=theta_rad, initial_payload_steps=payload_steps)
    return SimRig(params, SimConfig(seed=seed, plant=plant, **config))


def _accel(rig):
    driver = Sca3000Driver(rig.sca3000_spi, variant=rig.sca3000.variant, gravity_mps2=G)
    driver.initialise()
    return driver


def test_at_rest_upright_the_accelerometer_reads_plus_one_g_on_z():
    rig = _rig()
    driver = _accel(rig)
    rig.advance(0.02)
    samples = []
    for _ in range(10):
        rig.advance(0.004)
        samples.append(driver.read_accel_mps2())
    fx = sum(s[0] for s in samples) / len(samples)
    fy = sum(s[1] for s in samples) / len(samples)
    fz = sum(s[2] for s in samples) / len(samples)
    assert fz == pytest.approx(G, abs=0.05)
    assert abs(fx) < 0.05 and abs(fy) < 0.05
    # Noise is there (3 counts rms by default): the samples are not all the same.
    assert len({s[0] for s in samples}) > 1
    assert abs(rig.true_state().q[2]) < 1e-3
    assert driver.read_temperature_c() == pytest.approx(25.0, abs=0.3)


def test_resting_on_the_roller_the_accelerometer_sees_the_tilt():
    theta_o = stand_up_angle_rad(PARAMS)
    rig = _rig(theta_rad=theta_o)
    driver = _accel(rig)
    rig.advance(0.3)
    fx, _, fz = driver.read_accel_mps2()
    theta = rig.true_state().q[2]
    assert theta == pytest.approx(theta_o, abs=0.01)
    # At rest: f = R^T (-g_vec) -> fx = -g sin(theta), fz = g cos(theta).
    assert fx == pytest.approx(-G * math.sin(theta), abs=0.05)
    assert fz == pytest.approx(G * math.cos(theta), abs=0.05)
    assert math.atan2(-fx, fz) == pytest.approx(theta, abs=0.01)


def test_accelerometer_samples_follow_the_sensor_rate():
    # A falling body: the specific force changes every physics step.
    rig = _rig(theta_rad=0.1, ideal=True)
    assert rig.sca3000.sample_rate_hz == 250.0
    changes = []
    previous = rig.sca3000.sample
    for step in range(1, 201):
        rig.advance(0.001)
        if rig.sca3000.sample != previous:
            changes.append(step)
            previous = rig.sca3000.sample
    # D01 normal mode: a new sample every 4 ms, never in between.
    assert all(step % 4 == 0 for step in changes)
    assert len(changes) > 25


def test_voltage_command_turns_the_wheels_the_right_way():
    rig = _rig(theta_rad=stand_up_angle_rad(PARAMS))
    driver = Md25Driver(Md25I2c(rig.md25_bus), clock=rig.clock)
    info = driver.initialise(accel=10)
    assert info['battery_v'] == pytest.approx(12.0, abs=0.1)
    start = driver.read_encoders()
    driver.set_voltages(6.0, 6.0)
    rig.advance(0.4)
    left, right = driver.read_encoders()
    truth = rig.true_state()
    # Positive volts roll both wheels forward relative to the body (positive counts).
    assert left - start[0] > 20 and right - start[1] > 20
    alpha_l, alpha_r = truth.relative_wheel_rad
    assert left == pytest.approx(alpha_l * 360 / (2 * math.pi), abs=1.5)
    assert right == pytest.approx(alpha_r * 360 / (2 * math.pi), abs=1.5)
    assert truth.qd[0] > 0.0 and truth.qd[1] > 0.0
    assert truth.volts[0] == pytest.approx(6.0, abs=0.1)
    # The motors draw current, and the MD25 reports it.
    current_l, current_r = driver.read_currents_a()
    assert current_l > 0.0 and current_r > 0.0
    # Opposite voltages spin the wheels opposite ways (a turn).
    driver.set_voltages(-6.0, 6.0)
    before = driver.read_encoders()
    rig.advance(0.6)
    after = driver.read_encoders()
    assert after[0] < before[0] and after[1] > before[1]


def _advance_polling(rig, link, seconds, poll_s=0.1):
    # A host polls the board's status: its host-loss watchdog brakes moves otherwise.
    for _ in range(round(seconds / poll_s)):
        rig.advance(poll_s)
        link.status()


def test_payload_move_raises_q():
    scale = StepScale.from_params(PARAMS)
    rig = _rig(theta_rad=stand_up_angle_rad(PARAMS))
    link = StepperLink(rig.stepper_port)
    assert link.handshake() == (proto.PROTOCOL_MAJOR, proto.PROTOCOL_MINOR)
    assert link.status().homed
    link.move_to(1000, 500, 2000)
    _advance_polling(rig, link, 0.5)
    assert link.status().state_name == 'MOVING'
    mid_q = rig.payload_q_m
    _advance_polling(rig, link, 2.0)
    status = link.status()
    truth = rig.true_state()
    assert 0.0 < mid_q < truth.q[3]
    assert status.state_name == 'IDLE' and status.position_steps == 1000
    assert truth.payload_steps == 1000 and truth.lost_steps == 0
    assert truth.q[3] == pytest.approx(scale.to_m(1000))


def test_stepper_over_a_real_pty():
    plant = PlantConfig(initial_theta_rad=stand_up_angle_rad(PARAMS))
    with SimRig(PARAMS, SimConfig(seed=2, plant=plant), stepper_pty=True) as rig:
        port = serial.Serial(rig.stepper_device, baudrate=38400, timeout=0)
        try:
            link = StepperLink(port, timeout_s=0.5)
            link.handshake()
            link.move_to(200, 500, 2000)
            rig.advance(1.0)
            assert link.status().position_steps == 200
            assert rig.true_state().payload_steps == 200
        finally:
            port.close()
        assert rig.stepper_pty.error is None
    assert not rig.stepper_pty.running
    assert not rig.stepper_port.is_open


def test_too_heavy_a_payload_stalls_and_the_link_sees_the_fault():
    weak = PARAMS.replace(actuator_thrust_limit=1.0)
    rig = _rig(theta_rad=stand_up_angle_rad(weak), params=weak)
    link = StepperLink(rig.stepper_port)
    link.move_to(500, 500, 2000)
    rig.advance(0.5)
    status = link.status()
    assert status.state_name == 'FAULT'
    assert 'STALL' in status.fault_names and 'LOST_STEPS' in status.fault_names
    assert status.lost_steps >= 1
    assert rig.true_state().payload_steps < 5


def test_homing_over_the_rig_stops_at_the_plant_bottom():
    rig = _rig(theta_rad=stand_up_angle_rad(PARAMS), payload_steps=300)
    link = StepperLink(rig.stepper_port)
    link.home(400)
    _advance_polling(rig, link, 1.5)
    status = link.status()
    truth = rig.true_state()
    assert status.homed and status.position_steps == 0
    assert truth.payload_steps == 0
    # The switch was seen before any pulse below the bottom: nothing was lost.
    assert truth.lost_steps == 0
    assert status.fault_names == ()


def test_same_seed_same_readings():
    readings = []
    for _ in range(2):
        rig = _rig(seed=7)
        driver = _accel(rig)
        run = []
        for _ in range(5):
            rig.advance(0.004)
            run.append(driver.read_accel_counts())
        readings.append(run)
    assert readings[0] == readings[1]


def test_battery_changes_reach_the_md25_and_a_brownout_stays():
    rig = _rig(theta_rad=stand_up_angle_rad(PARAMS))
    driver = Md25Driver(Md25I2c(rig.md25_bus), clock=rig.clock)
    driver.initialise()
    rig.simulator.set_battery_v(11.0)
    rig.advance(0.01)
    assert driver.read_battery_v() == pytest.approx(11.0, abs=0.1)
    driver.set_voltages(5.5, 5.5)
    rig.advance(0.3)
    assert rig.true_state().volts[0] == pytest.approx(5.5, abs=0.1)
    rig.md25.inject_brownout(8.0)
    rig.advance(0.01)
    assert rig.md25.battery_v == 8.0
    # Same speed byte, lower battery: less voltage reaches the motor.
    assert rig.true_state().volts[0] < 4.5


def test_rig_reproduces_the_bare_simulator_bit_for_bit():
    # The MD25 emulator's ramp and bytes are the simulator's own output stage model, and
    # the accelerometer is sampled at 250 Hz: driving the rig through the real drivers
    # must give exactly the run of a bare Simulator driven with the same speed bytes.
    config = SimConfig(seed=5, plant=PlantConfig(initial_theta_rad=0.02))
    rig = SimRig(PARAMS, config)
    bare = Simulator(PARAMS, config)
    md25 = Md25Driver(Md25I2c(rig.md25_bus), clock=rig.clock)
    md25.initialise(accel=10)
    imu = _accel(rig)
    bare_sample = bare.accel_counts()
    speeds = [(30, 30), (-20, 40), (60, -60), (0, 0), (-50, -45), (127, -128)]
    for step in range(1, 601):
        if step % 5 == 1:
            left, right = speeds[(step // 50) % len(speeds)]
            md25.write_speeds(left, right)
            bare.set_motor_speeds(left, right)
        rig.advance(0.001)
        bare.advance(0.001)
        if step % 4 == 0:
            bare_sample = bare.accel_counts()
        if step % 5 == 0:
            assert rig.true_state().q == bare.true_state().q
            assert md25.read_encoders() == bare.encoder_counts()
            assert imu.read_accel_counts() == bare_sample


def test_advance_needs_whole_physics_steps():
    rig = _rig()
    with pytest.raises(ValueError, match='whole number'):
        rig.advance(0.0015)
    with pytest.raises(ValueError, match='whole number'):
        rig.advance(-0.001)
    rig.advance(0.0)
    assert rig.t_s == 0.0
