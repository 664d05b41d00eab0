#!/usr/bin/env python3
"""
Benchmark: 100 s of the simulator at 1 kHz with every model on, held upright.

Every realism of the plant and the sensors is on: MD25 ramp (setting 10) and byte
quantisation at 12 V, motor Coulomb stick-slip, yaw scrub, the roller contact check,
the stepper moving the payload up and down (thrust check, lost-step counting), a push
every 10 s, encoders and a noisy accelerometer sampled at 200 Hz, the odometry. A
state feedback on the true state (designed here by discrete LQR on the upright
linearisation, with the voltage as a state so that its rate stays within the MD25
ramp) holds the robot upright while it turns gently.

Prints the real-time factor and the cost per physics step of the whole closed loop
(CPU time of this process, i.e. one core, and wall time, which other processes on a
shared machine inflate), and of Simulator.step and Plant.step alone; medians of
`--repeats` runs. The target is >= 100x real time.

Usage: python bench/perf/bench_plant.py [--seconds 100] [--repeats 3] [--quick] [--json FILE]
(`--quick`: 20 s per run.)
"""

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np
import perf_output  # bench/perf/perf_output.py, next to this script
import scipy.linalg
from twowheel_ros.model import dynamics
from twowheel_ros.model.vehicle import default_vehicle_params
from twowheel_ros.sim.simulator import SimConfig
from twowheel_ros.sim.simulator import Simulator

CONTROL_EVERY = 5  # physics steps per control period (200 Hz)
PERIOD_S = 0.005


def design_gains(params):
    """Return LQR gains on z = [c, theta, c', theta', V] with input dV per period."""
    m = dynamics.mass_matrix([0.0, 0.0, 0.0, 0.0], params)
    mass = np.array([[2 * (m[0, 0] + m[0, 1]), 2 * m[0, 2]], [2 * m[0, 2], m[2, 2]]])
    kv = params.motor_torque_constant / params.motor_resistance
    c1 = (params.motor_torque_constant * params.motor_back_emf_constant
          / params.motor_resistance + params.motor_viscous_friction)
    s1 = dynamics.aggregate_constants(params)[9]
    inv = np.linalg.inv(mass)
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = inv @ np.array([[0.0, 0.0], [0.0, params.gravity * s1]])
    a[2:, 2:] = inv @ np.array([[-2 * c1, 2 * c1], [2 * c1, -2 * c1]])
    b = np.zeros((4, 1))
    b[2:, 0] = inv @ np.array([2 * kv, -2 * kv])
    big = np.zeros((5, 5))
    big[:4, :4] = a * PERIOD_S
    big[:4, 4:] = b * PERIOD_S
    e = scipy.linalg.expm(big)
    phi = np.zeros((5, 5))
    phi[:4, :4] = e[:4, :4]
    phi[:4, 4:] = e[:4, 4:]
    phi[4, 4] = 1.0
    gam = np.zeros((5, 1))
    gam[4, 0] = 1.0
    qmat = np.diag([1.0, 100.0, 0.1, 1.0, 0.1])
    rmat = np.array([[10.0]])
    p = scipy.linalg.solve_discrete_are(phi, gam, qmat, rmat)
    k = np.linalg.solve(rmat + gam.T @ p @ gam, gam.T @ p @ phi)
    return [float(v) for v in k[0]]


def run(params, seconds, seed=1):
    """Simulate `seconds` closed loop; return (wall_s, cpu_s, summary dict)."""
    sim = Simulator(params, SimConfig(seed=seed))
    k0, k1, k2, k3, k4 = design_gains(params)
    vb = sim.battery_v
    dv_max = 400.0 / 127.0 * vb * PERIOD_S  # MD25 setting 10: 400 units/s
    plant = sim.plant
    step = sim.step
    n = int(round(seconds / sim.dt_s))
    volts = 0.0
    worst_tilt = 0.0
    start = time.perf_counter()
    cpu_start = time.process_time()
    inner = range(CONTROL_EVERY)
    for k in range(0, n, CONTROL_EVERY):
        sim.encoder_counts()
        sim.accel_counts()
        q = plant.q
        qd = plant.qd
        z_c = 0.5 * (q[0] + q[1])
        z_cd = 0.5 * (qd[0] + qd[1])
        du = -(k0 * z_c + k1 * q[2] + k2 * z_cd + k3 * qd[2] + k4 * volts)
        du = min(max(du, -dv_max), dv_max)
        volts = min(max(volts + du, -vb), vb)
        turn = 0.4 * math.sin(0.3e-3 * k)
        sim.set_motor_speeds((volts - turn) / vb * 127.0, (volts + turn) / vb * 127.0)
        if k % 20000 == 0:
            # Payload to the top and back every 20 s.
            sim.set_payload_step_command(params.stroke_steps if k % 40000 == 0 else 0)
        if k % 10000 == 5000:
            sim.set_disturbance(1.0, 0.3)
        elif k % 10000 == 5100:
            sim.set_disturbance(0.0, 0.0)
        if abs(q[2]) > worst_tilt:
            worst_tilt = abs(q[2])
        for _ in inner:
            step()
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    truth = sim.true_state()
    summary = {
        'worst_tilt_deg': math.degrees(worst_tilt),
        'on_roller_s': truth.roller_contact_s,
        'payload_steps': truth.payload_steps,
        'lost_steps': truth.lost_steps,
        'electrical_energy_j': truth.electrical_energy_j,
        'pose': truth.pose,
    }
    return wall, cpu, summary


def simulator_only(params, seconds):
    """
    Time Simulator.step and Plant.step alone, driving on a roller: CPU seconds each.

    The MD25 stages ramp toward fixed speed bytes, every model stays on; no sensor is
    read and no controller runs, so this is the simulator's own cost.
    """
    n = int(round(seconds / 1e-3))
    sim = Simulator(params, SimConfig())
    sim.set_motor_speeds(40, 50)
    step = sim.step
    start = time.process_time()
    for _ in range(n):
        step()
    sim_cpu = time.process_time() - start
    plant = Simulator(params, SimConfig()).plant
    step = plant.step
    start = time.process_time()
    for _ in range(n):
        step(4.0, 5.0)
    return sim_cpu, time.process_time() - start


def main(argv=None):
    """Run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description='simulator speed benchmark')
    parser.add_argument('--seconds', type=float, default=None,
                        help='simulated seconds per run (default 100)')
    parser.add_argument('--repeats', type=int, default=3)
    perf_output.add_options(parser, '20 simulated seconds per run')
    args = parser.parse_args(argv)
    args.seconds = perf_output.quick_default(args, 'seconds', 20.0, 100.0)
    params = default_vehicle_params()
    steps = int(round(args.seconds / 1e-3))
    walls, cpus, sims, plants = [], [], [], []
    summary = None
    short_s = min(args.seconds, 20.0)
    for _ in range(args.repeats):
        wall, cpu, summary = run(params, args.seconds)
        walls.append(wall)
        cpus.append(cpu)
        sim_cpu, plant_cpu = simulator_only(params, short_s)
        sims.append(sim_cpu)
        plants.append(plant_cpu)
    wall = statistics.median(walls)
    cpu = statistics.median(cpus)
    sim_s = statistics.median(sims) / (short_s / 1e-3)
    plant_s = statistics.median(plants) / (short_s / 1e-3)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    figures = perf_output.Figures('bench_plant', {'seconds': args.seconds,
                                                  'repeats': args.repeats})
    figures.add('closed loop real-time factor (CPU)', args.seconds / cpu, 'x')
    figures.add('closed loop per physics step (CPU)', cpu / steps * 1e6, 'us')
    figures.add('closed loop real-time factor (wall)', args.seconds / wall, 'x')
    figures.add('Simulator.step alone (CPU)', sim_s * 1e6, 'us')
    figures.add('Plant.step alone (CPU)', plant_s * 1e6, 'us')
    figures.add('Plant.step share of Simulator.step', plant_s / sim_s, 'ratio')
    figures.write(args.json)
    print(f'simulated {args.seconds:.0f} s at 1 kHz ({steps} steps), every model on, '
          f'median of {args.repeats} runs; load average {load:.2f} on {os.cpu_count()} cores')
    print(f'closed loop, CPU time    {cpu:8.3f} s  real-time factor {args.seconds / cpu:7.1f}x  '
          f'{cpu / steps * 1e6:6.2f} us/step')
    print(f'closed loop, wall time   {wall:8.3f} s  real-time factor {args.seconds / wall:7.1f}x  '
          f'{wall / steps * 1e6:6.2f} us/step')
    print(f'Simulator.step alone, CPU {sim_s * 1e6:7.2f} us/step  '
          f'real-time factor {1e-3 / sim_s:7.1f}x')
    print(f'Plant.step alone, CPU    {plant_s * 1e6:8.2f} us/step  '
          f'real-time factor {1e-3 / plant_s:7.1f}x')
    print(f'wall times of the runs (s): {", ".join(f"{w:.3f}" for w in walls)}')
    print(f'held upright: worst tilt {summary["worst_tilt_deg"]:.2f} deg, '
          f'{summary["on_roller_s"]:.3f} s on a roller, payload at step '
          f'{summary["payload_steps"]}, {summary["lost_steps"]} lost steps, '
          f'{summary["electrical_energy_j"]:.1f} J drawn, pose '
          f'({summary["pose"][0]:.3f} m, {summary["pose"][1]:.3f} m, '
          f'{summary["pose"][2]:.3f} rad)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
