"""
A message rate limit per input topic: a token bucket with counted drops.

Whatever a subscriber receives costs the control loop's executor time, so each
command input accepts at most `rate_hz` messages per second on average, with
bursts of up to `burst`; the rest are dropped before they are read (counted, so
that diagnostics can report them). Time is the caller's (the node's clock or the
sample stamps): a clock that steps back restarts the refill instead of granting
tokens.
"""


class InputRateLimit:
    """Token bucket: `allow(t_s)` is True for a message to accept, False to drop."""

    def __init__(self, rate_hz, burst):
        """Create full: `burst` messages may pass at once, then `rate_hz` per second."""
        self.accepted = 0
        self.dropped = 0
        self._tokens = None
        self._last_s = None
        self.configure(rate_hz, burst)

    def configure(self, rate_hz, burst):
        """Change the rate (Hz, > 0) and the burst (messages, >= 1); keep the counts."""
        if not rate_hz > 0.0:
            raise ValueError(f'rate limit must be positive, got {rate_hz} Hz')
        if int(burst) < 1:
            raise ValueError(f'burst must be at least 1 message, got {burst}')
        self.rate_hz = float(rate_hz)
        self.burst = int(burst)
        self._tokens = float(self.burst) if self._tokens is None else min(self._tokens,
                                                                          self.burst)

    def allow(self, t_s):
        """Return True (and spend a token) if a message received at t_s may pass."""
        if self._last_s is not None and t_s > self._last_s:
            self._tokens = min(self.burst, self._tokens + (t_s - self._last_s) * self.rate_hz)
        self._last_s = t_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            self.accepted += 1
            return True
        self.dropped += 1
        return False
