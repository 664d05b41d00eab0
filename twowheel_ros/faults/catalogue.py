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
           (_at(inj.AccelMiso(), 0.2),)),
    RigRow('sensors', 'accelerometer dropout, permanent (MISO reads 0xFF)',
           _stop(SENSOR_STOP_S), (_at(inj.AccelMiso()),), 'stop', SENSOR_STOP_S),
    RigRow('sensors', 'accelerometer data registers stuck, permanent',
           _stop(SENSOR_STOP_S), (_at(inj.AccelStuck()),), 'stop', SENSOR_STOP_S),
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
           (_at(inj.I2cNackBurst(3)),), fast=True),
    RigRow('sensors', 'I2C NACK burst: 30 transactions', RIDE,
           (_at(inj.I2cNackBurst(30)),)),
    RigRow('sensors', 'I2C bus stuck, permanent', _stop(BUS_GONE_STOP_S),
           (_at(inj.I2cStuck()),), 'stop', BUS_GONE_STOP_S, after_s=4.0),
    RigRow('actuators', 'left motor disconnected, permanent', _stop(SENSOR_STOP_S * 2),
           (_at(inj.MotorDisconnected()),), 'stop', SENSOR_STOP_S * 2),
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
    ('accelerometer dropout 50 ms',
     'The tilt variance is still rising well after the 50 ms, so the accelerometer is '
     'not back in the estimate when the part answers again (the driver recovery or the '
     'estimator gate keeps it out), and the supervisor trips on the variance. Riding '
     'through needs the accelerometer back in the estimate within a few periods of its '
     'return; a gyro on the body would make a dropout observable.'),
    ('accelerometer dropout 200 ms',
     'Without a gyro the tilt is unobservable for 200 ms: the estimate drifts and the '
     'supervisor trips on its variance. Riding this needs a rate sensor on the body; '
     'with the accelerometer alone a stop is the safe outcome.'),
    ('data registers stuck',
     'Frozen data registers still give valid frames of a plausible vector: nothing in '
     'the driver flags a reading that stops changing. The driver needs a stuck-value '
     'check (identical samples beyond what the noise allows) that raises a sensor fault.'),
    ('spikes',
     'Isolated spikes are rejected by the estimator without any report. The estimator '
     'needs a counted outlier rejection shown on diagnostics.'),
    ('saturated at full scale, 100 ms',
     'A short saturation is ridden through but not reported. The driver should flag a '
     'reading at full scale and count it on diagnostics.'),
    ('encoder jumps',
     'The jump reaches the tilt estimate within a few periods although the driver '
     'reports refusing the reading, and the supervisor trips on an absurd tilt. The '
     'path from the refused reading to the estimator must be traced so that a refused '
     'count is never fused, and the driver must take a persistent offset as a new base.'),
    ('encoder stuck',
     'A stuck encoder reads as a wheel at rest, which is a valid state. A stop needs '
     'an innovation check between the motor model and the encoder (volts applied, no '
     'motion) held for a set time.'),
    ('NACK burst: 30',
     'Thirty failed transactions in a row outlast what the body tolerates without '
     'fresh wheel data and commands: it falls past the tilt limit. Riding through needs '
     'retries inside each cycle deadline and fewer cycles lost per burst.'),
    ('motor disconnected',
     'The lead off is seen only when the tilt passes the limit, long after the fault. '
     'A faster stop needs motor current sensing (the MD25 reports it) compared with the '
     'command.'),
    ('payload/target from a second publisher',
     'A huge finite value reaches an integer conversion in the sim payload target '
     'callback. The callback must refuse values beyond the stroke before converting.'),
    ('DDS loses 30%',
     'The controller steps only on a complete sample (wheels and tilt of one stamp); '
     'over the lost ones it predicts its tilt filter and fuses the half that did come. '
     'At 30 % per topic half the samples get no command and the filter loses 30 % of '
     'the accelerometer samples, and the body falls. Riding through needs a filter '
     'that tolerates lost accelerometer samples (a rate sensor on the body), or a '
     'transport without loss on the sensor topics.'),
    ('same priority',
     'At the priority of the load the sim and controller processes get the CPU in turns: '
     'samples and commands arrive in bursts tens of ms late and the body falls although '
     'the controller keeps over 90 % of its steps. A robot must run its control '
     'processes above other work (a negative niceness for every thread and, with '
     'autogroup scheduling, for the session; or SCHED_FIFO); the row with the graph at '
     'niceness -10 shows the loop holding then.'),
    ('payload mass -50%',
     'The controller is designed for the nominal payload: with half the mass the loop '
     'overshoots past the tilt limit during the payload move and trips. Needs gains '
     'scheduled on the measured payload mass, or a payload mass estimate.'),
    ('payload mass +50%',
     'With 50 % more payload the nominal design is unstable: the body oscillates with '
     'a growing amplitude until it reaches its roller, and the output saturates only '
     'at the very end, so neither the tilt limit nor a trip on sustained saturation can '
     'act before the fall. Needs gains scheduled on the payload mass.'),
)
NO_LIMIT_KNOWN = 'no known limit explains this failure: a defect to find and fix'


def limit_note(fault):
    """Return why the row `fault` can fail and what must change (the LIMITS table)."""
    for word, note in LIMITS:
        if word.lower() in fault.lower():
            return note
    return NO_LIMIT_KNOWN
