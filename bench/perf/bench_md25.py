"""
Benchmark one MD25 control cycle: driver overhead, bytes on the wire, and the bus ceiling.

A control cycle is what the balance loop does every period: read both encoders with the
mode and acceleration (one latched 17-byte burst from register 0 on I2C; GET ENCODERS,
GET MODE and GET ACCELERATION over serial) and write both speeds (set_voltages against the
cached battery voltage). Printed:

1. Host time per cycle (percentiles over many cycles, time.perf_counter_ns):
   - driver + emulator over the emulator's smbus2-like front end;
   - driver alone over a null bus that returns fixed bytes (the driver's own overhead);
   - serial transport over an in-memory serial_pipe and over a real pty (pyserial, the
     emulator on the pty_link thread: includes two thread hand-offs per query).
2. The I2C traffic per cycle, counted by a proxy bus from the smbus2 calls the driver
   makes. Counting, per the I2C protocol of each call:
   - read_i2c_block_data(reg, n) / read_byte_data: START, addr+W, reg, repeated START,
     addr+R, n data bytes, STOP: 3 + n bytes, 2 starts (1 repeated), 1 stop;
   - write_byte_data: START, addr+W, reg, data, STOP: 3 bytes, 1 start, 1 stop;
   - write_i2c_block_data(reg, n): 2 + n bytes, 1 start, 1 stop.
   Every byte is 9 SCL clocks (8 bits + ACK). Each START, repeated START and STOP is
   counted as one clock period. Bus time = clocks / 100 kHz; its inverse is the
   physical ceiling of the control rate on a dedicated bus. A second figure adds the
   standard-mode bus free time between a STOP and the next START (t_BUF = 4.7 us).
   Kernel/adapter latency per transaction on a real host is not in these numbers.
3. The same for the serial link: bytes each way at 38400 and 9600 baud, 8N2 (11 bits
   per byte), request and reply in sequence.

Run: .venv/bin/python bench/perf/bench_md25.py [--cycles N] [--quick] [--json FILE]
(`--quick`: 4000 cycles.)
"""

import argparse
import statistics
import time

import perf_output  # bench/perf/perf_output.py, next to this script
from twowheel_ros.devices.links.serial_pipe import serial_pipe_pair
from twowheel_ros.devices.md25.driver import Md25Driver
from twowheel_ros.devices.md25.driver import Md25I2c
from twowheel_ros.devices.md25.driver import Md25Serial
from twowheel_ros.devices.md25.emulator import Md25Emulator

I2C_CLOCK_HZ = 100e3
CLOCKS_PER_BYTE = 9
T_BUF_S = 4.7e-6
SERIAL_BITS_PER_BYTE = 11  # start + 8 data + 2 stop


class CountingBus:
    """smbus2-like proxy that counts the wire bytes, starts and stops of each call."""

    def __init__(self, bus):
        self.bus = bus
        self.reset()

    def reset(self):
        """Zero the counters."""
        self.address_bytes = 0
        self.register_bytes = 0
        self.data_bytes = 0
        self.bytes = 0
        self.starts = 0
        self.repeated_starts = 0
        self.stops = 0
        self.transactions = 0

    def _count(self, data_bytes, repeated):
        # A read addresses the device twice (addr+W, then addr+R after the repeated START).
        self.address_bytes += 1 + repeated
        self.register_bytes += 1
        self.data_bytes += data_bytes
        self.bytes += 2 + repeated + data_bytes
        self.starts += 1
        self.repeated_starts += repeated
        self.stops += 1
        self.transactions += 1

    def read_i2c_block_data(self, addr, reg, length):
        """Count and forward a block read."""
        self._count(length, 1)
        return self.bus.read_i2c_block_data(addr, reg, length)

    def read_byte_data(self, addr, reg):
        """Count and forward a one-byte read."""
        self._count(1, 1)
        return self.bus.read_byte_data(addr, reg)

    def write_byte_data(self, addr, reg, value):
        """Count and forward a one-byte write."""
        self._count(1, 0)
        return self.bus.write_byte_data(addr, reg, value)

    def write_i2c_block_data(self, addr, reg, data):
        """Count and forward a block write."""
        self._count(len(data), 0)
        return self.bus.write_i2c_block_data(addr, reg, data)


class NullBus:
    """A bus that answers instantly with fixed bytes: isolates the driver's own cost."""

    def read_i2c_block_data(self, addr, reg, length):
        """Return zeros."""
        return [0] * length

    def read_byte_data(self, addr, reg):
        """Return plausible register values (12 V, revision 4, accel 10, mode 1)."""
        return {10: 120, 13: 4, 14: 10, 15: 1}.get(reg, 0)

    def write_byte_data(self, addr, reg, value):
        """Drop the write."""
        return None

    def write_i2c_block_data(self, addr, reg, data):
        """Drop the write."""
        return None


def cycle_times_us(driver, cycles):
    """Run control cycles; return each one's duration in microseconds."""
    times = []
    volts = (1.5, -1.5)
    for k in range(cycles):
        start = time.perf_counter_ns()
        driver.read_encoders()
        driver.set_voltages(volts[k & 1], -volts[k & 1])
        times.append((time.perf_counter_ns() - start) / 1e3)
    return times


def percentiles(values):
    """Return p50, p90, p99, max of values."""
    cuts = statistics.quantiles(values, n=100, method='inclusive')
    return cuts[49], cuts[89], cuts[98], max(values)


def report(label, times, figures=None):
    """Print one line of cycle-time percentiles (and record them in `figures`)."""
    p50, p90, p99, worst = percentiles(times)
    print(f'  {label:<48} p50 {p50:8.1f}  p90 {p90:8.1f}  p99 {p99:8.1f}  '
          f'max {worst:9.1f} us  (n={len(times)})')
    if figures is not None:
        figures.add_percentiles('cycle', times, 'us', group=label)
    return p50


def serial_driver(name):
    """Return (initialised serial driver, host end of its pipe) on a fresh emulator."""
    emu = Md25Emulator()
    device_end, host_end = serial_pipe_pair(name)
    host_end.timeout = 0.1
    host_end.baudrate = 38400  # the board's jumpered rate: the strict emulator ignores others
    emu.serial_frontend().attach(device_end)
    driver = Md25Driver(Md25Serial(host_end), clock=lambda: emu.t_s)
    driver.initialise()
    return driver, host_end


def main():
    """Run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--cycles', type=int, default=None, help='cycles per case (20000)')
    perf_output.add_options(parser, '4000 cycles per case')
    args = parser.parse_args()
    cycles = perf_output.quick_default(args, 'cycles', 4000, 20000)
    figures = perf_output.Figures('bench_md25', {'cycles': cycles})

    print('MD25 control cycle = read encoders, mode and acceleration (17-byte burst) '
          '+ set_voltages')
    print('1. host time per cycle')
    for block in (False, True):
        emu = Md25Emulator()
        driver = Md25Driver(Md25I2c(emu.i2c_bus(), block_speed_write=block),
                            clock=lambda: emu.t_s)
        driver.initialise()
        kind = 'block speed write' if block else 'two speed writes'
        with_emulator = report(f'I2C driver + emulator ({kind})',
                               cycle_times_us(driver, cycles), figures)
        null = Md25Driver(Md25I2c(NullBus(), block_speed_write=block))
        null.initialise()
        alone = report(f'I2C driver alone, null bus ({kind})', cycle_times_us(null, cycles),
                       figures)
        figures.add('driver share of the emulated cycle (p50)', alone / with_emulator,
                    'ratio', group=f'I2C ({kind})')

    driver, _ = serial_driver('bench')
    report('serial driver + emulator, serial_pipe', cycle_times_us(driver, cycles), figures)

    emu = Md25Emulator()
    with emu.serial_frontend().open_pty() as link:
        driver = Md25Driver.open_serial(link.device, timeout_s=0.5, clock=lambda: emu.t_s)
        driver.initialise()
        pty_cycles = max(100, cycles // 10)
        report('serial driver + emulator, pty + pyserial', cycle_times_us(driver, pty_cycles),
               figures)
        driver.close()

    print('2. I2C traffic per cycle (counted from the smbus2 calls; see the docstring)')
    for block in (False, True):
        emu = Md25Emulator()
        counter = CountingBus(emu.i2c_bus())
        driver = Md25Driver(Md25I2c(counter, block_speed_write=block),
                            clock=lambda: emu.t_s)
        driver.initialise()
        counter.reset()
        repeat = 100
        cycle_times_us(driver, repeat)
        nbytes = counter.bytes / repeat
        split = (f'{counter.address_bytes / repeat:.0f} address + '
                 f'{counter.register_bytes / repeat:.0f} register + '
                 f'{counter.data_bytes / repeat:.0f} data')
        starts = counter.starts / repeat
        repeated = counter.repeated_starts / repeat
        stops = counter.stops / repeat
        transactions = counter.transactions / repeat
        clocks = CLOCKS_PER_BYTE * nbytes + starts + repeated + stops
        bus_s = clocks / I2C_CLOCK_HZ
        bus_free_s = bus_s + T_BUF_S * transactions
        kind = 'block speed write' if block else 'two speed writes (default)'
        print(f'  {kind}: {transactions:.0f} transactions, {nbytes:.0f} bytes '
              f'({split}), {starts:.0f} START + {repeated:.0f} repeated '
              f'START, {stops:.0f} STOP = {clocks:.0f} clocks')
        print(f'    bus time at 100 kHz {bus_s * 1e3:.3f} ms -> ceiling '
              f'{1.0 / bus_s:.0f} Hz; with t_BUF {bus_free_s * 1e3:.3f} ms -> '
              f'{1.0 / bus_free_s:.0f} Hz; 200 Hz loop uses {bus_s * 200 * 100:.0f} % of '
              f'the bus')
        group = f'I2C bus, {kind}'
        figures.add('bytes per cycle', nbytes, 'bytes', group)
        figures.add('bus time per cycle at 100 kHz', bus_s * 1e3, 'ms', group)
        figures.add('bus time per cycle with t_BUF', bus_free_s * 1e3, 'ms', group)
        figures.add('control rate ceiling of the bus', 1.0 / bus_free_s, 'Hz', group)

    print('3. serial traffic per cycle (8N2, request then reply)')
    driver, host_end = serial_driver('count')
    out0, in0 = host_end.bytes_written, host_end.bytes_read
    cycle_times_us(driver, 100)
    out_bytes = (host_end.bytes_written - out0) / 100
    in_bytes = (host_end.bytes_read - in0) / 100
    for baud in (38400, 9600):
        line_s = (out_bytes + in_bytes) * SERIAL_BITS_PER_BYTE / baud
        print(f'  {baud} baud: {out_bytes:.0f} bytes out + {in_bytes:.0f} bytes in = '
              f'{line_s * 1e3:.2f} ms -> ceiling {1.0 / line_s:.0f} Hz')
        figures.add('line time per cycle', line_s * 1e3, 'ms', f'serial {baud} baud')
        figures.add('control rate ceiling of the line', 1.0 / line_s, 'Hz',
                    f'serial {baud} baud')
    figures.write(args.json)


if __name__ == '__main__':
    main()
