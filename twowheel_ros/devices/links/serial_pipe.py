"""
In-memory serial port pairs: two connected ends with pyserial's methods.

The fast in-process path between a driver and a device emulator (tests, the sim
rig): what one end writes the other reads. Each end behaves like a
`serial.Serial` that is already open: `read(size)` honours the `timeout`
attribute exactly as pyserial does (None blocks until `size` bytes arrived, 0
returns at once with what is there, a positive value waits at most that many
seconds), `write`, `in_waiting`, `reset_input_buffer`, `reset_output_buffer`,
`flush`, `close`, `is_open`. Both ends may be used from different threads.

An end can also call a function whenever bytes arrive (`set_receive_callback`):
an emulator uses that to answer synchronously, in the writer's thread, so a
single-threaded test or simulation needs no server thread and no sleeps.
"""

import threading
import time

import serial

# pyserial's default timeout is None (block forever); the pipe keeps that default.
_DEFAULT_TIMEOUT = None


class _Channel:
    """One direction of a pipe: a byte buffer with a condition variable."""

    def __init__(self):
        self.buffer = bytearray()
        self.cond = threading.Condition()
        self.writer_closed = False


class SerialPipeEnd:
    """One end of an in-memory serial pipe (a stand-in for an open `serial.Serial`)."""

    def __init__(self, rx, tx, name):
        """Create an end reading from channel `rx` and writing to channel `tx`."""
        self._rx = rx
        self._tx = tx
        self._peer = None
        self.port = name
        self.name = name
        self.timeout = _DEFAULT_TIMEOUT
        self.write_timeout = None
        self.baudrate = 115200
        self._open = True
        self._callback = None
        self.bytes_written = 0
        self.bytes_read = 0

    @property
    def peer(self):
        """Return the other end of the pipe (its `baudrate` is the far side's setting)."""
        return self._peer

    @property
    def is_open(self):
        """Return True until `close` is called."""
        return self._open

    def _check_open(self):
        if not self._open:
            raise serial.PortNotOpenError()

    def set_receive_callback(self, callback):
        """
        Call `callback(end)` after bytes arrive at this end (None to remove it).

        The call happens in the writing thread, after the bytes are buffered and
        with no lock held, so the callback may read this end and write replies.
        """
        if callback is not None and not callable(callback):
            raise ValueError(f'receive callback must be callable, got {callback!r}')
        self._callback = callback

    @property
    def in_waiting(self):
        """Return the number of bytes ready to read."""
        self._check_open()
        with self._rx.cond:
            return len(self._rx.buffer)

    def read(self, size=1):
        """Read up to `size` bytes, waiting as the `timeout` attribute says."""
        self._check_open()
        size = int(size)
        if size < 0:
            raise ValueError(f'read size must not be negative, got {size}')
        timeout = self.timeout
        if timeout is not None and timeout < 0:
            raise ValueError(f'timeout must be None or >= 0 s, got {timeout}')
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._rx.cond:
            while len(self._rx.buffer) < size and self._open:
                if self._rx.writer_closed:
                    break
                if deadline is None:
                    self._rx.cond.wait()
                else:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._rx.cond.wait(remaining)
            count = min(size, len(self._rx.buffer))
            data = bytes(self._rx.buffer[:count])
            del self._rx.buffer[:count]
        self.bytes_read += len(data)
        return data

    def read_all(self):
        """Read every byte that is waiting, without blocking."""
        self._check_open()
        with self._rx.cond:
            data = bytes(self._rx.buffer)
            self._rx.buffer.clear()
        self.bytes_read += len(data)
        return data

    def write(self, data):
        """Send bytes to the other end; return how many were written."""
        self._check_open()
        if isinstance(data, str):
            raise TypeError('serial pipe write needs bytes, not str')
        data = bytes(data)
        with self._tx.cond:
            self._tx.buffer.extend(data)
            self._tx.cond.notify_all()
        self.bytes_written += len(data)
        peer = self._peer
        if data and peer is not None and peer._open and peer._callback is not None:
            peer._callback(peer)
        return len(data)

    def flush(self):
        """Wait until all data is written (the pipe delivers at once, so no wait)."""
        self._check_open()

    def reset_input_buffer(self):
        """Discard bytes received and not yet read."""
        self._check_open()
        with self._rx.cond:
            self._rx.buffer.clear()

    def reset_output_buffer(self):
        """Discard bytes written and not yet read by the other end."""
        self._check_open()
        with self._tx.cond:
            self._tx.buffer.clear()

    def close(self):
        """Close this end; a reader at the other end stops waiting for more bytes."""
        if not self._open:
            return
        self._open = False
        with self._tx.cond:
            self._tx.writer_closed = True
            self._tx.cond.notify_all()
        with self._rx.cond:
            self._rx.cond.notify_all()

    def __enter__(self):
        """Return this end (context manager support like `serial.Serial`)."""
        return self

    def __exit__(self, *exc_info):
        """Close this end."""
        self.close()

    def __repr__(self):
        """Describe the end and whether it is open."""
        state = 'open' if self._open else 'closed'
        return f'SerialPipeEnd({self.name!r}, {state})'


def serial_pipe_pair(name='pipe'):
    """Return two connected `SerialPipeEnd`s (a, b): a's writes are b's reads and back."""
    a_to_b = _Channel()
    b_to_a = _Channel()
    end_a = SerialPipeEnd(rx=b_to_a, tx=a_to_b, name=f'{name}:a')
    end_b = SerialPipeEnd(rx=a_to_b, tx=b_to_a, name=f'{name}:b')
    end_a._peer = end_b
    end_b._peer = end_a
    return end_a, end_b
