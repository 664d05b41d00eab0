"""
The rows of the fault matrix that inject a fault into the simulated rig.

Each `RigRow` names the fault, states the required behaviour, the injectors and when
they act, and how the run is judged: `ride` (ride through upright with a report) or
`stop` (motors at 0 V within `stop_within_s`, latched, reason on `diagnostics` and in
the log). Every run settles for `ONSET_S` before the fault and lasts `after_s` after
it. The graph-level rows (bad input, parameters, processes, disturbances) are built
by the ROS harness, `twowheel_ros.ros.faults`.
"""

import dataclasses

from twowheel_ros.faults import injectors as inj
from twowheel_ros.faults.injectors import Timed

ONSET_S = 1.0
# Long sensor or bus faults must stop the motors within this of their onset.
SENSOR_STOP_S = 0.5
# With the bus itself gone only the MD25's own 2 s no-traffic timeout can stop it.
BUS_GONE_STOP_S = 2.3


@dataclasses.dataclass
class RigRow:
    """One fault-matrix row run on the simulated rig."""

    group: str
    fault: str
    expected: str
    entries: tuple
    kind: str = 'ride'
    stop_within_s: float = None
    after_s: float = 3.0
    payload_setpoint_m: float = None
    fast: bool = False


def _at(injector, duration_s=None, delay_s=0.0):
    return Timed(injector, ONSET_S + delay_s, duration_s)


RIDE = 'rides through upright, the fault reported on diagnostics or in the log'


def _stop(within_s):
    return (f'motors at 0 V within {within_s:g} s, latched, the reason on diagnostics '
            'and in the log')


RIG_ROWS = (
    RigRow('sensors', 'accelerometer dropout 50 ms (MISO reads 0xFF)', RIDE,
           (_at(inj.AccelMiso(), 0.05),)),
    RigRow('sensors', 'accelerometer dropout 200 ms (MISO reads 0xFF)', RIDE,
           (_at(inj.AccelMiso(), 0.2),), after_s=1.5, fast=True),
    RigRow('sensors', 'accelerometer dropout, permanent (MISO reads 0xFF)',
           _stop(SENSOR_STOP_S), (_at(inj.AccelMiso()),), 'stop', SENSOR_STOP_S),
    RigRow('sensors', 'accelerometer data registers stuck, permanent',
           _stop(SENSOR_STOP_S), (_at(inj.AccelStuck()),), 'stop', SENSOR_STOP_S,
           after_s=1.5, fast=True),
    RigRow('sensors', 'accelerometer spikes: 1 sample in 10 off by 3000 counts on X, 1 s',
           RIDE, (_at(inj.AccelSpikes(10, 3000), 1.0),)),
    RigRow('sensors', 'accelerometer X saturated at full scale, 100 ms', RIDE,
           (_at(inj.AccelSaturated(), 0.1),)),
    RigRow('sensors', 'accelerometer X saturated at full scale, permanent',
           _stop(SENSOR_STOP_S), (_at(inj.AccelSaturated()),), 'stop', SENSOR_STOP_S,
           fast=True),
    RigRow('sensors', 'SPI frame errors: 3 corrupted frames', RIDE,
           (_at(inj.SpiFrameErrors(3)),), fast=True),
    RigRow('sensors', 'SPI frame errors: 40 corrupted frames', RIDE,
           (_at(inj.SpiFrameErrors(40)),)),
    RigRow('sensors', 'left encoder jumps by 2000 counts', RIDE,
           (_at(inj.EncoderJump(2000)),)),
    RigRow('sensors', 'left encoder stuck, permanent', _stop(SENSOR_STOP_S),
           (_at(inj.EncoderStuck()),), 'stop', SENSOR_STOP_S),
    RigRow('sensors', 'I2C NACK burst: 3 transactions', RIDE,
           (_at(inj.I2cNackBurst(3)),)),
    RigRow('sensors', 'I2C NACK burst: 30 transactions', RIDE,
           (_at(inj.I2cNackBurst(30)),), after_s=1.5, fast=True),
    RigRow('sensors', 'I2C bus stuck, permanent', _stop(BUS_GONE_STOP_S),
           (_at(inj.I2cStuck()),), 'stop', BUS_GONE_STOP_S, after_s=4.0),
    RigRow('actuators', 'left motor disconnected, permanent', _stop(SENSOR_STOP_S * 2),
           (_at(inj.MotorDisconnected()),), 'stop', SENSOR_STOP_S * 2, after_s=2.0,
           fast=True),
    RigRow('actuators', 'battery sags from 12 V to 9 V', RIDE,
           (_at(inj.BatterySag(9.0)),), fast=True),
    RigRow('actuators', 'MD25 reset (power-on state at full battery)', RIDE,
           (_at(inj.Md25PowerCycle()),), fast=True),
    RigRow('actuators', 'MD25 brown-out to 4 V for 20 ms (logic resets)', RIDE,
           (_at(inj.Md25Brownout(4.0), 0.02),)),
    RigRow('actuators', 'stepper stall during a payload move', RIDE,
           (_at(inj.StepperStall(), delay_s=0.3),), payload_setpoint_m=0.03),
    RigRow('actuators', 'stepper loses 40 steps during a payload move', RIDE,
           (_at(inj.StepperLostSteps(40), delay_s=0.3),), payload_setpoint_m=0.03),
)

# Why a row can fail today and what the hardware, or a future change, must do instead.
# A failing row's verdict still comes from its run; this text only explains the limit.
LIMITS = (
    ('encoder stuck',
     'Balancing in place, the left wheel under the frozen count turns by about 4 counts '
     '(0.07 rad) in the first 0.5 s, driven at about 1.3 V, just above the EMG30 '
     'breakaway (1.1 V), while the right wheel barely moves: no check on the counts, '
     'the volts and the 0.1 A current steps the MD25 reports can tell that from a '
     'wheel at rest within 0.5 s (the stuck-encoder check needs 2 V for 0.2 s). The '
     'robot then yaws slowly. A stop within 0.5 s needs a sensor that sees the motion '
     'the count misses: a yaw-rate gyro on the body, or an encoder interface that '
     'counts quadrature errors.'),
    ('DDS loses 30%',
     'The controller steps only on a complete sample (wheels and tilt of one stamp); '
     'over the lost ones it predicts its tilt filter and fuses the half that did come. '
     'At 30 % per topic half the samples get no command and the filter loses 30 % of '
     'the accelerometer samples, and the body falls. Riding through needs a filter '
     'that tolerates lost accelerometer samples (a rate sensor on the body), or a '
     'transport without loss on the sensor topics.'),
    ('same priority',
     "The verdict depends on the machine's other load (it held at a load average near 6). "
     'At the priority of the load the sim and controller processes get the CPU in turns: '
     'samples and commands arrive in bursts tens of ms late and the body falls although '
     'the controller keeps over 90 % of its steps. A robot must run its control '
     'processes above other work (a negative niceness for every thread and, with '
     'autogroup scheduling, for the session; or SCHED_FIFO); the row with the graph at '
     'niceness -10 shows the loop holding then.'),
    ('payload mass -50% against',
     'The lqr gains hold half the payload with the true state, but the tilt filter '
     "predicts the body's accelerations from the payload mass the loop is told "
     "(payload_mass_kg, default: the vehicle file's): with another mass it expects the "
     'wrong accelerations for the volts and the tilt, reads a wrong tilt while the body '
     'moves, and the pitch mode rocks with a growing amplitude '
     'and falls. No filter tuning and no slow disturbance state restores it '
     '(doc/decisions/payload-mass.md). twowheel_gains prints the mass range over which '
     'the linear loop with the filter stays stable, the observed column the range the '
     'rig balances (bisected). Beyond it the '
     'robot must be told its payload (payload_mass_kg: the told row passes) or measure '
     'it: a load cell under the payload, or a mass estimate from the motor currents '
     'while the payload moves.'),
    ('payload mass +50% against',
     'With 50 % more payload mass the tilt filter, built on the design mass, errs the '
     'other way: the body oscillates with a growing amplitude until it reaches its roller, '
     'although the gains alone hold that mass with the true state. The range that '
     'still balances is in the observed column; beyond it the robot must be told its payload '
     '(payload_mass_kg: the told row passes) or measure it (a load cell, or a mass '
     'estimate from the motor currents while the payload moves).'),
)
NO_LIMIT_KNOWN = 'no known limit explains this failure: a defect to find and fix'


def limit_note(fault):
    """Return why the row `fault` can fail and what must change (the LIMITS table)."""
    for word, note in LIMITS:
        if word.lower() in fault.lower():
            return note
    return NO_LIMIT_KNOWN
