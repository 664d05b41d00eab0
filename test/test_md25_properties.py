"""Property test: random command sequences never leave the MD25 driver and emulator disagreeing."""

from hypothesis import example
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.md25.driver import Md25BusError
from twowheel_ros.devices.md25.driver import Md25DataError
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25Error
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.driver import Md25Serial
from twowheel_ros.devices.md25.emulator import Md25Emulator

RETRIES = 2
# Slower than the driver's plausibility limit (2500 counts/s), so every move is legal.
MOVE_RATE_COUNTS_S = 2000.0

int32 = st.one_of(st.integers(-2**31, 2**31 - 1), st.integers(2**31 - 50, 2**31 + 50))
speed = st.integers(-128, 127)
volts = st.floats(-20.0, 20.0, allow_nan=False)
ops = st.one_of(
    st.tuples(st.just('initialise'), st.integers(1, 10)),
    st.tuples(st.just('set_mode'), st.integers(0, 3)),
    st.tuples(st.just('set_accel'), st.integers(1, 10)),
    st.tuples(st.just('regulation'), st.booleans()),
    st.tuples(st.just('timeout'), st.booleans()),
    st.tuples(st.just('speeds'), speed, speed),
    st.tuples(st.just('voltages'), volts, volts),
    st.tuples(st.just('stop')),
    st.tuples(st.just('reset')),
    st.tuples(st.just('read'), st.sampled_from(['mode', 'accel', 'battery', 'power',
                                                'speeds', 'currents', 'revision'])),
    st.tuples(st.just('encoders')),
    st.tuples(st.just('move'), st.floats(0.0, 0.05), st.floats(-1.0, 1.0),
              st.floats(-1.0, 1.0)),
    st.tuples(st.just('advance'), st.floats(0.0, 3.0)),
)
# A fault (count, transactions let through first) armed just before an operation, so that
# bursts also start in the middle of multi-transaction operations.
faults = st.one_of(st.none(), st.none(),
                   st.tuples(st.integers(1, 2 * RETRIES + 1), st.integers(0, 3)))
steps = st.tuples(faults, ops)


def build(transport, revision, start):
    """Return (emulator, driver) with the shafts at `start` counts."""
    emu = Md25Emulator(revision=revision)
    emu.set_encoders(*start)
    if transport == 'i2c':
        link = Md25I2c(emu.i2c_bus())
    else:
        device_end, host_end = serial_pipe_pair('md25-prop')
        host_end.baudrate = 38400
        host_end.timeout = 0.002  # replies are synchronous; only a dropped byte waits
        emu.serial_frontend().attach(device_end)
        link = Md25Serial(host_end)
    return emu, Md25Driver(link, retries=RETRIES, clock=lambda: emu.t_s)


def fault_pending(emu):
    """Return True while an injected fault can still hit a transaction."""
    return emu.nack_remaining > 0 or emu.serial_garble_remaining > 0


def apply(op, emu, drv, transport, shaft):
    """Run one operation; return the encoder reading if it was a read."""
    name = op[0]
    if name == 'initialise':
        drv.initialise(accel=op[1])
    elif name == 'set_mode':
        drv.set_mode(op[1])
    elif name == 'set_accel':
        drv.set_accel(op[1])
    elif name == 'regulation':
        drv.set_regulation(op[1])
    elif name == 'timeout':
        drv.set_timeout(op[1])
    elif name == 'speeds':
        drv.write_speeds(op[1], op[2])
    elif name == 'voltages':
        drv.set_voltages(op[1], op[2])
    elif name == 'stop':
        drv.stop()
    elif name == 'reset':
        drv.reset_encoders()
    elif name == 'read':
        getattr(drv, {'mode': 'read_mode', 'accel': 'read_accel',
                      'battery': 'read_battery_v', 'power': 'read_power',
                      'speeds': 'read_speed_registers', 'currents': 'read_currents_a',
                      'revision': 'read_revision'}[op[1]])()
    elif name == 'encoders':
        return drv.read_encoders()
    elif name == 'move':
        dt_s, f1, f2 = op[1:]
        span = int(MOVE_RATE_COUNTS_S * dt_s)
        emu.advance(dt_s)
        shaft[0] += int(f1 * span)
        shaft[1] += int(f2 * span)
        emu.set_encoders(*shaft)
    elif name == 'advance':
        emu.advance(op[1])
    return None


def arm(fault, emu, transport):
    """Inject a NACK burst (I2C) or garbled replies (serial)."""
    count, after = fault
    if transport == 'i2c':
        emu.inject_nack(count, after=after)
    else:
        # A flipped bit in a one-byte reply is undetectable without a checksum, so only
        # the faults the serial protocol can see are used here.
        emu.inject_serial_garble(count, 'drop' if after % 2 else 'extra')


def check_agreement(emu, drv):
    """Everything the driver believes about the board must be true (None = unknown)."""
    believed = {'mode': drv.mode, 'accel': drv.accel,
                'regulation_enabled': drv.regulation_enabled,
                'timeout_enabled': drv.timeout_enabled,
                'speed_registers': drv.speed_registers,
                'revision': drv.revision}
    actual = {'mode': emu.mode, 'accel': emu.accel,
              'regulation_enabled': emu.regulation_enabled,
              'timeout_enabled': emu.timeout_enabled,
              'speed_registers': emu.speed_registers,
              'revision': emu.revision}
    for key, value in believed.items():
        if value is not None:
            assert value == actual[key], (key, value, actual[key])
    if drv.battery_v is not None:
        assert abs(drv.battery_v - emu.battery_v) < 0.051


@settings(max_examples=200, deadline=None)
# A burst that lets speed 1 through and NACKs speed 2 on every attempt: the driver must not
# keep believing the old speeds (random search finds this in about 1 run of 1500 examples).
@example(transport='i2c', revision=4, start=(0, 0),
         sequence=[(None, ('set_mode', 1)), (None, ('speeds', 5, 5)),
                   ((RETRIES + 1, 1), ('speeds', 9, 9))])
@given(transport=st.sampled_from(['i2c', 'serial']), revision=st.sampled_from([1, 2, 4]),
       start=st.tuples(int32, int32), sequence=st.lists(steps, max_size=30))
def test_random_sequences_keep_driver_and_emulator_in_agreement(transport, revision, start,
                                                                sequence):
    emu, drv = build(transport, revision, start)
    shaft = list(start)
    for fault, op in sequence:
        if fault is not None:
            arm(fault, emu, transport)
        faulty = fault_pending(emu)
        try:
            reading = apply(op, emu, drv, transport, shaft)
        except Md25BusError:
            assert faulty, f'bus error without an injected fault at {op}'
        except Md25DataError:
            raise AssertionError(f'data error on a plausible board at {op}')
        except Md25Error as exc:
            # Only two refusals are legitimate: volts in a turn mode, and the timeout
            # command on firmware that lacks it.
            if op[0] == 'voltages':
                assert emu.mode in (2, 3), exc
            else:
                assert op[0] == 'timeout' and revision < 2, exc
        else:
            if reading is not None:
                assert reading == emu.counters()
        check_agreement(emu, drv)
