"""
Study: the driver side's tilt filter told the payload mass, on the lockstep sim node.

    .venv/bin/python bench/experiments/bench_imu_payload_mass.py [--scale S] [--duration S]

The sim node (lockstep, seed 0) carries `--scale` x the vehicle file's payload; a
BalanceLoop on the vehicle file balances on the sim's imu/data estimate (as
balance_controller does with `tilt_source` imu) and raises the payload 30 mm at
0.5 s. Per case (what the sim's ImuIo and the loop are told: the true mass or the
file's) it prints the worst true pitch, whether the supervisor tripped and the final
stroke. Then the cost of the filter alone for a new mass
(`payload_redesign.tilt_filter_for_payload`, what sca3000_imu builds off the loop),
best, median and worst of 5 masses new to this process (after the runs), against the
control period. One JSON object.
DDS stays on this machine (LOCALHOST) on ROS_DOMAIN_ID (default 75).
"""

import argparse
import json
import math
import os
import statistics
import tempfile
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '75')

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from twowheel_ros.control.control_loop import BalanceLoop  # noqa: E402
from twowheel_ros.control.control_loop import Measurement  # noqa: E402
from twowheel_ros.control.payload_redesign import tilt_filter_for_payload  # noqa: E402
from twowheel_ros.control.period import CONTROL_PERIOD_S  # noqa: E402
from twowheel_ros.model.vehicle import default_vehicle_params  # noqa: E402
from twowheel_ros.model.vehicle import default_vehicle_params_path  # noqa: E402
from twowheel_ros.ros.infra import conversions  # noqa: E402
from twowheel_ros.ros.sim_node import SimNode  # noqa: E402
import yaml  # noqa: E402

RAISE_AT_S = 0.5
RAISE_M = 0.03


def sim_run(vehicle_file, imu_kg, loop_kg, duration_s, context=None):
    """
    Return (worst |pitch| rad, tripped, final stroke m) of one closed-loop run.

    The sim node reads `vehicle_file` (the robot as it is) and its ImuIo is told
    `imu_kg`; the loop, on the default vehicle file, is told `loop_kg`.
    """
    params = default_vehicle_params()
    node = SimNode(context=context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('vehicle_params_file', value=vehicle_file),
        Parameter('payload_mass_kg', value=imu_kg)])
    worst_rad = 0.0
    try:
        loop = BalanceLoop(params, {'payload_mass_kg': loop_kg}, period_s=CONTROL_PERIOD_S)
        loop.enable(True)
        for k in range(round(duration_s / CONTROL_PERIOD_S) + 1):
            # Lockstep: one step per command, none lost or held over.
            assert node.steps == k
            t_s = node.sim_time_s()
            meas = Measurement(
                wheel_rel_rad=node.md25.angles_rad if node._sample_had_wheels else None,
                accel_mps2=node.imu.accel_mps2,
                payload_q_m=node.actuator.scale.to_m(node.actuator.status.position_steps),
                tilt=node.imu.estimate)
            if t_s >= RAISE_AT_S:
                loop.set_payload_setpoint(RAISE_M)
            out = loop.step(t_s, meas)
            worst_rad = max(worst_rad, abs(node.rig.true_state().q[2]))
            node.actuator.on_target(Float64(data=float(out.payload_target_m)))
            node.md25.on_wheel_cmd(conversions.wheel_cmd_msg(
                out.volts_l, out.volts_r, conversions.stamp_from_ns(node._sample_ns)))
        return worst_rad, loop.supervisor.tripped, node.rig.true_state().q[3]
    finally:
        node.on_shutdown()
        node.destroy_node()


def main():
    """Run the cases and the cost; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--scale', type=float, default=1.5,
                        help="true payload mass, x the vehicle file's (default 1.5)")
    parser.add_argument('--duration', type=float, default=5.0, help='run length, s')
    args = parser.parse_args()
    params = default_vehicle_params()
    true_kg = args.scale * params.payload_mass
    with open(default_vehicle_params_path()) as stream:
        data = yaml.safe_load(stream)
    data['payload']['mass'] = true_kg
    out = {'scale': args.scale, 'duration_s': args.duration, 'cases': []}
    rclpy.init()
    with tempfile.TemporaryDirectory() as folder:
        vehicle_file = os.path.join(folder, 'vehicle.yaml')
        with open(vehicle_file, 'w') as stream:
            yaml.safe_dump(data, stream)
        for imu_told in (True, False):
            for loop_told in (True, False):
                worst_rad, tripped, stroke_m = sim_run(
                    vehicle_file, true_kg if imu_told else params.payload_mass,
                    true_kg if loop_told else params.payload_mass, args.duration)
                out['cases'].append({'filter_told': imu_told, 'controller_told': loop_told,
                                     'worst_tilt_deg': round(math.degrees(worst_rad), 3),
                                     'tripped': tripped, 'final_stroke_m': round(stroke_m, 4)})
    rclpy.shutdown()
    costs_s = []
    for k in range(5):
        # A mass not built before in this process: the model's caches do not hit.
        start = time.perf_counter()
        tilt_filter_for_payload(params, true_kg * (1.0 + 0.01 * (k + 1)), CONTROL_PERIOD_S)
        costs_s.append(time.perf_counter() - start)
    out['filter_design_ms'] = {'best': round(1e3 * min(costs_s), 1),
                               'median': round(1e3 * statistics.median(costs_s), 1),
                               'worst': round(1e3 * max(costs_s), 1),
                               'control_period_ms': 1e3 * CONTROL_PERIOD_S}
    print(json.dumps(out, indent=1))


if __name__ == '__main__':
    main()
