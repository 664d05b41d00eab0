"""
A raw pseudo-terminal pair with an emulator's serial front end on a background thread.

Device emulators that talk over a serial line (the MD25 in serial mode, the stepper
microcontroller) are served through a real pty so that tests exercise pyserial itself
(termios set-up, timeouts, partial reads), not only an in-memory stand-in.

Usage::

    def handle(data):
        # Called on the link thread with the bytes the host wrote (one or more).
        # Return the reply bytes (b'' or None for no reply).
        return frontend.feed(data)

    with PtyLink(handle) as link:
        port = serial.Serial(link.device, baudrate=38400, timeout=0.05)
        port.write(bytes([0x00, 0x29]))
        reply = port.read(1)
        port.close()

`link.device` is the path of the slave end (e.g. /dev/pts/7) for `serial.Serial`.
`link.write(data)` sends unsolicited bytes to the host from any thread (for devices
that report on their own). `link.close()` (or leaving the `with` block) stops the
thread and closes both ends; it is idempotent. A handler that raises stops serving
and the exception is kept in `link.error` (the host then sees a timeout), so a test
can assert `link.error is None`.

Both ends are put in raw mode (no echo, no line editing, no CR/LF translation, 8-bit
clean) before the thread starts. The link keeps its own handle on the slave end open so
that the master never reads EIO between two host opens of the port.
"""

import os
import select
import threading
import tty

# Longest wait of the serving thread before it rechecks the stop flag (s); close() also
# wakes it through a pipe, so this only bounds the cost of a missed wake-up.
_POLL_S = 0.5
_READ_CHUNK = 4096


class PtyLink:
    """A raw pty pair whose master end is served by `handler(data) -> reply bytes`."""

    def __init__(self, handler, name='pty-link'):
        """Open the pty pair in raw mode and start serving it with handler."""
        if not callable(handler):
            raise TypeError(f'PtyLink handler must be callable, got {handler!r}')
        self._handler = handler
        self._master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        self.device = os.ttyname(self._slave_fd)
        self.error = None
        self.bytes_in = 0
        self.bytes_out = 0
        self._write_lock = threading.Lock()
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name=name, daemon=True)
        self._thread.start()

    def write(self, data):
        """Send bytes to the host side (thread-safe)."""
        data = bytes(data)
        with self._write_lock:
            # Counted before the write: the host may read the bytes (and a test the
            # counter) before this thread runs again.
            self.bytes_out += len(data)
            view = memoryview(data)
            try:
                while view:
                    written = os.write(self._master_fd, view)
                    view = view[written:]
            finally:
                self.bytes_out -= len(view)

    def close(self):
        """Stop the serving thread and close both ends of the pty."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        os.write(self._wake_w, b'x')
        self._thread.join(timeout=5.0)
        for fd in (self._master_fd, self._slave_fd, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    @property
    def running(self):
        """Return True while the serving thread is alive."""
        return self._thread.is_alive()

    def __enter__(self):
        """Return the link itself."""
        return self

    def __exit__(self, exc_type, exc, tb):
        """Close the link."""
        self.close()

    def _serve(self):
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master_fd, self._wake_r], [], [], _POLL_S)
            except OSError as exc:
                self.error = exc
                return
            if self._stop.is_set():
                return
            if self._master_fd not in ready:
                continue
            try:
                data = os.read(self._master_fd, _READ_CHUNK)
            except OSError as exc:
                # EIO here means the slave side went away for good.
                self.error = exc
                return
            if not data:
                continue
            self.bytes_in += len(data)
            try:
                reply = self._handler(data)
                if reply:
                    self.write(reply)
            except Exception as exc:  # noqa: B902 - kept for the test to report
                self.error = exc
                return
